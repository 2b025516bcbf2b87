#include "src/eval/synthetic_detections.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include "src/util/random.h"

namespace posereg::eval {
namespace {

// Knuth's multiplication method: the number of uniforms whose running
// product stays above exp(-mean), which is Poisson(mean) distributed.
int Poisson(double mean, util::Random* random) {
  const double limit = std::exp(-mean);
  int k = 0;
  double product = random->Uniform();
  while (product > limit) {
    ++k;
    product *= random->Uniform();
  }
  return k;
}

// `box` with each side moved by N(0, jitter * side length), clipped to a
// width x height image (when its size is known), sides put back in order.
Box Jittered(const Box& box, double jitter, int width, int height,
             util::Random* random) {
  const double w = box.x2 - box.x1 + 1, h = box.y2 - box.y1 + 1;
  Box b{box.x1 + random->Normal(0, jitter * w),
        box.y1 + random->Normal(0, jitter * h),
        box.x2 + random->Normal(0, jitter * w),
        box.y2 + random->Normal(0, jitter * h)};
  if (width > 0 && height > 0) {
    b.x1 = std::clamp(b.x1, 1.0, static_cast<double>(width));
    b.x2 = std::clamp(b.x2, 1.0, static_cast<double>(width));
    b.y1 = std::clamp(b.y1, 1.0, static_cast<double>(height));
    b.y2 = std::clamp(b.y2, 1.0, static_cast<double>(height));
  }
  if (b.x2 < b.x1) std::swap(b.x1, b.x2);
  if (b.y2 < b.y1) std::swap(b.y1, b.y2);
  return b;
}

}  // namespace

util::OptionError SyntheticDetectorOptions::Check() const {
  auto in_unit = [](double p) { return std::isfinite(p) && p >= 0 && p <= 1; };
  std::ostringstream s;
  if (!in_unit(miss_rate)) {
    s << " must be in [0, 1], got " << miss_rate;
    return {"miss_rate", s.str()};
  }
  if (!in_unit(duplicate_rate)) {
    s << " must be in [0, 1], got " << duplicate_rate;
    return {"duplicate_rate", s.str()};
  }
  if (!std::isfinite(box_jitter) || box_jitter < 0 || box_jitter > 1) {
    s << " must be in [0, 1], got " << box_jitter;
    return {"box_jitter", s.str()};
  }
  if (!std::isfinite(false_positives_per_image) ||
      false_positives_per_image < 0 || false_positives_per_image > 100) {
    s << " must be in [0, 100], got " << false_positives_per_image;
    return {"false_positives_per_image", s.str()};
  }
  return {};
}

std::vector<DetectionRow> SynthesizeDetections(
    const DetectionSplit& split, const SyntheticDetectorOptions& options) {
  std::map<std::string, std::vector<const DetectionGroundTruth*>> objects_of;
  std::set<int> classes;
  for (const DetectionGroundTruth& gt : split.ground_truth) {
    objects_of[gt.image_id].push_back(&gt);
    classes.insert(gt.class_id);
  }
  const std::vector<int> class_list(classes.begin(), classes.end());
  std::vector<DetectionRow> out;
  uint64_t index = 0;
  for (const auto& [image_id, image] : split.images) {
    util::Random random(util::DeriveSeed({options.seed, index++}));
    std::vector<DetectionRow> rows;
    auto add = [&](int class_id, const Box& box, double score) {
      DetectionRow row;
      row.image = image.relative_path;
      row.detection.image_id = image_id;
      row.detection.class_id = class_id;
      row.detection.box = box;
      row.detection.score = score;
      rows.push_back(row);
    };
    const auto it = objects_of.find(image_id);
    const std::vector<const DetectionGroundTruth*> none;
    const auto& objects = it == objects_of.end() ? none : it->second;
    for (const DetectionGroundTruth* gt : objects) {
      if (random.Bernoulli(options.miss_rate)) continue;
      add(gt->class_id,
          Jittered(gt->box, options.box_jitter, image.width, image.height,
                   &random),
          random.Uniform(0.3, 1.0));
      if (random.Bernoulli(options.duplicate_rate)) {
        add(gt->class_id,
            Jittered(gt->box, options.box_jitter, image.width, image.height,
                     &random),
            random.Uniform(0.0, 0.6));
      }
    }
    const int false_positives =
        Poisson(options.false_positives_per_image, &random);
    for (int f = 0; f < false_positives && !class_list.empty() &&
                    image.width > 0 && image.height > 0;
         ++f) {
      const int class_id =
          class_list[random.Int(static_cast<int>(class_list.size()))];
      const double score = random.Uniform(0.0, 0.7);
      for (int attempt = 0; attempt < 20; ++attempt) {
        const double w = random.Uniform(0.1, 0.5) * image.width;
        const double h = random.Uniform(0.1, 0.5) * image.height;
        const double x1 = random.Uniform(1.0, image.width - w + 1);
        const double y1 = random.Uniform(1.0, image.height - h + 1);
        const Box box{x1, y1, x1 + w - 1, y1 + h - 1};
        const bool clear = std::all_of(objects.begin(), objects.end(),
                                       [&](const DetectionGroundTruth* gt) {
                                         return BoxIoU(box, gt->box) < 0.3;
                                       });
        if (clear) {
          add(class_id, box, score);
          break;
        }
      }
    }
    std::stable_sort(rows.begin(), rows.end(),
                     [](const DetectionRow& a, const DetectionRow& b) {
                       return a.detection.score > b.detection.score;
                     });
    out.insert(out.end(), rows.begin(), rows.end());
  }
  return out;
}

}  // namespace posereg::eval
