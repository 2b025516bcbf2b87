#include "src/train/finetuner.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>

#include "network/architecture.h"
#include "src/so3/rotation.h"
#include "src/train/head_fitter.h"

namespace posereg::train {
namespace {

using cost_functions::RotationParam;
using cost_functions::RotationTarget;

// A tiny feature network: conv -> relu -> max pool -> fc -> relu.
const char kTinyFeatures[] = R"({
  "name": "tiny", "input": [3, 8, 8], "seed": 5,
  "layers": [
    {"name": "conv1", "type": "convolution", "num_output": 4, "kernel": 3, "stride": 1, "pad": 1},
    {"name": "relu1", "type": "relu"},
    {"name": "pool1", "type": "max_pool", "kernel": 2, "stride": 2},
    {"name": "fc6", "type": "inner_product", "num_output": 10},
    {"name": "relu6", "type": "relu"}
  ]})";

Eigen::Matrix3d RandomRotation(std::mt19937* rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Vector4d q(n(*rng), n(*rng), n(*rng), n(*rng));
  return so3::QuaternionToRotation<double>(q / q.norm());
}

// Gradients of the weighted geodesic loss and of a robust one (Cauchy on
// the squared angle), and of a classification head's cross-entropy,
// through the heads AND the feature network (network/pose_model.h), in
// double precision, against central differences, at a few parameters of
// every layer with parameters.
TEST(FinetunerTest, GradientThroughTheWholeNetworkMatchesFiniteDifferences) {
  std::vector<RotationParam> params(std::begin(cost_functions::kRotationParams),
                                    std::end(cost_functions::kRotationParams));
  params.push_back(RotationParam::kBins24);
  params.push_back(RotationParam::kMatrixFisher);
  params.push_back(RotationParam::kBinDelta24);
  for (const char* loss_name : {"geodesic", "log:cauchy:0.3"})
    for (RotationParam param : params) {
      // A classification head has one loss, its cross-entropy; a matrix
      // Fisher head its negative log-likelihood.
      if (cost_functions::HasOwnTrainingLoss(param) &&
          std::string(loss_name) != "geodesic")
        continue;
      SCOPED_TRACE(cost_functions::RotationParamName(param) + std::string(" ") +
                   loss_name);
      cost_functions::HeadLoss loss;
      std::string loss_error;
      ASSERT_TRUE(
          cost_functions::HeadLoss::Parse(loss_name, &loss, &loss_error))
          << loss_error;
      network::ArchitectureSpec spec;
      std::string error;
      ASSERT_TRUE(network::ParseArchitectureString(kTinyFeatures, "tiny", &spec,
                                                   &error))
          << error;
      auto features = std::make_unique<network::NetworkT<double>>(spec);
      std::vector<std::unique_ptr<network::NetworkT<double>>> heads;
      for (int h = 0; h < 2; ++h) {
        network::PoseHeadOptions o;
        o.input_dim = 10;
        o.hidden = {6};
        o.output = cost_functions::PoseOutputOf(param);
        o.num_scores = cost_functions::NumOutputs(param);
        o.seed = 11 + h;
        heads.push_back(std::make_unique<network::NetworkT<double>>(
            network::PoseHeadSpec(o)));
      }
      network::PoseModelT<double> model(std::move(features), std::move(heads));
      const int n = 8;
      model.Reserve(n);
      model.SetTraining(true);
      std::mt19937 rng(3);
      std::normal_distribution<double> normal(0, 1);
      network::TensorT<double> images(network::Shape{n, 3, 8, 8});
      for (int64_t k = 0; k < images.size(); ++k)
        images.data()[k] = normal(rng);
      const int class_ids[n] = {0, 1, 0, 1, 1, 0, 0, 1};
      std::vector<RotationTarget> targets;
      std::vector<double> weights;
      // Bin + delta: pose bins at random rotations (one set for both heads).
      cost_functions::PoseBinCentres centres;
      for (int k = 0; k < cost_functions::NumPoseBins(param); ++k)
        centres.push_back(RandomRotation(&rng));
      for (int i = 0; i < n; ++i) {
        targets.emplace_back(RandomRotation(&rng));
        if (!centres.empty())
          cost_functions::AssignPoseBin(centres, &targets.back());
        weights.push_back(class_ids[i] == 0 ? 0.5 : 1.5);
      }
      network::TensorT<double> grad(network::Shape{n, model.output_dim()});
      auto loss_at = [&]() {
        return WeightedHeadLoss<double>(param, loss,
                                        model.Forward(images, class_ids),
                                        targets, weights, nullptr);
      };
      WeightedHeadLoss<double>(param, loss, model.Forward(images, class_ids),
                               targets, weights, &grad);
      model.Backward(grad);
      std::vector<network::ParameterT<double>*> parameters =
          model.features().parameters();
      for (int h = 0; h < 2; ++h) {
        for (auto* p : model.head(h).parameters()) parameters.push_back(p);
      }
      int checked = 0, kinks = 0;
      for (network::ParameterT<double>* p : parameters) {
        // Copy the analytic gradient first: Forward/Backward below overwrite
        // it.
        std::vector<double> analytic(p->grad.data(),
                                     p->grad.data() + p->grad.size());
        for (int64_t k :
             {int64_t{0}, p->value.size() / 2, p->value.size() - 1}) {
          double& w = p->value.data()[k];
          const double saved = w, h = 1e-6;
          w = saved + h;
          const double plus = loss_at();
          w = saved - h;
          const double minus = loss_at();
          w = saved;
          const double centre = loss_at();
          const double numeric = (plus - minus) / (2 * h);
          if (std::abs((plus - centre) - (centre - minus)) / h >
              1e-3 * std::max(1.0, std::abs(numeric))) {
            ++kinks;  // a ReLU / max-pool switch inside the step
            continue;
          }
          EXPECT_NEAR(analytic[k], numeric,
                      1e-6 * std::max(1.0, std::abs(numeric)))
              << p->name << "[" << k << "]";
          ++checked;
        }
      }
      EXPECT_GE(checked, 25);
      EXPECT_LE(kinks, 2);
    }
}

