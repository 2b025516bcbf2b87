#include "src/eval/detection_metrics.h"

#include <glog/logging.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>

#include "src/eval/metrics.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"

namespace posereg::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kMatchIoU = 0.5;

so3::Mat3<double> RotationOf(double azimuth_deg, double elevation_deg,
                             double theta_deg) {
  return so3::ViewpointToRotation(so3::DegToRad(azimuth_deg),
                                  so3::DegToRad(elevation_deg),
                                  so3::DegToRad(theta_deg));
}

double GeodesicErrorOf(const Detection& detection,
                       const DetectionGroundTruth& truth) {
  return GeodesicErrorDegrees(
      RotationOf(truth.azimuth_deg, truth.elevation_deg, truth.theta_deg),
      RotationOf(detection.azimuth_deg, detection.elevation_deg,
                 detection.theta_deg));
}

// Unweighted mean of the non-NaN values; NaN when there is none.
double MeanOfPresent(const std::vector<double>& values) {
  double sum = 0;
  int n = 0;
  for (double v : values) {
    if (std::isnan(v)) continue;
    sum += v;
    ++n;
  }
  return n > 0 ? sum / n : kNaN;
}

}  // namespace

double BoxIoU(const Box& a, const Box& b) {
  const double iw = std::min(a.x2, b.x2) - std::max(a.x1, b.x1) + 1;
  const double ih = std::min(a.y2, b.y2) - std::max(a.y1, b.y1) + 1;
  if (iw <= 0 || ih <= 0) return 0;
  const double intersection = iw * ih;
  const double area_a = (a.x2 - a.x1 + 1) * (a.y2 - a.y1 + 1);
  const double area_b = (b.x2 - b.x1 + 1) * (b.y2 - b.y1 + 1);
  return intersection / (area_a + area_b - intersection);
}

double VocAveragePrecision(const std::vector<double>& recall,
                           const std::vector<double>& precision) {
  CHECK_EQ(recall.size(), precision.size());
  std::vector<double> mrec;
  std::vector<double> mpre;
  mrec.reserve(recall.size() + 2);
  mpre.reserve(recall.size() + 2);
  mrec.push_back(0);
  mpre.push_back(0);
  mrec.insert(mrec.end(), recall.begin(), recall.end());
  mpre.insert(mpre.end(), precision.begin(), precision.end());
  mrec.push_back(1);
  mpre.push_back(0);
  // Precision envelope: the best precision at this recall or beyond.
  for (size_t i = mpre.size() - 1; i-- > 0;) {
    mpre[i] = std::max(mpre[i], mpre[i + 1]);
  }
  double ap = 0;
  for (size_t i = 1; i < mrec.size(); ++i) {
    if (mrec[i] != mrec[i - 1]) ap += (mrec[i] - mrec[i - 1]) * mpre[i];
  }
  return ap;
}

int AzimuthBin(double azimuth_deg, int num_bins) {
  CHECK_GT(num_bins, 0);
  const double width = 360.0 / num_bins;
  // Shift by half a bin so that bin k starts at (k - 1/2) * width.
  double shifted = std::fmod(azimuth_deg + width / 2, 360.0);
  if (shifted < 0) shifted += 360.0;
  const int bin = static_cast<int>(std::floor(shifted / width));
  return std::min(bin, num_bins - 1);  // shifted / width may round up to N
}

ViewCriterion ViewCriterion::AzimuthBins(int n) {
  ViewCriterion c;
  c.kind = Kind::kAzimuthBins;
  c.num_bins = n;
  return c;
}

ViewCriterion ViewCriterion::Geodesic(double threshold_deg) {
  ViewCriterion c;
  c.kind = Kind::kGeodesic;
  c.geodesic_threshold_deg = threshold_deg;
  return c;
}

std::string ViewCriterion::Name() const {
  if (kind == Kind::kAzimuthBins) return "AVP" + std::to_string(num_bins);
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "ARP%g", geodesic_threshold_deg);
  return buffer;
}

