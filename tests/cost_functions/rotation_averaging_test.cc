#include "cost_functions/rotation_averaging.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "tests/cost_functions/random_rotations.h"

namespace posereg::cost_functions {
namespace {

using testing::Mat3d;
using testing::RandomAxisAngle;
using testing::RandomRotation;
using testing::RandomUnitVector;
using testing::Vec3d;

constexpr double kPi = so3::kPi;
constexpr RotationParam kBothParams[] = {RotationParam::kQuaternion,
                                         RotationParam::kAxisAngle};

double ErrorDeg(const Mat3d& a, const Mat3d& b) {
  return so3::RadToDeg(so3::GeodesicDistance(a, b));
}

RotationAveragingOptions Options(RotationParam param, RobustLoss loss,
                                 double scale = 0.1) {
  RotationAveragingOptions options;
  options.parameterization = param;
  options.loss = loss;
  options.loss_scale = scale;
  return options;
}

TEST(RotationAveragingTest, IdenticalInputsAreRecovered) {
  std::mt19937 rng(41);
  for (RotationParam param : kBothParams) {
    const Mat3d truth = RandomRotation(&rng);
    const std::vector<Mat3d> rotations(7, truth);
    const RotationAveragingResult result =
        AverageRotations(rotations, {}, Options(param, RobustLoss::kNone));
    ASSERT_TRUE(result.success) << result.message;
    EXPECT_LT(so3::GeodesicDistance(result.rotation, truth), 1e-6);
  }
}

// Noise-free but informative inputs: pairs truth Exp(+-v_k) with equal
// weights, whose geodesic mean is exactly the truth by symmetry (the Log
// residuals at the truth cancel in pairs, for every loss). The solver starts
// 1 rad away, so it has to do the work; the result is checked to 1e-6 rad.
TEST(RotationAveragingTest, SymmetricNoiseFreeInputsRecoveredFromFarStart) {
  std::mt19937 rng(42);
  for (RotationParam param : kBothParams) {
    for (RobustLoss loss : {RobustLoss::kNone, RobustLoss::kHuber,
                            RobustLoss::kCauchy, RobustLoss::kSoftLOne}) {
      for (int seed = 0; seed < 3; ++seed) {
        const Mat3d truth = RandomRotation(&rng);
        std::vector<Mat3d> rotations;
        std::vector<double> weights;
        for (int k = 0; k < 6; ++k) {
          const Vec3d v = RandomAxisAngle(&rng, 0.05, 0.6);
          const double weight = 0.5 + k;
          rotations.push_back(truth * so3::Exp(v));
          rotations.push_back(truth * so3::Exp(Vec3d(-v)));
          weights.insert(weights.end(), {weight, weight});
        }
        RotationAveragingOptions options = Options(param, loss, 0.2);
        options.initial_rotation =
            Mat3d(truth * so3::Exp(Vec3d(RandomUnitVector(&rng) * 1.0)));
        const RotationAveragingResult result =
            AverageRotations(rotations, weights, options);
        ASSERT_TRUE(result.success) << result.message;
        EXPECT_LT(so3::GeodesicDistance(result.rotation, truth), 1e-6)
            << RobustLossName(loss) << " " << result.message;
        EXPECT_LT(result.final_cost, result.initial_cost);
        EXPECT_GT(result.iterations, 0);
      }
    }
  }
}

// The same around a mean at angle pi - 0.005: the inputs straddle angle pi,
// so their Log vectors (and the axis-angle iterates) jump between antipodal
// chart points; the result must not care.
TEST(RotationAveragingTest, MeanNearAnglePiIsRecovered) {
  std::mt19937 rng(45);
  for (RotationParam param : kBothParams) {
    for (int seed = 0; seed < 3; ++seed) {
      const Mat3d truth =
          so3::Exp(Vec3d(RandomUnitVector(&rng) * (kPi - 0.005)));
      std::vector<Mat3d> rotations;
      for (int k = 0; k < 5; ++k) {
        const Vec3d v = RandomAxisAngle(&rng, 0.02, 0.3);
        rotations.push_back(truth * so3::Exp(v));
        rotations.push_back(truth * so3::Exp(Vec3d(-v)));
      }
      RotationAveragingOptions options =
          Options(param, seed == 0 ? RobustLoss::kNone : RobustLoss::kCauchy);
      options.initial_rotation =
          Mat3d(truth * so3::Exp(Vec3d(RandomUnitVector(&rng) * 0.5)));
      const RotationAveragingResult result =
          AverageRotations(rotations, {}, options);
      ASSERT_TRUE(result.success) << result.message;
      EXPECT_LT(so3::GeodesicDistance(result.rotation, truth), 1e-6)
          << result.message;
    }
  }
}

// Two rotations at distance theta with weights a, b: the L2 mean lies on the
// geodesic between them, at fraction t = b / (a + b) from the first one
// (minimiser of a (t theta)^2 + b ((1 - t) theta)^2).
TEST(RotationAveragingTest, TwoWeightedRotationsGiveTheWeightedGeodesicPoint) {
  std::mt19937 rng(43);
  for (RotationParam param : kBothParams) {
    for (int trial = 0; trial < 5; ++trial) {
      const Mat3d first = RandomRotation(&rng);
      const Vec3d step = RandomAxisAngle(&rng, 0.3, 2.0);
      const Mat3d second = first * so3::Exp(step);
      const double a = 1.0 + trial, b = 3.0;
      const Mat3d expected = first * so3::Exp(Vec3d(step * (b / (a + b))));
      const RotationAveragingResult result = AverageRotations(
          {first, second}, {a, b}, Options(param, RobustLoss::kNone));
      ASSERT_TRUE(result.success) << result.message;
      EXPECT_LT(so3::GeodesicDistance(result.rotation, expected), 1e-6);
    }
  }
}

// A weight of 0 removes an input.
TEST(RotationAveragingTest, ZeroWeightInputIsIgnored) {
  std::mt19937 rng(44);
  const Mat3d truth = RandomRotation(&rng);
  const std::vector<Mat3d> rotations = {truth, truth, RandomRotation(&rng)};
  const RotationAveragingResult result =
      AverageRotations(rotations, {1.0, 2.0, 0.0},
                       Options(RotationParam::kAxisAngle, RobustLoss::kNone));
  ASSERT_TRUE(result.success) << result.message;
  EXPECT_LT(so3::GeodesicDistance(result.rotation, truth), 1e-9);
}

struct OutlierProblem {
  Mat3d truth;
  std::vector<Mat3d> rotations;
};

// n inputs (a multiple of 10): every i with i % 10 < 3 (30%) is a uniformly
// random rotation, the others are truth Exp(n_i), n_i ~ N(0, (1 deg)^2 I).
OutlierProblem MakeOutlierProblem(unsigned seed, int n = 100) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, so3::DegToRad(1.0));
  OutlierProblem problem;
  problem.truth = RandomRotation(&rng);
  for (int i = 0; i < n; ++i) {
    if (i % 10 < 3) {
      problem.rotations.push_back(RandomRotation(&rng));
    } else {
      const Vec3d n_i(noise(rng), noise(rng), noise(rng));
      problem.rotations.push_back(problem.truth * so3::Exp(n_i));
    }
  }
  return problem;
}

