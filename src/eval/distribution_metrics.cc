#include "src/eval/distribution_metrics.h"

#include <glog/logging.h>

#include <algorithm>
#include <cmath>
#include <utility>

#include "src/so3/matrix_fisher.h"
#include "src/util/random.h"

namespace posereg::eval {

CredibleLevel EstimateCredibleLevel(const so3::Mat3<double>& parameter,
                                    const so3::Mat3<double>& truth, int draws,
                                    uint64_t seed, uint64_t index) {
  CHECK_GT(draws, 0);
  const so3::MatrixFisherSampler sampler(parameter);
  const so3::Mat3<double> mode = so3::MatrixFisherMode(sampler.svd());
  // Random runs its seed through SplitMix64; seed + index times an odd
  // constant is one-to-one in the index, so every object has its own
  // stream (util::DeriveSeed's accumulation maps distinct pairs together
  // too often, src/train/pretrainer.cc).
  util::Random generator(seed + index * 0x9E3779B97F4A7C15ull);
  const double truth_score = parameter.cwiseProduct(truth).sum();
  int above = 0;
  std::vector<double> angles(draws);
  for (int k = 0; k < draws; ++k) {
    const so3::Mat3<double> R = sampler.Draw(&generator);
    if (parameter.cwiseProduct(R).sum() > truth_score) ++above;
    angles[k] = GeodesicErrorDegrees(mode, R);
  }
  CredibleLevel out;
  out.level = static_cast<double>(above) / draws;
  out.median_spread_deg = Median(std::move(angles));
  return out;
}

double MedianSpreadDegrees(const so3::Mat3<double>& parameter, int draws,
                           uint64_t seed) {
  const so3::Mat3<double> mode =
      so3::MatrixFisherMode(so3::ComputeProperSvd(parameter));
  return EstimateCredibleLevel(parameter, mode, draws, seed, 0)
      .median_spread_deg;
}

DistributionReport EvaluateDistributions(
    const std::vector<DistributionSample>& samples, int draws, uint64_t seed) {
  const int64_t n = static_cast<int64_t>(samples.size());
  std::vector<double> log_likelihood(n);
  std::vector<CredibleLevel> levels(n);
#pragma omp parallel for schedule(dynamic, 16)
  for (int64_t i = 0; i < n; ++i) {
    log_likelihood[i] =
        so3::MatrixFisherLogDensity(samples[i].parameter, samples[i].truth);
    levels[i] = EstimateCredibleLevel(samples[i].parameter, samples[i].truth,
                                      draws, seed, static_cast<uint64_t>(i));
  }

  DistributionReport report;
  report.draws = draws;
  std::array<std::vector<int64_t>, kNumCategories> rows;
  for (int64_t i = 0; i < n; ++i) {
    CHECK(samples[i].class_id >= 0 && samples[i].class_id < kNumCategories)
        << "class id " << samples[i].class_id;
    rows[samples[i].class_id].push_back(i);
  }
  int present = 0;
  for (int c = 0; c < kNumCategories; ++c) {
    if (rows[c].empty()) continue;
    CategoryDistribution category;
    category.count = static_cast<int>(rows[c].size());
    std::vector<double> spreads;
    for (int64_t i : rows[c]) {
      category.mean_log_likelihood += log_likelihood[i];
      for (size_t m = 0; m < kCredibleMasses.size(); ++m) {
        if (levels[i].level < kCredibleMasses[m])
          category.fraction_inside[m] += 1;
      }
      spreads.push_back(levels[i].median_spread_deg);
    }
    category.mean_log_likelihood /= category.count;
    for (double& f : category.fraction_inside) f /= category.count;
    category.median_spread_deg = Median(spreads);

    report.mean_log_likelihood += category.mean_log_likelihood;
    for (size_t m = 0; m < kCredibleMasses.size(); ++m)
      report.mean_fraction_inside[m] += category.fraction_inside[m];
    report.mean_spread_deg += category.median_spread_deg;
    report.categories[c] = category;
    ++present;
  }
  if (present > 0) {
    report.mean_log_likelihood /= present;
    for (double& f : report.mean_fraction_inside) f /= present;
    report.mean_spread_deg /= present;
  }
  return report;
}

std::optional<DistributionReport> EvaluatePredictedDistributions(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth, int draws,
    uint64_t seed) {
  if (predictions.empty()) return std::nullopt;
  for (const PosePrediction& p : predictions) {
    if (!p.fisher_parameter.has_value()) return std::nullopt;
  }
  const std::vector<const PosePrediction*> matched =
      PredictionsInGroundTruthOrder(predictions, ground_truth);
  std::vector<DistributionSample> samples;
  samples.reserve(ground_truth.size());
  for (size_t i = 0; i < ground_truth.size(); ++i) {
    samples.push_back({ground_truth[i].class_id, *matched[i]->fisher_parameter,
                       ground_truth[i].rotation});
  }
  return EvaluateDistributions(samples, draws, seed);
}

}  // namespace posereg::eval