bool ViewCriterion::Correct(const Detection& detection,
                            const DetectionGroundTruth& truth) const {
  if (!truth.has_viewpoint) return false;
  if (kind == Kind::kAzimuthBins) {
    return AzimuthBin(detection.azimuth_deg, num_bins) ==
           AzimuthBin(truth.azimuth_deg, num_bins);
  }
  const double error = GeodesicErrorOf(detection, truth);
  // Strict, with the same rounding tolerance as Acc@pi/6: an error that is
  // the threshold up to rounding is not below it.
  return error < geodesic_threshold_deg - kThresholdToleranceDegrees;
}

DetectionCurves ComputeDetectionCurves(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth, int class_id,
    const ViewCriterion& criterion) {
  DetectionCurves curves;
  // Non-difficult ground truth of the class, per image.
  std::map<std::string, std::vector<const DetectionGroundTruth*>> truth_of;
  for (const DetectionGroundTruth& gt : ground_truth) {
    if (gt.class_id != class_id || gt.difficult) continue;
    truth_of[gt.image_id].push_back(&gt);
    ++curves.num_ground_truth;
  }
  std::map<std::string, std::vector<bool>> matched;
  for (const auto& [image, objects] : truth_of) {
    matched[image].assign(objects.size(), false);
  }

  // Matching in stored order (per image, the order among images does not
  // matter since images share no ground truth).
  std::vector<const Detection*> kept;
  std::vector<bool> tp, view;
  for (const Detection& d : detections) {
    if (d.class_id != class_id) continue;
    kept.push_back(&d);
    bool is_tp = false, is_view = false;
    auto it = truth_of.find(d.image_id);
    if (it != truth_of.end()) {
      const auto& objects = it->second;
      double best_iou = -1;
      size_t best = 0;
      for (size_t j = 0; j < objects.size(); ++j) {
        const double iou = BoxIoU(d.box, objects[j]->box);
        if (iou > best_iou) {
          best_iou = iou;
          best = j;
        }
      }
      std::vector<bool>& used = matched[d.image_id];
      if (best_iou >= kMatchIoU && !used[best]) {
        used[best] = true;
        is_tp = true;
        is_view = criterion.Correct(d, *objects[best]);
      }
    }
    tp.push_back(is_tp);
    view.push_back(is_view);
  }

  std::vector<size_t> order(kept.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return kept[a]->score > kept[b]->score;
  });
  int tp_count = 0, view_count = 0;
  for (size_t i = 0; i < order.size(); ++i) {
    const size_t k = order[i];
    tp_count += tp[k];
    view_count += view[k];
    curves.scores.push_back(kept[k]->score);
    curves.true_positive.push_back(tp[k]);
    curves.correct_view.push_back(view[k]);
    const double n = static_cast<double>(i + 1);
    curves.precision.push_back(tp_count / n);
    curves.view_accuracy.push_back(view_count / n);
    curves.recall.push_back(curves.num_ground_truth > 0
                                ? static_cast<double>(tp_count) /
                                      curves.num_ground_truth
                                : kNaN);
  }
  return curves;
}

DetectionMetrics EvaluateDetections(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth, int class_id,
    const ViewCriterion& criterion) {
  const DetectionCurves curves =
      ComputeDetectionCurves(detections, ground_truth, class_id, criterion);
  DetectionMetrics metrics;
  metrics.num_ground_truth = curves.num_ground_truth;
  metrics.num_detections = static_cast<int>(curves.scores.size());
  metrics.num_true_positives = static_cast<int>(std::count(
      curves.true_positive.begin(), curves.true_positive.end(), true));
  if (curves.num_ground_truth == 0) {
    metrics.average_precision = kNaN;
    metrics.view_average_precision = kNaN;
    return metrics;
  }
  metrics.average_precision =
      VocAveragePrecision(curves.recall, curves.precision);
  metrics.view_average_precision =
      VocAveragePrecision(curves.recall, curves.view_accuracy);
  return metrics;
}