// The robust training loss is the weighted mean of a^2 log(1 + theta^2/a^2)
// over the samples' geodesic angles theta (Cauchy with scale a), and the
// geodesic loss the weighted mean of theta.
TEST(FinetunerTest, WeightedHeadLossIsTheWeightedMeanOfTheSampleLosses) {
  const RotationParam param = RotationParam::kAxisAngle;
  const int n = 5;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> uniform(-1.5, 1.5);
  network::TensorT<double> poses(network::Shape{n, 3});
  for (int64_t k = 0; k < poses.size(); ++k) poses.data()[k] = uniform(rng);
  std::vector<RotationTarget> targets;
  std::vector<double> weights;
  double geodesic_sum = 0, cauchy_sum = 0;
  const double a = 0.3;
  for (int i = 0; i < n; ++i) {
    targets.emplace_back(RandomRotation(&rng));
    weights.push_back(0.5 + i);
    const Eigen::Matrix3d predicted = so3::Exp(Eigen::Vector3d(
        poses.data()[3 * i], poses.data()[3 * i + 1], poses.data()[3 * i + 2]));
    // The angle from the trace, independently of the Log residual.
    const double theta = std::acos(std::clamp(
        ((targets[i].rotation.transpose() * predicted).trace() - 1) / 2, -1.0,
        1.0));
    geodesic_sum += weights[i] * theta;
    cauchy_sum += weights[i] * a * a * std::log1p(theta * theta / (a * a));
  }
  cost_functions::HeadLoss geodesic, cauchy;
  std::string error;
  ASSERT_TRUE(
      cost_functions::HeadLoss::Parse("log:cauchy:0.3", &cauchy, &error))
      << error;
  EXPECT_NEAR(WeightedHeadLoss<double>(param, geodesic, poses, targets, weights,
                                       nullptr),
              geodesic_sum / n, 1e-9);
  EXPECT_NEAR(
      WeightedHeadLoss<double>(param, cauchy, poses, targets, weights, nullptr),
      cauchy_sum / n, 1e-9);
}

}  // namespace
}  // namespace posereg::train
