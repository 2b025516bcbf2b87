// Predictions and ground truth for `posereg eval --heads` and `posereg demo`:
// the heads of a heads file run on a test feature cache, and the constant
// per-category baseline that predicts each category's robust mean training
// rotation for every test object.
#ifndef POSEREG_SRC_TRAIN_CACHE_PREDICTIONS_H_
#define POSEREG_SRC_TRAIN_CACHE_PREDICTIONS_H_

#include <string>
#include <vector>

#include "src/eval/metrics.h"
#include "src/features/feature_cache.h"
#include "src/train/head_fitter.h"

namespace posereg::train {

// The cache's samples as ground truth (PASCAL3D+ class ids). Throws
// std::runtime_error naming the cache when a class name is not a PASCAL3D+
// category.
std::vector<eval::PoseGroundTruth> CacheGroundTruth(
    const features::FeatureCache& cache, const std::string& cache_path);

// Every sample predicted by its class's head. Throws std::runtime_error when
// the feature dimensions differ or a class of the cache has no head.
std::vector<eval::PosePrediction> PredictCacheWithHeads(
    const HeadSet& heads, const std::string& heads_path,
    const features::FeatureCache& cache, const std::string& cache_path);

// Every test sample predicted as the robust mean (cost_functions/
// rotation_averaging.h, Cauchy loss) of its category's training rotations.
// Throws when a test category has no training sample.
std::vector<eval::PosePrediction> PredictCategoryMeanRotation(
    const features::FeatureCache& train, const features::FeatureCache& test,
    const std::string& train_path);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_CACHE_PREDICTIONS_H_
