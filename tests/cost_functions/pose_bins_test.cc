#include "cost_functions/pose_bins.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <random>
#include <vector>

#include "cost_functions/pose_losses.h"
#include "src/so3/distance.h"
#include "src/so3/rotation.h"
#include "tests/cost_functions/random_rotations.h"

namespace posereg::cost_functions {
namespace {

using testing::Mat3d;
using testing::RandomAxisAngle;
using testing::RandomRotation;
using testing::Vec3d;

constexpr RotationParam kParam = RotationParam::kBinDelta24;
constexpr int kBins = NumPoseBins(kParam);

constexpr double Degrees(double degrees) { return degrees * so3::kPi / 180; }

PoseBinCentres RandomCentres(std::mt19937* rng) {
  PoseBinCentres centres;
  for (int k = 0; k < kBins; ++k) centres.push_back(RandomRotation(rng));
  return centres;
}

// Smallest geodesic angle between two distinct centres.
double MinimumSeparation(const PoseBinCentres& centres) {
  double smallest = so3::kPi;
  for (size_t a = 0; a < centres.size(); ++a) {
    for (size_t b = a + 1; b < centres.size(); ++b) {
      smallest =
          std::min(smallest, so3::GeodesicDistance(centres[a], centres[b]));
    }
  }
  return smallest;
}

TEST(PoseBinsTest, NameParsesAndSizesFollowTheBinCount) {
  RotationParam parsed;
  ASSERT_TRUE(ParseRotationParam("bin_delta24", &parsed));
  EXPECT_EQ(parsed, kParam);
  EXPECT_EQ(kBins, 24);
  EXPECT_EQ(NumOutputs(kParam), 4 * 24);
  EXPECT_TRUE(HasOwnTrainingLoss(kParam));
  EXPECT_FALSE(IsClassification(kParam));
}

// Decoding is exact on bin centres: a centre's output (score 1 at its bin,
// delta 0) decodes to the centre itself, and the centre is its own bin.
TEST(PoseBinsTest, DecodingIsExactOnBinCentres) {
  std::mt19937 rng(3);
  const PoseBinCentres centres = RandomCentres(&rng);
  for (int k = 0; k < kBins; ++k) {
    EXPECT_EQ(NearestPoseBin(centres, centres[k]), k);
    std::vector<double> output(NumOutputs(kParam));
    RotationToOutput(kParam, centres[k], output.data(), &centres);
    EXPECT_EQ(output[k], 1.0);
    for (int j = kBins; j < NumOutputs(kParam); ++j) EXPECT_EQ(output[j], 0.0);
    EXPECT_LT(
        (OutputToRotation(kParam, output.data(), &centres) - centres[k]).norm(),
        1e-12);
  }
}

// Any rotation round-trips through its output: R -> (bin k, Log(C_k^T R))
// -> C_k Exp(d_k) = R, and the decoded bin is the top score's.
TEST(PoseBinsTest, OutputOfARotationDecodesToIt) {
  std::mt19937 rng(4);
  const PoseBinCentres centres = RandomCentres(&rng);
  for (int trial = 0; trial < 200; ++trial) {
    const Mat3d R = RandomRotation(&rng);
    std::vector<double> output(NumOutputs(kParam));
    RotationToOutput(kParam, R, output.data(), &centres);
    EXPECT_LT((OutputToRotation(kParam, output.data(), &centres) - R).norm(),
              1e-9);
  }
}

// The decoded rotation is C_k Exp(d_k) of the highest score, whatever the
// other bins' deltas; a tie goes to the lowest index.
TEST(PoseBinsTest, DecodingUsesTheTopScoringBinsDelta) {
  std::mt19937 rng(5);
  const PoseBinCentres centres = RandomCentres(&rng);
  std::normal_distribution<double> normal(0, 1);
  std::vector<double> output(NumOutputs(kParam));
  for (double& v : output) v = normal(rng);
  output[7] = 10;
  const double* d = output.data() + kBins + 3 * 7;
  const Mat3d expected = centres[7] * so3::Exp(Vec3d(d[0], d[1], d[2]));
  EXPECT_LT(
      (OutputToRotation(kParam, output.data(), &centres) - expected).norm(),
      1e-12);
  for (int k = 0; k < kBins; ++k) output[k] = 0;
  for (int j = kBins; j < NumOutputs(kParam); ++j) output[j] = 0;
  EXPECT_LT(
      (OutputToRotation(kParam, output.data(), &centres) - centres[0]).norm(),
      1e-12);
}

// Bin assignment is stable: a rotation within less than half the smallest
// centre separation of a centre is in that centre's bin.
TEST(PoseBinsTest, BinAssignmentIsStableNearEachCentre) {
  std::mt19937 rng(6);
  const PoseBinCentres centres = RandomCentres(&rng);
  const double radius = 0.49 * MinimumSeparation(centres);
  ASSERT_GT(radius, 0);
  for (int k = 0; k < kBins; ++k) {
    for (int trial = 0; trial < 20; ++trial) {
      const Vec3d w = RandomAxisAngle(&rng, 0, radius);
      const Mat3d R = centres[k] * so3::Exp(w);
      EXPECT_EQ(NearestPoseBin(centres, R), k);
      RotationTarget target(R);
      AssignPoseBin(centres, &target);
      EXPECT_EQ(target.pose_bin, k);
      EXPECT_LT((target.bin_residual->rotation - so3::Exp(w)).norm(), 1e-12);
    }
  }
  // Equidistant: the lowest index.
  PoseBinCentres twins = {centres[3], centres[3]};
  EXPECT_EQ(NearestPoseBin(twins, centres[3]), 0);
}

// k-means finds well-separated clusters: rotations scattered by at most 3
// degrees around K known rotations give K centres, each within 1 degree of
// one known rotation, and every rotation's bin is its cluster's centre.
TEST(PoseBinsTest, KMeansRecoversSeparatedClusters) {
  std::mt19937 rng(7);
  PoseBinCentres truth;
  while (static_cast<int>(truth.size()) < 6) {
    const Mat3d R = RandomRotation(&rng);
    bool far = true;
    for (const Mat3d& C : truth)
      far &= so3::GeodesicDistance(R, C) > Degrees(40);
    if (far) truth.push_back(R);
  }
  std::vector<Mat3d> rotations;
  std::vector<int> cluster;
  for (int i = 0; i < 600; ++i) {
    const int c = i % 6;
    rotations.push_back(truth[c] *
                        so3::Exp(RandomAxisAngle(&rng, 0, Degrees(3))));
    cluster.push_back(c);
  }
  const PoseBinCentres centres = FitPoseBins(rotations, 6, 11);
  ASSERT_EQ(centres.size(), 6u);
  std::vector<int> centre_of(6, -1);
  for (int c = 0; c < 6; ++c) {
    centre_of[c] = NearestPoseBin(centres, truth[c]);
    EXPECT_LT(so3::GeodesicDistance(centres[centre_of[c]], truth[c]),
              Degrees(1));
    for (int other = 0; other < c; ++other)
      EXPECT_NE(centre_of[c], centre_of[other]);
  }
  for (size_t i = 0; i < rotations.size(); ++i)
    EXPECT_EQ(NearestPoseBin(centres, rotations[i]), centre_of[cluster[i]]);
  // Every centre is a rotation.
  for (const Mat3d& C : centres) {
    EXPECT_LT((C.transpose() * C - Mat3d::Identity()).norm(), 1e-9);
    EXPECT_NEAR(C.determinant(), 1.0, 1e-9);
  }
}

// Deterministic for a seed; fewer distinct rotations than bins repeat
// centres instead of failing.
TEST(PoseBinsTest, KMeansIsDeterministicAndCopesWithFewRotations) {
  std::mt19937 rng(8);
  std::vector<Mat3d> rotations;
  for (int i = 0; i < 300; ++i) rotations.push_back(RandomRotation(&rng));
  const PoseBinCentres a = FitPoseBins(rotations, kBins, 5);
  const PoseBinCentres b = FitPoseBins(rotations, kBins, 5);
  ASSERT_EQ(a.size(), b.size());
  for (size_t k = 0; k < a.size(); ++k) EXPECT_EQ(a[k], b[k]);
  const PoseBinCentres few = FitPoseBins({rotations[0], rotations[1]}, 4, 5);
  ASSERT_EQ(few.size(), 4u);
  for (const Mat3d& C : few) {
    EXPECT_TRUE((C - rotations[0]).norm() < 1e-9 ||
                (C - rotations[1]).norm() < 1e-9);
  }
}

// The loss is the cross-entropy of the truth's bin plus the geodesic angle
// between C_k Exp(d_k) and R (MSE kind: |d_k - Log(C_k^T R)|^2), and its
// gradient matches central differences in double precision, for small and
// large deltas and scores (every output, not only the truth's bin).
TEST(PoseBinsTest, LossAndGradientMatchCentralDifferences) {
  std::mt19937 rng(9);
  const PoseBinCentres centres = RandomCentres(&rng);
  for (PoseLoss kind : {PoseLoss::kGeodesic, PoseLoss::kMse}) {
    for (double spread : {0.05, 0.5, 5.0}) {
      SCOPED_TRACE(spread);
      std::normal_distribution<double> normal(0, spread);
      for (int trial = 0; trial < 10; ++trial) {
        RotationTarget target(RandomRotation(&rng));
        AssignPoseBin(centres, &target);
        const int n = NumOutputs(kParam);
        std::vector<double> z(n), gradient(n);
        for (int j = 0; j < kBins; ++j) z[j] = normal(rng) * 10;
        // Deltas well inside the ball of radius pi (Log's cut).
        for (int j = kBins; j < n; ++j) z[j] = 0.3 * std::tanh(normal(rng));
        const double loss = PoseLossAndGradient(kParam, kind, z.data(), target,
                                                gradient.data());
        // Independent value: -log softmax by its definition, and the angle
        // of the decoded truth-bin rotation against R.
        const int k = target.pose_bin;
        long double sum = 0;
        for (int j = 0; j < kBins; ++j) sum += std::exp((long double)z[j]);
        const double* d = z.data() + kBins + 3 * k;
        const Mat3d refined = centres[k] * so3::Exp(Vec3d(d[0], d[1], d[2]));
        const Vec3d residual_log = so3::Log(target.bin_residual->rotation);
        const double regression =
            kind == PoseLoss::kGeodesic
                ? so3::GeodesicDistance(refined, target.rotation)
                : (Vec3d(d[0], d[1], d[2]) - residual_log).squaredNorm();
        const double expected =
            static_cast<double>(std::log(sum) - z[k]) + regression;
        EXPECT_NEAR(loss, expected, 1e-9 * std::max(1.0, std::abs(expected)));
        for (int j = 0; j < n; ++j) {
          const double h = 1e-6;
          std::vector<double> plus = z, minus = z;
          plus[j] += h;
          minus[j] -= h;
          const double numeric =
              (PoseLossAndGradient(kParam, kind, plus.data(), target, nullptr) -
               PoseLossAndGradient(kParam, kind, minus.data(), target,
                                   nullptr)) /
              (2 * h);
          EXPECT_NEAR(gradient[j], numeric, 1e-6) << "output " << j;
        }
      }
    }
  }
}

TEST(PoseBinsTest, TargetWithoutItsBinIsRefused) {
  std::vector<double> z(NumOutputs(kParam), 0.0);
  const RotationTarget target(Mat3d::Identity());
  EXPECT_DEATH(PoseLossAndGradient(kParam, PoseLoss::kGeodesic, z.data(),
                                   target, nullptr),
               "AssignPoseBin");
  EXPECT_DEATH(OutputToRotation(kParam, z.data()), "pose bins");
}

}  // namespace
}  // namespace posereg::cost_functions
