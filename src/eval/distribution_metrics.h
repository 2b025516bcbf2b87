// Metrics of predicted distributions over SO(3) (matrix Fisher heads,
// src/so3/matrix_fisher.h), beside the point metrics of metrics.h:
//
// - log-likelihood log p(R_gt | A) in nats, relative to the uniform
//   distribution (which scores 0): its mean per category;
// - calibration: the fraction of ground truths inside the predicted
//   credible region of mass m, for m = 50%, 80%, 95%. The region of mass m
//   is the highest-density set {R : tr(A^T R) > t_m} holding mass m; the
//   truth is inside it when P(tr(A^T R) > tr(A^T R_gt)) < m under p(. | A),
//   estimated from `draws` samples of the distribution. Calibrated
//   predictions put m of the truths inside (over-confident ones fewer);
// - spread: the median, over draws, of the angle between a draw and the
//   mode, in degrees; its median per category.
#ifndef POSEREG_SRC_EVAL_DISTRIBUTION_METRICS_H_
#define POSEREG_SRC_EVAL_DISTRIBUTION_METRICS_H_

#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "src/eval/metrics.h"
#include "src/so3/rotation.h"

namespace posereg::eval {

// Masses of the credible regions of the calibration table.
inline constexpr std::array<double, 3> kCredibleMasses = {0.5, 0.8, 0.95};
// Draws per prediction for the credible levels and the spread: the level of
// a truth is then known to about 0.5 / sqrt(draws) = 0.016.
inline constexpr int kDefaultDistributionDraws = 1000;

struct DistributionSample {
  int class_id = -1;
  so3::Mat3<double> parameter = so3::Mat3<double>::Zero();  // A
  so3::Mat3<double> truth = so3::Mat3<double>::Identity();
};

struct CategoryDistribution {
  int count = 0;
  double mean_log_likelihood = 0;
  std::array<double, kCredibleMasses.size()> fraction_inside{};
  double median_spread_deg = 0;
};

struct DistributionReport {
  std::array<std::optional<CategoryDistribution>, kNumCategories> categories;
  // Unweighted means over the categories present.
  double mean_log_likelihood = 0;
  std::array<double, kCredibleMasses.size()> mean_fraction_inside{};
  double mean_spread_deg = 0;
  int draws = 0;
};

// Per-sample credible level P(tr(A^T R) > tr(A^T R_gt)) under p(. | A) and
// the median angle (degrees) of the draws from the mode, from `draws` draws
// of a generator seeded by (seed, index): the same numbers on any thread
// count.
struct CredibleLevel {
  double level = 0;
  double median_spread_deg = 0;
};
CredibleLevel EstimateCredibleLevel(const so3::Mat3<double>& parameter,
                                    const so3::Mat3<double>& truth, int draws,
                                    uint64_t seed, uint64_t index);
// The spread alone: the median angle (degrees) between `draws` draws of
// p(. | A) and its mode.
double MedianSpreadDegrees(const so3::Mat3<double>& parameter,
                           int draws = kDefaultDistributionDraws,
                           uint64_t seed = 1);

// The report over samples of valid class ids (0..11); OpenMP over samples.
DistributionReport EvaluateDistributions(
    const std::vector<DistributionSample>& samples,
    int draws = kDefaultDistributionDraws, uint64_t seed = 1);

// The report of predictions that all carry a fisher_parameter (nullopt when
// one does not), each scored against its ground-truth sample (same sample
// id; CheckPredictionsMatch holds: checked).
std::optional<DistributionReport> EvaluatePredictedDistributions(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth,
    int draws = kDefaultDistributionDraws, uint64_t seed = 1);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_DISTRIBUTION_METRICS_H_
