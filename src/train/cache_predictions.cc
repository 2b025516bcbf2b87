#include "src/train/cache_predictions.h"

#include <map>
#include <stdexcept>

#include "cost_functions/rotation_averaging.h"
#include "src/data/pascal3d_types.h"

namespace posereg::train {
namespace {

std::vector<int> PascalIds(const features::FeatureCache& cache,
                           const std::string& path) {
  std::vector<int> ids(cache.metadata.class_names.size());
  for (size_t c = 0; c < ids.size(); ++c) {
    ids[c] = data::Pascal3dClassId(cache.metadata.class_names[c]);
    if (ids[c] < 0) {
      throw std::runtime_error(path + ": /class_names[" + std::to_string(c) +
                               "] = '" + cache.metadata.class_names[c] +
                               "' is not a PASCAL3D+ category");
    }
  }
  return ids;
}

}  // namespace

std::vector<eval::PoseGroundTruth> CacheGroundTruth(
    const features::FeatureCache& cache, const std::string& cache_path) {
  const std::vector<int> ids = PascalIds(cache, cache_path);
  std::vector<eval::PoseGroundTruth> truth(cache.num_samples);
  for (int64_t i = 0; i < cache.num_samples; ++i) {
    truth[i].sample_id = cache.sample_ids[i];
    truth[i].class_id = ids[cache.class_ids[i]];
    truth[i].rotation = cache.rotations[i];
    truth[i].source = {cache_path, static_cast<int>(i + 1)};
  }
  return truth;
}

std::vector<eval::PosePrediction> PredictCacheWithHeads(
    const HeadSet& heads, const std::string& heads_path,
    const features::FeatureCache& cache, const std::string& cache_path) {
  if (heads.feature_dim != cache.metadata.feature_dim) {
    throw std::runtime_error(heads_path + ": heads take " +
                             std::to_string(heads.feature_dim) +
                             "-dimensional features, " + cache_path + " has " +
                             std::to_string(cache.metadata.feature_dim));
  }
  const std::vector<int> ids = PascalIds(cache, cache_path);
  std::vector<eval::PosePrediction> predictions(cache.num_samples);
  for (size_t c = 0; c < cache.metadata.class_names.size(); ++c) {
    const std::string& class_name = cache.metadata.class_names[c];
    const auto rows = cache.IndicesOfClass(static_cast<int32_t>(c));
    if (rows.empty()) continue;
    network::Network* head = nullptr;
    const cost_functions::PoseBinCentres* pose_bins = nullptr;
    for (size_t k = 0; k < heads.class_names.size(); ++k) {
      if (heads.class_names[k] == class_name) {
        head = heads.heads[k].get();
        pose_bins = heads.PoseBinsOf(k);
      }
    }
    if (!head)
      throw std::runtime_error(heads_path + ": no head for class '" +
                               class_name + "'");
    const ClassData data = GatherClass(cache, static_cast<int32_t>(c));
    const bool distribution =
        cost_functions::IsProbabilistic(heads.representation);
    std::vector<double> outputs;
    const auto predicted = PredictRotations(
        head, heads.representation, data.data.features, rows.size(), 1024,
        distribution ? &outputs : nullptr, pose_bins);
    for (size_t k = 0; k < rows.size(); ++k) {
      eval::PosePrediction& p = predictions[rows[k]];
      p.sample_id = cache.sample_ids[rows[k]];
      p.class_id = ids[c];
      p.rotation = predicted[k];
      if (distribution) {
        // The matrix Fisher parameter A, row-major.
        p.fisher_parameter =
            Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(
                outputs.data() + 9 * k);
      }
      p.source = {heads_path, static_cast<int>(rows[k] + 1)};
    }
  }
  return predictions;
}

std::vector<eval::PosePrediction> PredictCategoryMeanRotation(
    const features::FeatureCache& train, const features::FeatureCache& test,
    const std::string& train_path) {
  const std::vector<int> test_ids = PascalIds(test, "test cache");
  std::map<std::string, std::vector<Eigen::Matrix3d>> by_class;
  for (int64_t i = 0; i < train.num_samples; ++i) {
    by_class[train.metadata.class_names[train.class_ids[i]]].push_back(
        train.rotations[i]);
  }
  std::map<std::string, Eigen::Matrix3d> mean;
  for (const auto& [name, rotations] : by_class) {
    cost_functions::RotationAveragingOptions options;
    options.loss = cost_functions::RobustLoss::kCauchy;
    options.loss_scale = 0.5;
    const auto result =
        cost_functions::AverageRotations(rotations, {}, options);
    if (!result.success)
      throw std::runtime_error("mean rotation of " + name + ": " +
                               result.message);
    mean[name] = result.rotation;
  }
  std::vector<eval::PosePrediction> predictions(test.num_samples);
  for (int64_t i = 0; i < test.num_samples; ++i) {
    const std::string& name = test.metadata.class_names[test.class_ids[i]];
    const auto it = mean.find(name);
    if (it == mean.end()) {
      throw std::runtime_error(train_path + ": no training sample of class '" +
                               name + "'");
    }
    predictions[i].sample_id = test.sample_ids[i];
    predictions[i].class_id = test_ids[test.class_ids[i]];
    predictions[i].rotation = it->second;
    predictions[i].source = {train_path, 0};
  }
  return predictions;
}

}  // namespace posereg::train
