// Test-time augmentation by flipping: the prediction for a crop is fused
// with the prediction for its mirror image. A horizontal flip maps the
// object's rotation R to FlipRotation(R) = F R F, F = diag(-1, 1, 1), the
// viewpoint (-a, e, -t) (src/so3/pascal3d_camera.h), and FlipRotation is an
// involution, so the mirror image's prediction P' maps back to
// FlipRotation(P'). The fused rotation is the rotation average (cost_functions/
// rotation_averaging.h, squared geodesic distances) of P and FlipRotation(P');
// for two rotations that is their geodesic midpoint.
#ifndef POSEREG_SRC_TRAIN_FLIP_TTA_H_
#define POSEREG_SRC_TRAIN_FLIP_TTA_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "src/eval/metrics.h"
#include "src/features/feature_cache.h"

namespace posereg::train {

// A crop's sample and its mirror image's sample in one cache.
struct MirrorPair {
  int64_t direct = 0;
  int64_t mirrored = 0;
};

// Suffix the caching tool gives a flipped sample's id ("<id>" and
// "<id>_f"; see src/features/object_sampler.h).
inline constexpr const char kMirrorSuffix[] = "_f";

// The pairs (sample "<id>", sample "<id>_f") with the same class and source
// object, in the order of the direct samples. A cache made with
// --augment=flip (or pose_jitter with flips) has one per un-flipped sample.
std::vector<MirrorPair> FindMirrorPairs(const features::FeatureCache& cache);

// Average of `direct` and FlipRotation(`mirrored`), where `mirrored` is the
// prediction made on the mirror image.
Eigen::Matrix3d FuseWithMirror(const Eigen::Matrix3d& direct,
                               const Eigen::Matrix3d& mirrored);

// The direct samples' rows of a per-sample vector (predictions, ground
// truth), one per pair, in the pairs' order.
template <typename Row>
std::vector<Row> DirectRows(const std::vector<Row>& all,
                            const std::vector<MirrorPair>& pairs) {
  std::vector<Row> rows;
  rows.reserve(pairs.size());
  for (const MirrorPair& pair : pairs) rows.push_back(all[pair.direct]);
  return rows;
}

// Every row but the mirrored side of a pair (cache order kept): the
// objects of a flip-augmented cache, each once, including those without a
// mirror.
template <typename Row>
std::vector<Row> UnmirroredRows(const std::vector<Row>& all,
                                const std::vector<MirrorPair>& pairs) {
  std::vector<bool> mirrored(all.size(), false);
  for (const MirrorPair& pair : pairs) mirrored[pair.mirrored] = true;
  std::vector<Row> rows;
  rows.reserve(all.size() - pairs.size());
  for (size_t i = 0; i < all.size(); ++i) {
    if (!mirrored[i]) rows.push_back(all[i]);
  }
  return rows;
}

// The matrix Fisher parameter of the product p(R | direct)
// p(FlipRotation(R) | mirrored): direct + FlipRotation(mirrored) (below).
Eigen::Matrix3d FuseDistributionWithMirror(const Eigen::Matrix3d& direct,
                                           const Eigen::Matrix3d& mirrored);

// Flip test-time augmentation of a cache's predictions: one prediction per
// pair, the direct sample's with its rotation fused with the mirror's
// (FuseWithMirror). Predicted matrix Fisher distributions fuse by their
// product instead: p(R | A1) p(FlipRotation(R) | A2) is proportional to
// p(R | A1 + D A2 D) with D = diag(-1, 1, 1) (tr(A2^T D R D) =
// tr((D A2 D)^T R); D A2 D is FlipRotation's sign pattern applied to A2), so
// the fused parameter is A1 + FlipRotation(A2) and the rotation its mode.
std::vector<eval::PosePrediction> FuseMirrorPredictions(
    const std::vector<eval::PosePrediction>& predictions,
    const std::vector<MirrorPair>& pairs);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_FLIP_TTA_H_
