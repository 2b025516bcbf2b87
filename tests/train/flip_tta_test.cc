#include "src/train/flip_tta.h"

#include <gtest/gtest.h>

#include <random>

#include "src/features/synthetic_cache.h"
#include "src/so3/distance.h"
#include "src/so3/matrix_fisher.h"
#include "src/so3/pascal3d_camera.h"
#include "src/so3/rotation.h"

namespace posereg::train {
namespace {

Eigen::Matrix3d RandomRotation(std::mt19937* rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Vector4d q(n(*rng), n(*rng), n(*rng), n(*rng));
  return so3::QuaternionToRotation<double>(q / q.norm());
}

TEST(FlipTtaTest, FindsEveryMirrorPairOfAFlipCache) {
  features::SyntheticCacheOptions o;
  o.samples_per_class = 25;
  o.mirror_pairs = true;
  const features::FeatureCache cache = features::MakeSyntheticCache(o);
  ASSERT_EQ(cache.num_samples, 2 * 2 * 25);
  const std::vector<MirrorPair> pairs = FindMirrorPairs(cache);
  ASSERT_EQ(pairs.size(), 2u * 25u);
  for (const MirrorPair& p : pairs) {
    EXPECT_EQ(cache.sample_ids[p.mirrored], cache.sample_ids[p.direct] + "_f");
    // The labels are mirror images of each other.
    EXPECT_LT(
        so3::GeodesicDistance(so3::FlipRotation(cache.rotations[p.direct]),
                              cache.rotations[p.mirrored]),
        1e-12);
  }
  // No pairs in a cache without flips.
  o.mirror_pairs = false;
  EXPECT_TRUE(FindMirrorPairs(features::MakeSyntheticCache(o)).empty());
}

TEST(FlipTtaTest, PairsNeedTheSameSourceObject) {
  features::SyntheticCacheOptions o;
  o.samples_per_class = 3;
  o.mirror_pairs = true;
  features::FeatureCache cache = features::MakeSyntheticCache(o);
  cache.source_index[1] += 100;  // "car_0_f" now claims another object
  const std::vector<MirrorPair> pairs = FindMirrorPairs(cache);
  EXPECT_EQ(pairs.size(), 2u * 3u - 1u);
  for (const MirrorPair& p : pairs) EXPECT_NE(p.direct, 0);
}

// Exact predictions survive fusion; otherwise the fused rotation is the
// geodesic midpoint of P and FlipRotation(P'), computed here independently
// as A Exp(Log(A^T B) / 2).
TEST(FlipTtaTest,
     FusionIsTheGeodesicMidpointOfThePredictionAndTheMappedBackMirror) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::Matrix3d truth = RandomRotation(&rng);
    EXPECT_LT(so3::GeodesicDistance(
                  FuseWithMirror(truth, so3::FlipRotation(truth)), truth),
              1e-9);
    // Two predictions with errors of up to ~0.6 rad.
    const Eigen::Vector3d e1 = 0.35 * Eigen::Vector3d::Random();
    const Eigen::Vector3d e2 = 0.35 * Eigen::Vector3d::Random();
    const Eigen::Matrix3d direct = truth * so3::Exp<double>(e1);
    const Eigen::Matrix3d back = truth * so3::Exp<double>(e2);
    const Eigen::Matrix3d fused =
        FuseWithMirror(direct, so3::FlipRotation(back));
    const Eigen::Matrix3d midpoint =
        direct *
        so3::Exp<double>(0.5 * so3::Log<double>(direct.transpose() * back));
    EXPECT_LT(so3::GeodesicDistance(fused, midpoint), 1e-6)
        << "trial " << trial;
  }
}

// Matrix Fisher predictions fuse by the product of the two densities: the
// fused parameter is A1 + FlipRotation(A2), checked through the density
// itself (log p(R | A1) + log p(FlipRotation(R) | A2) - log p(R | fused) is
// the same constant for every R), and the rotation is its mode.
TEST(FlipTtaTest, DistributionsFuseByTheirProduct) {
  std::mt19937 rng(4);
  std::vector<eval::PosePrediction> predictions(2);
  predictions[0].sample_id = "a";
  predictions[1].sample_id = "a_f";
  const Eigen::Matrix3d A1 = 20 * RandomRotation(&rng),
                        A2 = 12 * RandomRotation(&rng);
  predictions[0].fisher_parameter = A1;
  predictions[1].fisher_parameter = A2;
  const std::vector<eval::PosePrediction> fused =
      FuseMirrorPredictions(predictions, {{0, 1}});
  ASSERT_EQ(fused.size(), 1u);
  ASSERT_TRUE(fused[0].fisher_parameter.has_value());
  const Eigen::Matrix3d& A = *fused[0].fisher_parameter;
  double constant = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::Matrix3d R = RandomRotation(&rng);
    const double difference =
        so3::MatrixFisherLogDensity(A1, R) +
        so3::MatrixFisherLogDensity(A2, so3::FlipRotation(R)) -
        so3::MatrixFisherLogDensity(A, R);
    if (trial == 0) constant = difference;
    EXPECT_NEAR(difference, constant, 1e-9);
  }
  EXPECT_LT(
      so3::GeodesicDistance(fused[0].rotation,
                            so3::MatrixFisherMode(so3::ComputeProperSvd(A))),
      1e-9);
  // Without distributions the rotations are averaged and none is kept.
  predictions[1].fisher_parameter.reset();
  EXPECT_FALSE(
      FuseMirrorPredictions(predictions, {{0, 1}})[0].fisher_parameter);
}

}  // namespace
}  // namespace posereg::train