DetectedBoxErrors ComputeDetectedBoxErrors(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth, int class_id) {
  std::map<std::string, std::vector<const Detection*>> detections_of;
  for (const Detection& d : detections) {
    if (d.class_id == class_id) detections_of[d.image_id].push_back(&d);
  }
  DetectedBoxErrors out;
  for (const DetectionGroundTruth& gt : ground_truth) {
    if (gt.class_id != class_id || gt.difficult || !gt.has_viewpoint) continue;
    const Detection* best = nullptr;
    double best_iou = 0;  // a detection must overlap (IoU > 0)
    auto it = detections_of.find(gt.image_id);
    if (it != detections_of.end()) {
      for (const Detection* d : it->second) {
        const double iou = BoxIoU(d->box, gt.box);
        if (iou > best_iou ||
            (best != nullptr && iou == best_iou && d->score > best->score)) {
          best_iou = iou;
          best = d;
        }
      }
    }
    if (best == nullptr) {
      ++out.num_no_detection;
    } else {
      out.errors_deg.push_back(GeodesicErrorOf(*best, gt));
    }
  }
  return out;
}

DetectionReport EvaluateDetectionRun(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth) {
  DetectionReport report;
  std::array<int, kNumCategories> detections_per_class{};
  for (const Detection& d : detections) {
    CHECK(d.class_id >= 0 && d.class_id < kNumCategories)
        << "detection class id " << d.class_id;
    ++detections_per_class[d.class_id];
  }
  std::vector<double> ap, arp, med_err;
  std::array<std::vector<double>, kAvpBinCounts.size()> avp;
  for (int c = 0; c < kNumCategories; ++c) {
    CategoryDetectionMetrics m;
    for (const DetectionGroundTruth& gt : ground_truth) {
      if (gt.class_id != c) continue;
      if (gt.difficult) {
        ++m.num_difficult;
      } else if (!gt.has_viewpoint) {
        ++m.num_without_viewpoint;
      }
    }
    const DetectionMetrics arp_metrics =
        EvaluateDetections(detections, ground_truth, c,
                           ViewCriterion::Geodesic(kArpThresholdDegrees));
    m.num_ground_truth = arp_metrics.num_ground_truth;
    if (m.num_ground_truth == 0) {
      report.num_unevaluated_detections += detections_per_class[c];
      continue;
    }
    m.num_detections = arp_metrics.num_detections;
    m.num_true_positives = arp_metrics.num_true_positives;
    m.average_precision = arp_metrics.average_precision;
    m.arp = arp_metrics.view_average_precision;
    for (size_t k = 0; k < kAvpBinCounts.size(); ++k) {
      m.view_average_precision[k] =
          EvaluateDetections(detections, ground_truth, c,
                             ViewCriterion::AzimuthBins(kAvpBinCounts[k]))
              .view_average_precision;
      avp[k].push_back(m.view_average_precision[k]);
    }
    const DetectedBoxErrors errors =
        ComputeDetectedBoxErrors(detections, ground_truth, c);
    m.num_errors = static_cast<int>(errors.errors_deg.size());
    m.median_error_deg = Median(errors.errors_deg);  // NaN when empty
    m.num_no_detection = errors.num_no_detection;

    ++report.num_categories_present;
    if (m.num_errors > 0) ++report.num_categories_with_errors;
    report.num_ground_truth += m.num_ground_truth;
    report.num_detections += m.num_detections;
    report.num_no_detection += m.num_no_detection;
    ap.push_back(m.average_precision);
    arp.push_back(m.arp);
    med_err.push_back(m.median_error_deg);
    report.categories[c] = m;
  }
  report.mean_average_precision = MeanOfPresent(ap);
  for (size_t k = 0; k < kAvpBinCounts.size(); ++k) {
    report.mean_view_average_precision[k] = MeanOfPresent(avp[k]);
  }
  report.mean_arp = MeanOfPresent(arp);
  report.mean_median_error_deg = MeanOfPresent(med_err);
  return report;
}

}  // namespace posereg::eval
