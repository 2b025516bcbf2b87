#include "src/train/pretrain_target.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "network/kernels.h"
#include "src/eval/detection_metrics.h"
#include "src/eval/metrics.h"
#include "src/train/pretrainer.h"

namespace posereg::train {
namespace {

constexpr double kElevationMin = -30, kElevationMax = 90;
constexpr double kThetaMin = -30, kThetaMax = 30;

// The bin of v among `bins` equal bins of [lo, hi), the ends taking what
// lies outside.
int ClampedBin(double v, double lo, double hi, int bins) {
  const double t = std::floor((v - lo) / (hi - lo) * bins);
  if (!(t >= 0)) return 0;  // also NaN
  return static_cast<int>(std::min<double>(t, bins - 1));
}

int ArgMax(const float* row, int count) {
  return static_cast<int>(std::max_element(row, row + count) - row);
}

// The factorised target's softmaxes, in logit order within a row.
struct ViewpointLayout {
  int azimuth_bins, elevation_bins, theta_bins;
  int angles() const { return azimuth_bins + elevation_bins + theta_bins; }
  int width() const { return eval::kNumCategories * (1 + angles()); }
  // First logit of category c's angle softmaxes.
  int angle_offset(int c) const { return eval::kNumCategories + c * angles(); }
};

ViewpointLayout LayoutOf(const PretrainOptions& o) {
  return {o.view_bins, o.elevation_bins, o.theta_bins};
}

}  // namespace

bool ParsePretrainTarget(const std::string& name, PretrainTarget* target) {
  if (name == "instance") {
    *target = PretrainTarget::kInstance;
  } else if (name == "category") {
    *target = PretrainTarget::kCategory;
  } else if (name == "instance_view") {
    *target = PretrainTarget::kInstanceView;
  } else if (name == "viewpoint") {
    *target = PretrainTarget::kViewpoint;
  } else {
    return false;
  }
  return true;
}

const char* PretrainTargetName(PretrainTarget target) {
  switch (target) {
    case PretrainTarget::kInstance:
      return "instance";
    case PretrainTarget::kCategory:
      return "category";
    case PretrainTarget::kInstanceView:
      return "instance_view";
    case PretrainTarget::kViewpoint:
      return "viewpoint";
  }
  return "?";
}

int PretrainClassesPerCategory(const PretrainOptions& options) {
  switch (options.target) {
    case PretrainTarget::kInstance:
      return options.cad_per_class;
    case PretrainTarget::kCategory:
      return 1;
    case PretrainTarget::kInstanceView:
      return options.cad_per_class * options.view_bins;
    case PretrainTarget::kViewpoint:
      return LayoutOf(options).angles();
  }
  return 1;
}

int PretrainNumClasses(const PretrainOptions& options) {
  if (options.target == PretrainTarget::kViewpoint)
    return LayoutOf(options).width();
  return eval::kNumCategories * PretrainClassesPerCategory(options);
}

double PretrainChanceAccuracy(const PretrainOptions& options) {
  if (options.target == PretrainTarget::kViewpoint)
    return 1.0 / options.view_bins;
  return 1.0 / PretrainNumClasses(options);
}

double PretrainUniformLoss(const PretrainOptions& options) {
  if (options.target != PretrainTarget::kViewpoint)
    return std::log(double(PretrainNumClasses(options)));
  const ViewpointLayout v = LayoutOf(options);
  return std::log(double(eval::kNumCategories) * v.azimuth_bins *
                  v.elevation_bins * v.theta_bins);
}

std::string PretrainAccuracyName(const PretrainOptions& options) {
  if (options.target == PretrainTarget::kViewpoint)
    return "azimuth-bin accuracy (" + std::to_string(options.view_bins) +
           " bins)";
  return "accuracy (" + std::to_string(PretrainNumClasses(options)) +
         " classes)";
}

std::string PretrainOutputLayout(const PretrainOptions& options) {
  std::ostringstream s;
  s << PretrainNumClasses(options) << " outputs, ";
  if (options.target == PretrainTarget::kViewpoint) {
    const ViewpointLayout v = LayoutOf(options);
    s << "category softmax 0.." << eval::kNumCategories - 1
      << ", then per category c softmaxes of " << v.azimuth_bins << " azimuth, "
      << v.elevation_bins << " elevation [" << kElevationMin << ", "
      << kElevationMax << "), " << v.theta_bins << " theta [" << kThetaMin
      << ", " << kThetaMax << ") bins from " << eval::kNumCategories
      << " + c * " << v.angles();
  } else {
    s << "output k = category k / " << PretrainClassesPerCategory(options);
  }
  return s.str();
}

int PretrainElevationBin(double elevation_degrees, int bins) {
  return ClampedBin(elevation_degrees, kElevationMin, kElevationMax, bins);
}

int PretrainThetaBin(double theta_degrees, int bins) {
  return ClampedBin(theta_degrees, kThetaMin, kThetaMax, bins);
}

int PretrainLabel(const PretrainOptions& options, int class_id, int instance,
                  const render::PoseDegrees& shown) {
  switch (options.target) {
    case PretrainTarget::kCategory:
      return class_id;
    case PretrainTarget::kInstance:
      return class_id * options.cad_per_class + instance;
    case PretrainTarget::kInstanceView:
      return (class_id * options.cad_per_class + instance) * options.view_bins +
             eval::AzimuthBin(shown.azimuth, options.view_bins);
    case PretrainTarget::kViewpoint: {
      const ViewpointLayout v = LayoutOf(options);
      const int a = eval::AzimuthBin(shown.azimuth, v.azimuth_bins);
      const int e = PretrainElevationBin(shown.elevation, v.elevation_bins);
      const int t = PretrainThetaBin(shown.theta, v.theta_bins);
      return ((class_id * v.azimuth_bins + a) * v.elevation_bins + e) *
                 v.theta_bins +
             t;
    }
  }
  return class_id;
}

PretrainBatchScore ScorePretrainBatch(const PretrainOptions& options,
                                      const float* logits, const int* labels,
                                      int batch, float* grad_logits) {
  PretrainBatchScore score;
  const int width = PretrainNumClasses(options);
  if (options.target != PretrainTarget::kViewpoint) {
    score.loss =
        network::SoftmaxCrossEntropy(logits, labels, batch, width, grad_logits);
    const int per_category = PretrainClassesPerCategory(options);
    for (int n = 0; n < batch; ++n) {
      const int best = ArgMax(logits + int64_t(n) * width, width);
      score.correct += best == labels[n];
      score.category_correct += best / per_category == labels[n] / per_category;
    }
    return score;
  }
  const ViewpointLayout v = LayoutOf(options);
  if (grad_logits)
    std::fill(grad_logits, grad_logits + int64_t(batch) * width, 0.f);
  double loss_sum = 0;
  for (int n = 0; n < batch; ++n) {
    int label = labels[n];
    const int t = label % v.theta_bins;
    label /= v.theta_bins;
    const int e = label % v.elevation_bins;
    label /= v.elevation_bins;
    const int a = label % v.azimuth_bins;
    const int c = label / v.azimuth_bins;
    const float* row = logits + int64_t(n) * width;
    float* grad_row = grad_logits ? grad_logits + int64_t(n) * width : nullptr;
    // (offset, size, target) of the four softmaxes of this sample.
    const int offset = v.angle_offset(c);
    const int softmaxes[4][3] = {
        {0, eval::kNumCategories, c},
        {offset, v.azimuth_bins, a},
        {offset + v.azimuth_bins, v.elevation_bins, e},
        {offset + v.azimuth_bins + v.elevation_bins, v.theta_bins, t}};
    for (const auto& [begin, size, target] : softmaxes) {
      // One row at a time: the gradient of its loss, scaled to the batch
      // mean below.
      loss_sum += network::SoftmaxCrossEntropy(
          row + begin, &target, 1, size, grad_row ? grad_row + begin : nullptr);
    }
    score.category_correct += ArgMax(row, eval::kNumCategories) == c;
    score.correct += ArgMax(row + offset, v.azimuth_bins) == a;
  }
  if (grad_logits) {
    for (int64_t i = 0; i < int64_t(batch) * width; ++i)
      grad_logits[i] /= batch;
  }
  score.loss = loss_sum / batch;
  return score;
}

}  // namespace posereg::train
