// Distribution metrics (src/eval/distribution_metrics.h): truths drawn from
// the predicted distributions themselves are calibrated (each credible
// region holds its mass of them, within binomial error), truths from a
// narrower or a broader distribution than predicted show under- and
// over-confidence, and the mean log-likelihood of truths drawn from
// p(. | A) is its negative entropy, computed from the normaliser's gradient.
#include "src/eval/distribution_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "src/eval/tables.h"
#include "src/so3/matrix_fisher.h"
#include "src/so3/rotation.h"
#include "src/util/random.h"

namespace posereg::eval {
namespace {

using Mat3d = so3::Mat3<double>;

Mat3d RandomRotation(std::mt19937* rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Vector4d q(n(*rng), n(*rng), n(*rng), n(*rng));
  return so3::QuaternionToRotation<double>(q / q.norm());
}

// n samples of class 0 and 1 with parameter A = U diag(s) V^T (random U, V)
// and truths drawn from p(. | truth_scale A).
std::vector<DistributionSample> Samples(const so3::Vec3<double>& s,
                                        double truth_scale, int n,
                                        uint64_t seed) {
  std::mt19937 rng(seed);
  util::Random generator(seed);
  std::vector<DistributionSample> samples;
  for (int i = 0; i < n; ++i) {
    const Mat3d A =
        RandomRotation(&rng) * s.asDiagonal() * RandomRotation(&rng);
    const so3::MatrixFisherSampler truth_distribution(truth_scale * A);
    samples.push_back({i % 2, A, truth_distribution.Draw(&generator)});
  }
  return samples;
}

TEST(DistributionMetricsTest, TruthsFromThePredictionAreCalibrated) {
  const int n = 2000;
  const DistributionReport report =
      EvaluateDistributions(Samples({40, 25, 10}, 1.0, n, 5), 500);
  ASSERT_TRUE(report.categories[0] && report.categories[1]);
  EXPECT_FALSE(report.categories[2].has_value());
  EXPECT_EQ(report.categories[0]->count, n / 2);
  for (size_t m = 0; m < kCredibleMasses.size(); ++m) {
    const double mass = kCredibleMasses[m];
    // Binomial standard error of a fraction over n / 2 samples, plus the
    // levels' own Monte Carlo error (500 draws) folded in generously.
    const double tolerance = 4 * std::sqrt(mass * (1 - mass) / (n / 2)) + 0.02;
    for (int c = 0; c < 2; ++c) {
      EXPECT_NEAR(report.categories[c]->fraction_inside[m], mass, tolerance)
          << "class " << c << ", mass " << mass;
    }
  }
  // E[log p(R | A)] under p(. | A) = tr(diag(s) E[Q]) - log c
  //                                = s . d log c / ds - log c.
  so3::Vec3<double> gradient;
  const so3::Vec3<double> s(40, 25, 10);
  const double log_c = so3::MatrixFisherLogNormaliser(s, &gradient);
  const double negative_entropy = s.dot(gradient) - log_c;
  EXPECT_NEAR(report.mean_log_likelihood, negative_entropy, 0.1);
  EXPECT_GT(report.mean_spread_deg, 0.0);
}

TEST(DistributionMetricsTest, OverAndUnderConfidenceShow) {
  const so3::Vec3<double> s(40, 25, 10);
  // Truths four times as concentrated as predicted: the regions hold more
  // than their mass (the prediction is under-confident) ...
  const DistributionReport narrow =
      EvaluateDistributions(Samples(s, 4.0, 600, 6), 300);
  // ... four times broader: fewer (over-confident).
  const DistributionReport broad =
      EvaluateDistributions(Samples(s, 0.25, 600, 7), 300);
  for (size_t m = 0; m < kCredibleMasses.size(); ++m) {
    EXPECT_GT(narrow.mean_fraction_inside[m], kCredibleMasses[m] + 0.03) << m;
    EXPECT_LT(broad.mean_fraction_inside[m], kCredibleMasses[m] - 0.03) << m;
  }
  // A more concentrated prediction spreads less.
  const DistributionReport sharper =
      EvaluateDistributions(Samples(4.0 * s, 1.0, 100, 8), 300);
  EXPECT_LT(sharper.mean_spread_deg, 0.6 * broad.mean_spread_deg);
}

TEST(DistributionMetricsTest, LevelsDependOnlyOnSeedAndIndex) {
  std::mt19937 rng(9);
  const Mat3d A = 30 * RandomRotation(&rng), truth = RandomRotation(&rng);
  const CredibleLevel a = EstimateCredibleLevel(A, truth, 200, 1, 7);
  const CredibleLevel b = EstimateCredibleLevel(A, truth, 200, 1, 7);
  EXPECT_EQ(a.level, b.level);
  EXPECT_EQ(a.median_spread_deg, b.median_spread_deg);
  // The mode is inside every region; a truth opposite the mode outside.
  const so3::ProperSvd svd = so3::ComputeProperSvd(A);
  EXPECT_EQ(
      EstimateCredibleLevel(A, so3::MatrixFisherMode(svd), 200, 1, 0).level,
      0.0);
  const Mat3d opposite = so3::MatrixFisherMode(svd) *
                         so3::Exp(so3::Vec3<double>(so3::kPi * 0.999, 0, 0));
  EXPECT_GT(EstimateCredibleLevel(A, opposite, 200, 1, 0).level, 0.99);
}

TEST(DistributionMetricsTest, OnlyRunsWhosePredictionsAllCarryADistribution) {
  std::vector<PosePrediction> predictions(2);
  std::vector<PoseGroundTruth> truth(2);
  for (int i = 0; i < 2; ++i) {
    predictions[i].sample_id = truth[i].sample_id = "s" + std::to_string(i);
    predictions[i].class_id = truth[i].class_id = 3;
    predictions[i].fisher_parameter = 5 * Mat3d::Identity();
  }
  const auto report = EvaluatePredictedDistributions(predictions, truth, 100);
  ASSERT_TRUE(report.has_value());
  ASSERT_TRUE(report->categories[3].has_value());
  EXPECT_EQ(report->categories[3]->count, 2);
  // At the mode: log p = tr(A) - log c(5, 5, 5).
  EXPECT_NEAR(report->categories[3]->mean_log_likelihood,
              15 - so3::MatrixFisherLogNormaliser({5, 5, 5}), 1e-12);
  // The tables carry the section and its numbers.
  const std::string markdown =
      ResultsMarkdown({NamedReport("mf", EvalReport(), report)});
  EXPECT_NE(markdown.find("Predicted distributions"), std::string::npos);
  EXPECT_NE(ResultsCsv({NamedReport("mf", EvalReport(), report)})
                .find("LogLikelihood,mf"),
            std::string::npos);
  EXPECT_NE(ResultsJson({NamedReport("mf", EvalReport(), report)})
                .find("\"mean_log_likelihood\""),
            std::string::npos);
  predictions[1].fisher_parameter.reset();
  EXPECT_FALSE(EvaluatePredictedDistributions(predictions, truth).has_value());
}

}  // namespace
}  // namespace posereg::eval
