// The images of `posereg pretrain` (pretrainer.h describes the task): one
// procedural CAD object per render (src/render/), its box crop with context
// warped to the network's square input, and the target's label.
#ifndef POSEREG_SRC_TRAIN_PRETRAIN_RENDERER_H_
#define POSEREG_SRC_TRAIN_PRETRAIN_RENDERER_H_

#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "src/augment/crop.h"
#include "src/render/background.h"
#include "src/render/synthesizer.h"
#include "src/train/pretrainer.h"

namespace posereg::train {

// Seed streams of a run: every random choice derives from
// PretrainSeed({seed, stream, ...}).
namespace pretrain_stream {
constexpr uint64_t kTrain = 1;    // training image (epoch, index)
constexpr uint64_t kVal = 2;      // held-out image index
constexpr uint64_t kDropout = 3;  // dropout masks of a step
constexpr uint64_t kInit = 4;     // initial weights
}  // namespace pretrain_stream

class PretrainRenderer {
 public:
  // Builds the CAD sets of every category; `options` outlives the renderer.
  PretrainRenderer(const PretrainOptions& options, int input_side);

  // Reads options.backgrounds_dir (none: procedural clutter).
  bool LoadBackgrounds(std::string* error);

  // Renders the image with `seed` into *crop (CV_8UC3 BGR, side x side);
  // `balanced_class` >= 0 fixes the category (held-out set), `augment`
  // enables the box jitter and the flip. Returns the label. Thread-safe.
  int Render(uint64_t seed, int balanced_class, bool augment,
             cv::Mat* crop) const;

  // Training image `index` of `epoch` of the run with `seed` (augmented).
  int RenderTraining(uint64_t seed, int epoch, int64_t index,
                     cv::Mat* crop) const;

 private:
  const PretrainOptions& options_;
  int input_side_;
  render::BackgroundSource backgrounds_;
  std::unique_ptr<render::Synthesizer> synthesizer_;
  augment::CropOptions crop_;
};

// The held-out renders of `seed`: image i shows category i % 12, without
// box jitter or flip; in parallel over OpenMP's threads.
void RenderHeldOut(const PretrainRenderer& renderer, uint64_t seed, int count,
                   std::vector<cv::Mat>* crops, std::vector<int>* labels);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_PRETRAIN_RENDERER_H_
