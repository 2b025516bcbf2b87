// Joint detection and viewpoint metrics
// (../shared/docs/pascal3d_conventions.md, "Detection metrics"): AP, AVP with
// N azimuth bins, and ARP_theta (geodesic error < theta).
//
// For one class:
//  1. Ground truth: the objects of the class, difficult ones removed (so
//     detections on them are false positives). N_gt = their number.
//  2. Matching, per image, detections in stored order: a detection's best
//     ground truth is the one of highest IoU (the first on ties); it is a
//     true positive when that IoU >= 0.5 and that ground truth is not yet
//     matched (it is then matched); otherwise a false positive. A true
//     positive has the correct view when the view criterion holds against
//     its matched ground truth.
//  3. All detections sorted by score, descending (stable: ties keep stored
//     order); after the i-th: prec_i = TP_i / i, acc_i = TPview_i / i,
//     rec_i = TP_i / N_gt.
//  4. AP = VOCap(rec, prec), AVP or ARP = VOCap(rec, acc), VOCap being the
//     all-point interpolated area of VOC2010+:
//       mrec = [0, rec, 1], mpre = [0, prec, 0],
//       mpre_i = max(mpre_i, mpre_{i+1}) from the right,
//       AP = sum over i with mrec_i != mrec_{i-1} of (mrec_i - mrec_{i-1})
//       mpre_i.
// Boxes are [x1 y1 x2 y2] one-based inclusive pixels, so widths are
// x2 - x1 + 1 (VOC's "+1 widths").
//
// A ground-truth object without a usable viewpoint still counts in N_gt
// (the detector should find it) but a detection matched to it never has the
// correct view, and it has no detected-box error.
//
// Detected-box MedErr (the pose regression paper's table with detected
// boxes), for one class: every non-difficult ground-truth box with a
// viewpoint takes, among the detections of its class in its image, the one
// of largest IoU with it (ties: the higher score, then the earlier one in
// the list), whatever that IoU; its error is GeodesicErrorDegrees(R_gt,
// R_det). A box that no detection overlaps (IoU 0 with every one) has no
// error: it is counted as "no detection" and left out of the median. A
// detection may serve several boxes; no IoU threshold and no score order
// are involved.
#ifndef POSEREG_SRC_EVAL_DETECTION_METRICS_H_
#define POSEREG_SRC_EVAL_DETECTION_METRICS_H_

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "src/eval/metrics.h"

namespace posereg::eval {

struct Box {
  double x1 = 0, y1 = 0, x2 = 0, y2 = 0;
};

// Intersection over union with +1 widths; 0 when the boxes do not overlap
// (intersection width or height <= 0).
double BoxIoU(const Box& a, const Box& b);

// VOCap of a recall / precision curve (same length, in detection order).
double VocAveragePrecision(const std::vector<double>& recall,
                           const std::vector<double>& precision);

// Azimuth bin (0-based) of N bins: bin k is centred at k * 360 / N, bin 0
// covers [360 - 180/N, 360) and [0, 180/N). Any finite azimuth (degrees) is
// first reduced mod 360.
int AzimuthBin(double azimuth_deg, int num_bins);

// Viewpoints in degrees as in the annotations.
struct DetectionGroundTruth {
  std::string image_id;
  int class_id = -1;
  Box box;
  bool difficult = false;
  // False when the annotation has no usable angles (see above).
  bool has_viewpoint = true;
  double azimuth_deg = 0, elevation_deg = 0, theta_deg = 0;
};

struct Detection {
  std::string image_id;
  int class_id = -1;
  Box box;
  double score = 0;
  double azimuth_deg = 0, elevation_deg = 0, theta_deg = 0;
};

// When a true positive's view counts as correct.
struct ViewCriterion {
  enum class Kind { kAzimuthBins, kGeodesic };
  Kind kind = Kind::kAzimuthBins;
  int num_bins = 8;                    // kAzimuthBins: AVP_N
  double geodesic_threshold_deg = 30;  // kGeodesic: ARP_theta (strict <)

