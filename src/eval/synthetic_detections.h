// A synthetic detector on a dataset split, for testing and demonstrating
// the detection pipeline (`posereg detections-synth`, and the demo's
// detector row later): boxes drawn from the ground truth with jitter,
// missed objects, duplicates and scored false positives, deterministic for
// a seed (util::Random, one stream per image seeded by DeriveSeed(seed,
// image index), so the output does not depend on anything else).
//
// For every image of the split (image-id order), for every object of the
// image (difficult ones too: a detector does not know, and the metrics
// count detections on them as false positives):
//   - with probability miss_rate no detection;
//   - else the box with each side moved by N(0, box_jitter * side length)
//     (x1, x2 by the width x2 - x1 + 1, y1, y2 by the height), clipped to
//     the image [1, W] x [1, H] and reordered if the sides crossed; score
//     U(0.3, 1);
//   - and then, with probability duplicate_rate, a second, independently
//     jittered box of it with score U(0, 0.6) (a false positive under the
//     matching rule unless it matches first);
// then Poisson(false_positives_per_image) boxes of a class drawn uniformly
// from the classes with ground truth in the split, side lengths U(0.1, 0.5)
// of the image's, placed uniformly inside the image, kept only if their IoU
// with every object of the image is below 0.3 (20 tries each), score
// U(0, 0.7). An image's detections are listed by descending score, as a
// detector's non-maximum suppression leaves them.
#ifndef POSEREG_SRC_EVAL_SYNTHETIC_DETECTIONS_H_
#define POSEREG_SRC_EVAL_SYNTHETIC_DETECTIONS_H_

#include <cstdint>
#include <vector>

#include "src/eval/detection_ground_truth.h"
#include "src/eval/detections_csv.h"
#include "src/util/option_error.h"

namespace posereg::eval {

struct SyntheticDetectorOptions {
  uint64_t seed = 1;
  double miss_rate = 0.1;                  // [0, 1]
  double box_jitter = 0.05;                // >= 0, fraction of the side
  double duplicate_rate = 0.05;            // [0, 1]
  double false_positives_per_image = 0.5;  // >= 0, Poisson mean

  util::OptionError Check() const;
};

// Rows of a boxes file: image = DetectionImage::relative_path, class,
// score, box (angles 0, source empty).
std::vector<DetectionRow> SynthesizeDetections(
    const DetectionSplit& split, const SyntheticDetectorOptions& options);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_SYNTHETIC_DETECTIONS_H_