// 30% uniformly random outliers among 100 inputs, inlier noise 1 deg per
// axis. Loss scale 0.05 rad (about 3 sigma; the inliers' residual norms have
// RMS sqrt(3) deg = 0.03 rad). Huber and SoftLOne keep a bounded pull from
// every outlier (about 0.3 deg of bias here), Cauchy's pull vanishes with the
// distance, so Cauchy also lands on the inliers-only L2 mean.
TEST(RotationAveragingTest, RobustLossesSurviveThirtyPercentOutliers) {
  for (unsigned seed : {1u, 2u, 3u, 4u, 5u}) {
    const OutlierProblem problem = MakeOutlierProblem(seed);
    std::vector<Mat3d> inliers;
    for (size_t i = 0; i < problem.rotations.size(); ++i) {
      if (i % 10 >= 3) inliers.push_back(problem.rotations[i]);
    }
    // The starting point alone is already near the inliers.
    EXPECT_LT(ErrorDeg(RobustInitialRotation(
                           problem.rotations,
                           std::vector<double>(problem.rotations.size(), 1.0)),
                       problem.truth),
              5.0);
    for (RotationParam param : kBothParams) {
      const RotationAveragingResult inlier_mean =
          AverageRotations(inliers, {}, Options(param, RobustLoss::kNone));
      ASSERT_TRUE(inlier_mean.success) << inlier_mean.message;
      double robust_error = 0.0;
      for (RobustLoss loss :
           {RobustLoss::kHuber, RobustLoss::kCauchy, RobustLoss::kSoftLOne}) {
        const RotationAveragingResult result =
            AverageRotations(problem.rotations, {}, Options(param, loss, 0.05));
        ASSERT_TRUE(result.success) << result.message;
        EXPECT_TRUE(result.converged) << result.message;
        const double error = ErrorDeg(result.rotation, problem.truth);
        EXPECT_LT(error, 1.0) << "seed " << seed << " " << RobustLossName(loss);
        robust_error = std::max(robust_error, error);
        if (loss == RobustLoss::kCauchy) {
          EXPECT_LT(ErrorDeg(result.rotation, inlier_mean.rotation), 0.1)
              << "seed " << seed;
        }
      }
      // Sanity check: plain L2 is pulled away by the outliers.
      const RotationAveragingResult l2 = AverageRotations(
          problem.rotations, {}, Options(param, RobustLoss::kNone));
      ASSERT_TRUE(l2.success) << l2.message;
      const double l2_error = ErrorDeg(l2.rotation, problem.truth);
      EXPECT_GT(l2_error, 2.0) << "seed " << seed;
      EXPECT_GT(l2_error, 3.0 * robust_error) << "seed " << seed;
    }
  }
}

