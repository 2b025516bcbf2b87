#include "src/train/pretrain_renderer.h"

#include <cmath>
#include <utility>

#include "src/eval/metrics.h"
#include "src/render/procedural_cad.h"
#include "src/render/viewpoint_sampler.h"
#include "src/util/random.h"

namespace posereg::train {

PretrainRenderer::PretrainRenderer(const PretrainOptions& options,
                                   int input_side)
    : options_(options), input_side_(input_side) {
  std::vector<std::vector<render::Mesh>> cad(eval::kNumCategories);
  for (int c = 0; c < eval::kNumCategories; ++c)
    cad[c] = render::MakeCadSet(c, options.cad_per_class, options.cad_seed);
  render::SynthOptions synth;
  synth.width = synth.height = options.render_size;
  synth.supersample = options.supersample;
  synth.occlusion_probability = options.occlusion_probability;
  synth.truncation_probability = options.truncation_probability;
  synthesizer_ = std::make_unique<render::Synthesizer>(std::move(cad),
                                                       &backgrounds_, synth);
  crop_.output_size = input_side;
  crop_.context_padding = options.context_padding;
  crop_.resize = augment::ResizeMode::kWarp;
  crop_.border = augment::BorderMode::kReplicate;
}

bool PretrainRenderer::LoadBackgrounds(std::string* error) {
  if (options_.backgrounds_dir.empty()) return true;
  return backgrounds_.LoadPhotos(options_.backgrounds_dir, error);
}

int PretrainRenderer::Render(uint64_t seed, int balanced_class, bool augment,
                             cv::Mat* crop) const {
  util::Random rng(seed);
  const int class_id =
      balanced_class >= 0 ? balanced_class : rng.Int(eval::kNumCategories);
  const render::SamplerKind kind = rng.Bernoulli(options_.uniform_fraction)
                                       ? render::SamplerKind::kUniform
                                       : render::SamplerKind::kReal;
  const render::PoseDegrees pose = render::SamplePose(kind, class_id, &rng);
  const double shift_x = rng.Uniform(-1, 1), shift_y = rng.Uniform(-1, 1);
  const double log_scale = rng.Uniform(-1, 1);
  const bool flip = rng.Bernoulli(options_.flip_probability);
  // The synthesizer keeps some of the object in the image; an empty
  // silhouette (not seen in practice) is re-rendered with another seed.
  render::SynthSample sample;
  for (int attempt = 0;; ++attempt) {
    sample = synthesizer_->Render(class_id, pose,
                                  PretrainSeed({seed, 7, uint64_t(attempt)}));
    const auto& b = sample.object.bbox;
    if ((b[2] >= b[0] && b[3] >= b[1]) || attempt >= 8) break;
  }
  augment::Box box = sample.object.bbox;
  if (!(box[2] >= box[0] && box[3] >= box[1])) {
    box = {1, 1, double(options_.render_size), double(options_.render_size)};
  }
  Eigen::Vector2d centre = augment::BoxCentre(box);
  Eigen::Vector2d size = augment::BoxSize(box);
  bool mirror = false;
  if (augment) {
    centre.x() += options_.box_shift * size.x() * shift_x;
    centre.y() += options_.box_shift * size.y() * shift_y;
    size *= std::exp(options_.box_scale * log_scale);
    mirror = flip;
  }
  augment::CropWarp warp = augment::CropWarpAt(centre, size, crop_);
  if (mirror) {
    // x' = (S - 1) - x: the flip composed into the same single warp.
    warp.image_to_crop.row(0) = -warp.image_to_crop.row(0);
    warp.image_to_crop(0, 2) += input_side_ - 1;
  }
  augment::ApplyCropWarp(sample.image, warp, crop_, crop);
  // The mirror image of (a, e, t) is seen at (-a, e, -t).
  render::PoseDegrees shown = pose;
  if (mirror) shown = {-pose.azimuth, pose.elevation, -pose.theta};
  return PretrainLabel(options_, class_id, sample.object.cad_index - 1, shown);
}

int PretrainRenderer::RenderTraining(uint64_t seed, int epoch, int64_t index,
                                     cv::Mat* crop) const {
  return Render(PretrainSeed({seed, pretrain_stream::kTrain, uint64_t(epoch),
                              uint64_t(index)}),
                -1, true, crop);
}

void RenderHeldOut(const PretrainRenderer& renderer, uint64_t seed, int count,
                   std::vector<cv::Mat>* crops, std::vector<int>* labels) {
  crops->assign(count, cv::Mat());
  labels->assign(count, 0);
#pragma omp parallel for schedule(dynamic, 4)
  for (int i = 0; i < count; ++i) {
    (*labels)[i] = renderer.Render(
        PretrainSeed({seed, pretrain_stream::kVal, uint64_t(i)}),
        i % eval::kNumCategories, false, &(*crops)[i]);
  }
}

}  // namespace posereg::train
