// Viewpoint metrics with ground-truth boxes
// (../shared/docs/pascal3d_conventions.md, "Metrics (ground-truth boxes)").
//
// Per sample: the geodesic error
//   d(R1, R2) = || log(R1^T R2) ||_F / sqrt(2) = | Log(R1^T R2) |, in degrees.
// Per category: MedErr = median of the errors (mean of the two middle values
// for an even count, as MATLAB's and numpy's median) and
// Acc@pi/6 = fraction of samples with error <= 30 degrees.
// Over categories: the unweighted means of the per-category numbers over the
// categories present; with all 12 present that is the paper's headline number.
//
// Both evaluation modes of `posereg eval` (predictions CSV, and pose heads run
// on a feature cache) end in EvaluatePredictions.
#ifndef POSEREG_SRC_EVAL_METRICS_H_
#define POSEREG_SRC_EVAL_METRICS_H_

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "src/so3/rotation.h"

namespace posereg::eval {

constexpr int kNumCategories = 12;
// Acc@pi/6 threshold.
constexpr double kAccuracyThresholdDegrees = 30.0;
// Acc@pi/18, the finer accuracy later work reports beside Acc@pi/6.
constexpr double kFineAccuracyThresholdDegrees = 10.0;
// Errors within this distance of a threshold count as equal to it. Whole-
// degree viewpoints that differ by exactly 30 degrees come out of the
// floating-point chain (angles -> R -> Log) a few 1e-15 degrees off; without
// the tolerance the side of the threshold they land on would be rounding
// noise. It is far below any annotation precision.
constexpr double kThresholdToleranceDegrees = 1e-9;

// Where a sample was read from, for error messages (empty when it came from
// memory).
struct SourceLocation {
  std::string file;
  int line = 0;
};

// One predicted rotation (world-to-camera, the conventions doc's
// R = Rz(t) Rx(e - pi/2) Rz(-a)) for the object `sample_id` of class
// `class_id` (index into data::Pascal3dClasses()).
struct PosePrediction {
  std::string sample_id;
  int class_id = -1;
  so3::Mat3<double> rotation = so3::Mat3<double>::Identity();
  SourceLocation source;
  // A predicted distribution's matrix Fisher parameter A (rotation = its
  // mode), from a matrix Fisher head: distribution_metrics.h.
  std::optional<so3::Mat3<double>> fisher_parameter;
};

// The ground-truth rotation of one test object, same conventions.
struct PoseGroundTruth {
  std::string sample_id;
  int class_id = -1;
  so3::Mat3<double> rotation = so3::Mat3<double>::Identity();
  SourceLocation source;
};

// d(R1, R2) = | Log(R1^T R2) | in degrees, in [0, 180].
double GeodesicErrorDegrees(const so3::Mat3<double>& R1,
                            const so3::Mat3<double>& R2);

// Median as MATLAB/numpy: the middle value for an odd count, the mean of the
// two middle values for an even count. NaN for an empty input.
double Median(std::vector<double> values);

// error <= 30 degrees (within kThresholdToleranceDegrees).
bool WithinAccuracyThreshold(double error_degrees);

struct CategoryMetrics {
  int count = 0;                // samples of this category
  double median_error_deg = 0;  // MedErr
  double accuracy = 0;          // Acc@pi/6, fraction in [0, 1]
  double accuracy_pi18 = 0;     // Acc@pi/18: error <= 10 degrees
};

// MedErr, Acc@pi/6 and Acc@pi/18 of one category's errors (degrees);
// count == 0 and NaN values for an empty input.
CategoryMetrics ComputeCategoryMetrics(const std::vector<double>& errors_deg);

// The mean over categories of their MedErr (degrees), over the categories
// with errors; NaN when none has.
double MeanMedianError(const std::vector<std::vector<double>>& errors_deg);

// How much `after` improves on `before`, two sets of errors (degrees) of the
// same objects in the same order (errors[category][object]):
//   improvement = MeanMedianError(before) - MeanMedianError(after),
// and its standard error by the paired bootstrap: `resamples` draws of the
// objects with replacement within each category (the same draw for both
// sets), the standard deviation of the draws' improvements. Deterministic for
// a seed. For model selection by the one-standard-error rule: prefer the
// simpler model unless the other beats it by more than standard_error.
struct PairedImprovement {
  double improvement = 0;
  double standard_error = 0;
};
PairedImprovement PairedMedianErrorImprovement(
    const std::vector<std::vector<double>>& before,
    const std::vector<std::vector<double>>& after, int resamples = 500,
    uint64_t seed = 1);

struct SampleError {
  std::string sample_id;
  int class_id = -1;
  double error_deg = 0;
};

struct EvalReport {
  // In ground-truth order.
  std::vector<SampleError> samples;
  // Indexed by class id; empty for categories without samples.
  std::array<std::optional<CategoryMetrics>, kNumCategories> categories;
  int num_categories_present = 0;
  // Unweighted means over the categories present (NaN when none is).
  double mean_median_error_deg = 0;
  double mean_accuracy = 0;
  double mean_accuracy_pi18 = 0;

  bool AllCategoriesPresent() const {
    return num_categories_present == kNumCategories;
  }
};

// The report's sample errors (degrees) per category, indexed by class id,
// in ground-truth order: two reports of the same ground truth pair up
// sample by sample (PairedMedianErrorImprovement).
std::vector<std::vector<double>> ErrorsByCategory(const EvalReport& report);

// Checks that predictions and ground truth describe the same samples: class
// ids valid, sample ids unique in each list, every prediction has a
// ground-truth sample of the same class and every ground-truth sample a
// prediction. Returns the first problem as one line naming file, line and
// field (using the SourceLocations), or nullopt.
std::optional<std::string> CheckPredictionsMatch(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth);

// The prediction of every ground-truth sample (same sample id), in
// ground-truth order. Precondition: CheckPredictionsMatch(predictions,
// ground_truth) returns nullopt (checked; a violation aborts).
std::vector<const PosePrediction*> PredictionsInGroundTruthOrder(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth);

// Per-sample errors and per-category metrics. Precondition:
// CheckPredictionsMatch(predictions, ground_truth) returns nullopt (checked;
// a violation is a programming error and aborts).
EvalReport EvaluatePredictions(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_METRICS_H_
