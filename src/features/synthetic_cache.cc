#include "src/features/synthetic_cache.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <random>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"

namespace posereg::features {

FeatureCache MakeSyntheticCache(const SyntheticCacheOptions& o) {
  std::mt19937_64 embedding_rng(o.embedding_seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  auto random_matrix = [&](int rows, int cols, double scale) {
    Eigen::MatrixXd m(rows, cols);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) m(i, j) = scale * normal(embedding_rng);
    return m;
  };
  const Eigen::MatrixXd B = random_matrix(o.hidden_dim, 9, 1.0);
  const Eigen::MatrixXd c = random_matrix(o.hidden_dim, 1, 0.5);
  const Eigen::MatrixXd A =
      random_matrix(o.feature_dim, o.hidden_dim, 1.0 / std::sqrt(o.hidden_dim));
  const Eigen::MatrixXd d = random_matrix(o.feature_dim, 1, 0.1);

  std::mt19937_64 rng(o.sample_seed);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  FeatureCache cache;
  cache.metadata.model = "synthetic";
  cache.metadata.layer = "embedding";
  cache.metadata.input_size = 0;
  cache.metadata.augmentation = "{}";
  cache.metadata.class_names = o.class_names;
  cache.metadata.feature_dim = o.feature_dim;
  const int copies = o.mirror_pairs ? 2 : 1;
  const int64_t n =
      static_cast<int64_t>(o.class_names.size()) * o.samples_per_class * copies;
  cache.num_samples = n;
  cache.features.resize(n * o.feature_dim);
  int64_t row = 0;
  int32_t source = 0;
  // Appends the sample of rotation R (viewpoint in radians) at `row`.
  auto append = [&](const Eigen::Matrix3d& R, double az, double el, double th,
                    int32_t cls, const std::string& id) {
    Eigen::Matrix<double, 9, 1> x;
    for (int i = 0; i < 9; ++i) x(i) = R(i / 3, i % 3);
    const Eigen::VectorXd h = (B * x + c).array().tanh();
    const Eigen::VectorXd f = (A * h + d).cwiseMax(0.0);
    for (int j = 0; j < o.feature_dim; ++j) {
      cache.features[row * o.feature_dim + j] =
          static_cast<float>(f(j) + o.noise_sigma * normal(rng));
    }
    cache.rotations.push_back(R);
    cache.viewpoints.push_back(
        {so3::RadToDeg(az), so3::RadToDeg(el), so3::RadToDeg(th)});
    cache.class_ids.push_back(cls);
    cache.sample_ids.push_back(id);
    cache.source_index.push_back(source);
    ++row;
  };
  for (size_t cls = 0; cls < o.class_names.size(); ++cls) {
    for (int k = 0; k < o.samples_per_class; ++k, ++source) {
      Eigen::Matrix3d R;
      double az, el, th;
      if (o.uniform_rotations) {
        // Uniform on SO(3): a uniformly random unit quaternion.
        Eigen::Vector4d q(normal(rng), normal(rng), normal(rng), normal(rng));
        R = so3::QuaternionToRotation<double>(q / q.norm());
        const auto v = so3::RotationToViewpoint(R);
        az = v.azimuth, el = v.elevation, th = v.theta;
      } else {
        az = 2 * so3::kPi * uniform(rng);
        el = so3::DegToRad(std::clamp(10.0 + 10.0 * normal(rng), -89.0, 89.0));
        th = so3::DegToRad(5.0 * normal(rng));
        R = so3::ViewpointToRotation(az, el, th);
      }
      const std::string id = o.class_names[cls] + "_" + std::to_string(k);
      append(R, az, el, th, static_cast<int32_t>(cls), id);
      // The mirror image's sample: R(-a, e, -t), as the caching tool's flip.
      if (o.mirror_pairs) {
        append(so3::FlipRotation(R), -az, el, -th, static_cast<int32_t>(cls),
               id + "_f");
      }
    }
  }
  return cache;
}

}  // namespace posereg::features