// Widely spread inputs (uniformly random rotations, Cauchy at 0.3 rad: the
// cost is nearly flat and has many stationary points, like a category whose
// viewpoints cover most of SO(3)): refining from every candidate never ends
// higher than from the best-median one alone (that start is among them), and
// on some inputs ends clearly lower.
TEST(RotationAveragingTest, MoreStartsNeverEndHigherAndSometimesLower) {
  int lower = 0;
  for (unsigned seed : {1u, 2u, 3u, 4u, 5u, 6u, 7u, 8u}) {
    std::mt19937 rng(seed);
    std::vector<Mat3d> rotations;
    for (int i = 0; i < 300; ++i) rotations.push_back(RandomRotation(&rng));
    RotationAveragingOptions options =
        Options(RotationParam::kQuaternion, RobustLoss::kCauchy, 0.3);
    const RotationAveragingResult one = AverageRotations(rotations, {}, options);
    options.num_starts = 1 + kMaxInitCandidates;
    const RotationAveragingResult many =
        AverageRotations(rotations, {}, options);
    ASSERT_TRUE(one.success && many.success) << one.message << many.message;
    EXPECT_LE(many.final_cost, one.final_cost) << "seed " << seed;
    if (many.final_cost < one.final_cost - 1e-3 * one.final_cost) ++lower;
  }
  EXPECT_GE(lower, 1);
}

TEST(RotationAveragingTest, BadInputsGiveAClearError) {
  const Mat3d R = Mat3d::Identity();
  RotationAveragingOptions options;
  RotationAveragingResult result = AverageRotations({}, {}, options);
  EXPECT_FALSE(result.success);
  EXPECT_NE(result.message.find("no rotations"), std::string::npos);

  result = AverageRotations({R, R}, {1.0}, options);
  EXPECT_FALSE(result.success);
  EXPECT_NE(result.message.find("weights.size() = 1"), std::string::npos);

  result = AverageRotations({R, R}, {1.0, -2.0}, options);
  EXPECT_FALSE(result.success);
  EXPECT_NE(result.message.find("weights[1] = -2"), std::string::npos);

  result = AverageRotations({R, R}, {0.0, 0.0}, options);
  EXPECT_FALSE(result.success);
  EXPECT_NE(result.message.find("sum to 0"), std::string::npos);

  result = AverageRotations({R, Mat3d(2.0 * R)}, {}, options);
  EXPECT_FALSE(result.success);
  EXPECT_NE(result.message.find("rotations[1]"), std::string::npos);

  options.loss = RobustLoss::kHuber;
  options.loss_scale = -1.0;
  result = AverageRotations({R}, {}, options);
  EXPECT_FALSE(result.success);
  EXPECT_NE(result.message.find("loss_scale = -1"), std::string::npos);

  options.loss_scale = 0.1;
  options.max_iterations = 0;
  std::string error;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_NE(error.find("max_iterations = 0"), std::string::npos);

  options.max_iterations = 100;
  options.num_starts = 0;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_NE(error.find("num_starts = 0"), std::string::npos);
}

TEST(WeightedMedianTest, SmallCases) {
  EXPECT_EQ(WeightedMedian({3.0, 1.0, 2.0}, {1.0, 1.0, 1.0}), 2.0);
  EXPECT_EQ(WeightedMedian({3.0, 1.0, 2.0}, {5.0, 1.0, 1.0}), 3.0);
  EXPECT_EQ(WeightedMedian({3.0, 1.0, 2.0}, {1.0, 5.0, 1.0}), 1.0);
  EXPECT_EQ(WeightedMedian({4.0, 1.0}, {1.0, 1.0}), 1.0);
}

TEST(RobustLossNameTest, ParsesItsOwnNames) {
  for (RobustLoss loss : {RobustLoss::kNone, RobustLoss::kHuber,
                          RobustLoss::kCauchy, RobustLoss::kSoftLOne}) {
    RobustLoss parsed = RobustLoss::kNone;
    EXPECT_TRUE(ParseRobustLoss(RobustLossName(loss), &parsed));
    EXPECT_EQ(parsed, loss);
  }
  RobustLoss parsed;
  EXPECT_FALSE(ParseRobustLoss("tukey", &parsed));
}

}  // namespace
}  // namespace posereg::cost_functions