  static ViewCriterion AzimuthBins(int n);
  static ViewCriterion Geodesic(double threshold_deg);
  // Label for tables: "AVP4", ..., "ARP30".
  std::string Name() const;
  bool Correct(const Detection& detection,
               const DetectionGroundTruth& truth) const;
};

// The curves of one class, in score order.
struct DetectionCurves {
  int num_ground_truth = 0;  // non-difficult objects of the class
  std::vector<double> scores;
  std::vector<bool> true_positive;
  std::vector<bool> correct_view;
  std::vector<double> recall;
  std::vector<double> precision;
  std::vector<double> view_accuracy;
};

DetectionCurves ComputeDetectionCurves(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth, int class_id,
    const ViewCriterion& criterion);

struct DetectionMetrics {
  int num_ground_truth = 0;
  int num_detections = 0;
  int num_true_positives = 0;
  double average_precision = 0;       // AP; NaN when num_ground_truth == 0
  double view_average_precision = 0;  // AVP_N or ARP_theta; NaN likewise
};

DetectionMetrics EvaluateDetections(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth, int class_id,
    const ViewCriterion& criterion);

// The detected-box errors of one class (rule above), in ground-truth order.
struct DetectedBoxErrors {
  std::vector<double> errors_deg;  // one per box that a detection overlaps
  int num_no_detection = 0;        // boxes that no detection overlaps
};

DetectedBoxErrors ComputeDetectedBoxErrors(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth, int class_id);

// The view criteria of the tables: AVP with these azimuth bin counts, and
// ARP_pi/6 (geodesic error < 30 degrees; the released computeARP.m: IoU >=
// 0.5, difficult objects excluded).
constexpr std::array<int, 4> kAvpBinCounts = {4, 8, 16, 24};
constexpr double kArpThresholdDegrees = 30.0;

// Everything the detection tables show for one class.
struct CategoryDetectionMetrics {
  int num_ground_truth = 0;       // non-difficult objects (N_gt)
  int num_difficult = 0;          // left out of N_gt
  int num_without_viewpoint = 0;  // in N_gt, never a correct view
  int num_detections = 0;
  int num_true_positives = 0;
  double average_precision = 0;                    // AP
  std::array<double, 4> view_average_precision{};  // AVP_N, kAvpBinCounts
  double arp = 0;                                  // ARP_pi/6
  // Detected-box errors: their count, their median (NaN when there are
  // none) and the boxes without an overlapping detection.
  int num_errors = 0;
  double median_error_deg = 0;
  int num_no_detection = 0;
};

// One run: the categories with ground truth (N_gt > 0; others are empty),
// and unweighted means over them. The MedErr mean is over the categories
// that have at least one detected-box error.
struct DetectionReport {
  std::array<std::optional<CategoryDetectionMetrics>, kNumCategories>
      categories;
  int num_categories_present = 0;
  int num_categories_with_errors = 0;
  // Detections of classes without ground truth: not evaluated.
  int num_unevaluated_detections = 0;
  double mean_average_precision = 0;                    // NaN when none present
  std::array<double, 4> mean_view_average_precision{};  // NaN likewise
  double mean_arp = 0;
  double mean_median_error_deg = 0;  // NaN when no category has errors
  int num_ground_truth = 0;          // sums over the categories present
  int num_detections = 0;
  int num_no_detection = 0;

  bool AllCategoriesPresent() const {
    return num_categories_present == kNumCategories;
  }
};

// AP, AVP_4/8/16/24, ARP_pi/6 and the detected-box MedErr of every class.
DetectionReport EvaluateDetectionRun(
    const std::vector<Detection>& detections,
    const std::vector<DetectionGroundTruth>& ground_truth);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_DETECTION_METRICS_H_
