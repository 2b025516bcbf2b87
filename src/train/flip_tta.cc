#include "src/train/flip_tta.h"

#include <stdexcept>
#include <string>
#include <unordered_map>

#include "cost_functions/rotation_averaging.h"
#include "src/so3/pascal3d_camera.h"

namespace posereg::train {

std::vector<MirrorPair> FindMirrorPairs(const features::FeatureCache& cache) {
  std::unordered_map<std::string, int64_t> index_of;
  index_of.reserve(cache.num_samples);
  for (int64_t i = 0; i < cache.num_samples; ++i)
    index_of[cache.sample_ids[i]] = i;
  std::vector<MirrorPair> pairs;
  for (int64_t i = 0; i < cache.num_samples; ++i) {
    const auto it = index_of.find(cache.sample_ids[i] + kMirrorSuffix);
    if (it == index_of.end()) continue;
    const int64_t j = it->second;
    if (cache.class_ids[j] != cache.class_ids[i] ||
        cache.source_index[j] != cache.source_index[i]) {
      continue;
    }
    pairs.push_back({i, j});
  }
  return pairs;
}

Eigen::Matrix3d FuseWithMirror(const Eigen::Matrix3d& direct,
                               const Eigen::Matrix3d& mirrored) {
  cost_functions::RotationAveragingOptions options;
  options.loss = cost_functions::RobustLoss::kNone;
  options.initial_rotation = direct;
  const cost_functions::RotationAveragingResult result =
      cost_functions::AverageRotations({direct, so3::FlipRotation(mirrored)},
                                       {}, options);
  if (!result.success) {
    throw std::runtime_error("flip test-time augmentation: " + result.message);
  }
  return result.rotation;
}

Eigen::Matrix3d FuseDistributionWithMirror(const Eigen::Matrix3d& direct,
                                           const Eigen::Matrix3d& mirrored) {
  return direct + so3::FlipRotation(mirrored);
}

std::vector<eval::PosePrediction> FuseMirrorPredictions(
    const std::vector<eval::PosePrediction>& predictions,
    const std::vector<MirrorPair>& pairs) {
  std::vector<eval::PosePrediction> fused = DirectRows(predictions, pairs);
  for (size_t k = 0; k < pairs.size(); ++k) {
    const eval::PosePrediction& direct = predictions[pairs[k].direct];
    const eval::PosePrediction& mirrored = predictions[pairs[k].mirrored];
    if (direct.fisher_parameter && mirrored.fisher_parameter) {
      const Eigen::Matrix3d A = FuseDistributionWithMirror(
          *direct.fisher_parameter, *mirrored.fisher_parameter);
      fused[k].fisher_parameter = A;
      fused[k].rotation = so3::ProjectToRotation(A);
      continue;
    }
    fused[k].fisher_parameter.reset();
    fused[k].rotation = FuseWithMirror(direct.rotation, mirrored.rotation);
  }
  return fused;
}

}  // namespace posereg::train
