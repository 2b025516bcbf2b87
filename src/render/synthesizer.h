// Renders one synthetic PASCAL3D+ sample: a procedural CAD instance at a
// given viewpoint over a background, with random colours, textures and
// lights, optional occluders and truncation, and its truthful annotation.
#ifndef POSEREG_SRC_RENDER_SYNTHESIZER_H_
#define POSEREG_SRC_RENDER_SYNTHESIZER_H_

#include <cstdint>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "src/data/pascal3d_types.h"
#include "src/render/background.h"
#include "src/render/mesh.h"
#include "src/render/rasterizer.h"
#include "src/render/viewpoint_sampler.h"
#include "src/util/option_error.h"

namespace posereg::render {

struct SynthOptions {
  int width = 224;
  int height = 224;
  int supersample = 2;     // s x s samples per pixel
  double viewport = 3000;  // M, recorded in the annotation
  // The object's bounding sphere spans this fraction of the shorter image
  // side (drawn uniformly per image); sets the camera distance.
  double fill_min = 0.6;
  double fill_max = 0.85;
  // Principal point jitter around the image centre, fraction of the side.
  double centre_jitter = 0.05;
  // Truncation: with this probability the principal point is moved so that
  // part of the object leaves the image; `truncated` is set whenever the
  // projected CAD leaves the image (vertices outside [0.5, W + 0.5]).
  double truncation_probability = 0;
  // Occlusion: with this probability 1-3 occluder patches are drawn over
  // the object; `occluded` is set when at least occlusion_flag_fraction of
  // the object's mask is covered.
  double occlusion_probability = 0;
  double occlusion_flag_fraction = 0.15;
  double noise_sigma = 0.01;  // sensor noise, fraction of full scale

  // Names the offending field and its value, e.g. {"supersample", " must be
  // in [1, 4], got 9"}.
  util::OptionError Check() const;
};

struct SynthSample {
  cv::Mat image;  // CV_8UC3, BGR (OpenCV order), width x height
  // CV_8UC1: 255 visible object, 128 object hidden by an occluder,
  // 0 background. (mask > 0) is the object's full silhouette in the image:
  // the pixels whose centre the CAD covers (as RenderMask computes it); the
  // image itself is anti-aliased.
  cv::Mat mask;
  data::Object object;  // class, bbox, flags, cad_index, viewpoint
  double occluded_fraction = 0;
};

class Synthesizer {
 public:
  // cad[c] are the CAD instances of class c (cad_index k+1 is cad[c][k]).
  Synthesizer(std::vector<std::vector<Mesh>> cad,
              const BackgroundSource* backgrounds, SynthOptions options);

  // Renders class `class_id` at `pose`; every random choice comes from
  // `sample_seed`. Thread-safe (per-call buffers).
  SynthSample Render(int class_id, const PoseDegrees& pose,
                     uint64_t sample_seed) const;

  const std::vector<std::vector<Mesh>>& cad() const { return cad_; }
  const SynthOptions& options() const { return options_; }

  // The camera of an annotation (degrees to radians) at this image size.
  static RenderView ViewFromAnnotation(const data::Viewpoint& viewpoint,
                                       int width, int height);

 private:
  ShadingModel RandomShading(int class_id, const Mesh& mesh,
                             util::Random* rng) const;

  std::vector<std::vector<Mesh>> cad_;
  const BackgroundSource* backgrounds_;
  SynthOptions options_;
};

// Box of the nonzero pixels of `mask`, one-based inclusive; false if empty.
bool MaskBox(const cv::Mat& mask, std::array<double, 4>* box);

}  // namespace posereg::render

#endif  // POSEREG_SRC_RENDER_SYNTHESIZER_H_
