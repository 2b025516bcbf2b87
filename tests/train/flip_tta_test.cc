#include "src/train/flip_tta.h"

#include <gtest/gtest.h>

#include <random>

#include "src/features/synthetic_cache.h"
#include "src/so3/distance.h"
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

}  // namespace
}  // namespace posereg::train
