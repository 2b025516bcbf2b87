#include "cost_functions/head_objective.h"

#include <gtest/gtest.h>

#include <random>

#include "src/so3/rotation.h"

namespace posereg::cost_functions {
namespace {

Eigen::Matrix3d RandomRotation(std::mt19937* rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Vector4d q(n(*rng), n(*rng), n(*rng), n(*rng));
  return so3::QuaternionToRotation<double>(q / q.norm());
}

template <typename T>
struct Fixture {
  std::unique_ptr<network::NetworkT<T>> head;
  std::vector<float> features;
  HeadData data;
};

template <typename T = float>
Fixture<T> MakeFixture(RotationParam param, uint64_t seed) {
  network::PoseHeadOptions o;
  o.input_dim = 6;
  o.hidden = {5, 4};
  o.output = PoseOutputOf(param);
  o.num_scores = NumOutputs(param);
  o.seed = seed;
  Fixture<T> f;
  f.head = std::make_unique<network::NetworkT<T>>(network::PoseHeadSpec(o));
  std::mt19937 rng(seed);
  std::normal_distribution<float> n(0, 1);
  const int samples = 12;
  f.features.resize(samples * 6);
  for (float& x : f.features) x = n(rng);
  for (int i = 0; i < samples; ++i)
    f.data.targets.emplace_back(RandomRotation(&rng));
  if (IsBinDelta(param)) {
    // Pose bins at random rotations, each target's the nearest.
    PoseBinCentres centres;
    for (int k = 0; k < NumPoseBins(param); ++k)
      centres.push_back(RandomRotation(&rng));
    for (RotationTarget& t : f.data.targets) AssignPoseBin(centres, &t);
  }
  f.data.features = f.features.data();
  f.data.num_samples = samples;
  f.data.feature_dim = 6;
  return f;
}

std::vector<HeadLoss> AllLossKinds() {
  std::vector<HeadLoss> losses(4);
  losses[0].kind = HeadLoss::Kind::kMse;
  losses[1].kind = HeadLoss::Kind::kGeodesic;
  losses[2].kind = HeadLoss::Kind::kLogRobust;
  losses[2].robust = HeadLoss::Robust::kCauchy;
  losses[2].scale = 0.5;
  losses[3].kind = HeadLoss::Kind::kLogRobust;
  losses[3].robust = HeadLoss::Robust::kAngle;
  losses[3].scale = 0.05;
  return losses;
}

// The Ceres first-order objective (cost and gradient that L-BFGS sees) of a
// double-precision head against central differences of its own cost, for
// every parameter, every loss kind and both outputs. Chunks of 5 samples over
// 12 (5, 5, 2): BatchNorm statistics per chunk, as in training, including
// a short last chunk. In double precision a step of 1e-6 leaves a truncation
// error of order h^2 and a rounding error of order 1e-16 / h, both far below
// the tolerance; a ReLU kink inside [theta - h, theta + h] would make the
// one-sided differences disagree, so such parameters are counted (there
// should be almost none at this step) instead of compared.
// With l2 > 0 the same check covers the L2 (Tikhonov) term's gradient.
void ExpectGradientMatchesCentralDifferences(double l2) {
  std::vector<RotationParam> params(std::begin(kRotationParams),
                                    std::end(kRotationParams));
  params.push_back(RotationParam::kBins24);        // its cross-entropy
  params.push_back(RotationParam::kMatrixFisher);  // its likelihood
  params.push_back(RotationParam::kBinDelta24);    // cross-entropy + angle
  for (RotationParam param : params) {
    for (const HeadLoss& loss : AllLossKinds()) {
      // A classification head's losses are its cross-entropy, a matrix
      // Fisher head's its likelihood (and the MSE warm start): no log
      // losses.
      if (HasOwnTrainingLoss(param) && loss.kind == HeadLoss::Kind::kLogRobust)
        continue;
      Fixture<double> f = MakeFixture<double>(param, 3);
      HeadObjectiveT<double> objective(f.head.get(), param, &f.data, 5);
      HeadFirstOrderFunctionT<double> function(&objective, loss, l2);
      const int p = function.NumParameters();
      std::vector<double> theta(f.head->flat_parameters().data(),
                                f.head->flat_parameters().data() + p);
      std::vector<double> gradient(p);
      double centre = 0;
      ASSERT_TRUE(function.Evaluate(theta.data(), &centre, gradient.data()));
      EXPECT_GT(centre, 0.0);
      const double h = 1e-6;
      int kinks = 0;
      double worst = 0;
      for (int k = 0; k < p; ++k) {
        const double saved = theta[k];
        double plus = 0, minus = 0;
        theta[k] = saved + h;
        ASSERT_TRUE(function.Evaluate(theta.data(), &plus, nullptr));
        theta[k] = saved - h;
        ASSERT_TRUE(function.Evaluate(theta.data(), &minus, nullptr));
        theta[k] = saved;
        const double numeric = (plus - minus) / (2 * h);
        const double right = (plus - centre) / h, left = (centre - minus) / h;
        if (std::abs(right - left) > 1e-3 * std::max(1.0, std::abs(numeric))) {
          ++kinks;
          continue;
        }
        const double error =
            std::abs(numeric - gradient[k]) / std::max(1.0, std::abs(numeric));
        worst = std::max(worst, error);
        EXPECT_LT(error, 1e-6)
            << loss.ToString() << " l2 " << l2 << " parameter " << k
            << ": analytic " << gradient[k] << ", numeric " << numeric;
      }
      EXPECT_LE(kinks, 1) << loss.ToString();
      ::testing::Test::RecordProperty(loss.ToString() + "_" +
                                          RotationParamName(param) +
                                          (l2 > 0 ? "_l2" : ""),
                                      std::to_string(worst));
    }
  }
}

TEST(HeadObjectiveTest, GradientMatchesCentralDifferencesInDoublePrecision) {
  ExpectGradientMatchesCentralDifferences(0.0);
}

TEST(HeadObjectiveTest, RegularisedGradientMatchesCentralDifferences) {
  ExpectGradientMatchesCentralDifferences(0.3);
}

// The L2 term is lambda/2 |W|^2 over the weight matrices exactly: the
// regularised cost and gradient minus the plain ones are that term and
// lambda W, and zero on biases and BatchNorm's scale and shift.
TEST(HeadObjectiveTest, L2TermPenalisesTheWeightMatricesOnly) {
  const double lambda = 0.25;
  Fixture<double> f = MakeFixture<double>(RotationParam::kAxisAngle, 4);
  HeadObjectiveT<double> objective(f.head.get(), RotationParam::kAxisAngle,
                                   &f.data, 5);
  HeadLoss loss;
  HeadFirstOrderFunctionT<double> plain(&objective, loss);
  HeadFirstOrderFunctionT<double> regularised(&objective, loss, lambda);
  const int p = plain.NumParameters();
  std::vector<double> theta(f.head->flat_parameters().data(),
                            f.head->flat_parameters().data() + p);
  std::vector<double> g0(p), g1(p);
  double c0 = 0, c1 = 0;
  ASSERT_TRUE(plain.Evaluate(theta.data(), &c0, g0.data()));
  ASSERT_TRUE(regularised.Evaluate(theta.data(), &c1, g1.data()));
  // Independently of PenalisedRanges: walk the parameters by name.
  std::vector<bool> penalised(p, false);
  double squares = 0;
  int64_t offset = 0, weight_entries = 0;
  for (network::ParameterT<double>* parameter : f.head->parameters()) {
    const bool matrix = parameter->name.rfind("fc", 0) == 0 &&
                        parameter->name.find(".weight") != std::string::npos;
    for (int64_t k = 0; k < parameter->value.size(); ++k) {
      penalised[offset + k] = matrix;
      if (matrix) squares += theta[offset + k] * theta[offset + k];
    }
    weight_entries += matrix ? parameter->value.size() : 0;
    offset += parameter->value.size();
  }
  ASSERT_EQ(offset, p);
  EXPECT_EQ(weight_entries, 6 * 5 + 5 * 4 + 4 * 3);
  EXPECT_NEAR(c1 - c0, 0.5 * lambda * squares, 1e-12);
  for (int k = 0; k < p; ++k) {
    EXPECT_NEAR(g1[k] - g0[k], penalised[k] ? lambda * theta[k] : 0.0, 1e-12)
        << "parameter " << k;
  }
}

// Levenberg-Marquardt's ridge block: the problem's cost is the per-sample
// blocks' plus n lambda/2 |W|^2 (n times the L-BFGS objective's term), and
// its gradient (Ceres's, from the blocks' Jacobians) matches central
// differences of its cost.
TEST(HeadObjectiveTest, OutputLayerRidgeIsTheScaledL2Term) {
  std::mt19937 rng(9);
  std::normal_distribution<double> n(0, 1);
  const int hidden_dim = 5, samples = 7;
  const double lambda = 0.4;
  for (RotationParam param : kRotationParams) {
    const int outputs = NumOutputs(param);
    std::vector<float> hidden(samples * hidden_dim);
    for (float& x : hidden) x = static_cast<float>(n(rng));
    std::vector<RotationTarget> targets;
    for (int i = 0; i < samples; ++i)
      targets.emplace_back(RandomRotation(&rng));
    std::vector<double> W(outputs * hidden_dim), b(outputs);
    for (double& w : W) w = 0.3 * n(rng);
    for (double& v : b) v = 0.3 * n(rng);
    auto build = [&](ceres::Problem* problem, double ridge) {
      for (int i = 0; i < samples; ++i) {
        problem->AddResidualBlock(
            new OutputLayerCost(param, so3::kPi, hidden.data() + i * hidden_dim,
                                hidden_dim, &targets[i]),
            nullptr, W.data(), b.data());
      }
      AddOutputLayerRidge(problem, W.data(), static_cast<int>(W.size()),
                          samples, ridge);
    };
    ceres::Problem plain, ridge;
    build(&plain, 0.0);
    build(&ridge, lambda);
    EXPECT_EQ(plain.NumResidualBlocks(), samples);
    EXPECT_EQ(ridge.NumResidualBlocks(), samples + 1);
    double squares = 0;
    for (double w : W) squares += w * w;
    double c0 = 0, c1 = 0;
    std::vector<double> gradient;
    ASSERT_TRUE(plain.Evaluate(ceres::Problem::EvaluateOptions(), &c0, nullptr,
                               nullptr, nullptr));
    ASSERT_TRUE(ridge.Evaluate(ceres::Problem::EvaluateOptions(), &c1, nullptr,
                               &gradient, nullptr));
    EXPECT_NEAR(c1 - c0, samples * lambda / 2 * squares, 1e-12);
    // Gradient over (W, b) in the order the blocks were added.
    ASSERT_EQ(gradient.size(), W.size() + b.size());
    auto cost_at = [&](std::vector<double>* block, int k, double value) {
      const double saved = (*block)[k];
      (*block)[k] = value;
      double c = 0;
      ridge.Evaluate(ceres::Problem::EvaluateOptions(), &c, nullptr, nullptr,
                     nullptr);
      (*block)[k] = saved;
      return c;
    };
    for (size_t k = 0; k < W.size(); ++k) {
      const double numeric =
          (cost_at(&W, k, W[k] + 1e-6) - cost_at(&W, k, W[k] - 1e-6)) / 2e-6;
      EXPECT_NEAR(gradient[k], numeric, 1e-6) << "W " << k;
    }
    for (size_t k = 0; k < b.size(); ++k) {
      const double numeric =
          (cost_at(&b, k, b[k] + 1e-6) - cost_at(&b, k, b[k] - 1e-6)) / 2e-6;
      EXPECT_NEAR(gradient[W.size() + k], numeric, 1e-6) << "b " << k;
    }
  }
}

// The float objective the solvers use computes the same cost and gradient
// as the double one (up to float rounding): the templated code is one code
// path, so this guards the float instantiation (views of the cached rows)
// against diverging from the checked double one.
TEST(HeadObjectiveTest, FloatObjectiveAgreesWithDoubleObjective) {
  for (RotationParam param : kRotationParams) {
    for (const HeadLoss& loss : AllLossKinds()) {
      Fixture<float> f32 = MakeFixture<float>(param, 5);
      Fixture<double> f64 = MakeFixture<double>(param, 5);
      HeadObjectiveT<float> objective32(f32.head.get(), param, &f32.data, 5);
      HeadObjectiveT<double> objective64(f64.head.get(), param, &f64.data, 5);
      ASSERT_EQ(objective32.num_parameters(), objective64.num_parameters());
      for (int64_t k = 0; k < objective32.num_parameters(); ++k) {
        f64.head->flat_parameters().data()[k] =
            f32.head->flat_parameters().data()[k];
      }
      std::vector<float> g32;
      std::vector<double> g64;
      const double cost32 = objective32.Evaluate(loss, &g32);
      const double cost64 = objective64.Evaluate(loss, &g64);
      EXPECT_NEAR(cost32, cost64, 1e-4 * std::max(1.0, std::abs(cost64)))
          << loss.ToString();
      double scale = 0;
      for (double g : g64) scale = std::max(scale, std::abs(g));
      for (size_t k = 0; k < g64.size(); ++k) {
        EXPECT_NEAR(g32[k], g64[k], 1e-3 * std::max(1.0, scale))
            << loss.ToString() << " parameter " << k;
      }
    }
  }
}

// The LM residual's analytic Jacobian (both parameter blocks) against
// Ceres's numeric differentiation.
// The LM residual's analytic Jacobian (both parameter blocks) against
// central differences (step 1e-6, double precision throughout).
TEST(HeadObjectiveTest, OutputLayerCostJacobianMatchesCentralDifferences) {
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0, 1);
  for (RotationParam param : kRotationParams) {
    for (int trial = 0; trial < 5; ++trial) {
      const int outputs = NumOutputs(param);
      const int hidden_dim = 6;
      std::vector<float> hidden(hidden_dim);
      for (float& x : hidden) x = static_cast<float>(n(rng));
      const RotationTarget target(RandomRotation(&rng));
      OutputLayerCost cost(param, so3::kPi, hidden.data(), hidden_dim, &target);
      std::vector<double> W(outputs * hidden_dim), b(outputs);
      for (double& w : W) w = 0.2 * n(rng);
      for (double& v : b) v = 0.3 * n(rng);
      double* blocks[2] = {W.data(), b.data()};
      std::vector<double> jacobian_w(3 * W.size()), jacobian_b(3 * b.size());
      double* jacobians[2] = {jacobian_w.data(), jacobian_b.data()};
      double residual[3];
      ASSERT_TRUE(cost.Evaluate(blocks, residual, jacobians));
      auto check_block = [&](std::vector<double>* block,
                             const std::vector<double>& analytic) {
        const int size = static_cast<int>(block->size());
        for (int k = 0; k < size; ++k) {
          const double saved = (*block)[k];
          double plus[3], minus[3];
          (*block)[k] = saved + 1e-6;
          cost.Evaluate(blocks, plus, nullptr);
          (*block)[k] = saved - 1e-6;
          cost.Evaluate(blocks, minus, nullptr);
          (*block)[k] = saved;
          for (int i = 0; i < 3; ++i) {
            EXPECT_NEAR(analytic[i * size + k], (plus[i] - minus[i]) / 2e-6,
                        1e-7)
                << "residual " << i << " parameter " << k;
          }
        }
      };
      check_block(&W, jacobian_w);
      check_block(&b, jacobian_b);
    }
  }
}

TEST(HeadObjectiveTest, LossParsingAndRobustFunctions) {
  HeadLoss loss;
  std::string error;
  ASSERT_TRUE(HeadLoss::Parse("log:huber:0.2", &loss, &error)) << error;
  EXPECT_EQ(loss.robust, HeadLoss::Robust::kHuber);
  EXPECT_DOUBLE_EQ(loss.scale, 0.2);
  EXPECT_FALSE(HeadLoss::Parse("log:tukey", &loss, &error));
  EXPECT_FALSE(HeadLoss::Parse("l1", &loss, &error));
  EXPECT_FALSE(HeadLoss::Parse("log:cauchy:-1", &loss, &error));
  // rho' matches a central difference of rho for every robust function, and
  // the Ceres LossFunction gives the same rho and rho'.
  for (auto robust : {HeadLoss::Robust::kNone, HeadLoss::Robust::kAngle,
                      HeadLoss::Robust::kHuber, HeadLoss::Robust::kCauchy,
                      HeadLoss::Robust::kSoftLOne}) {
    std::unique_ptr<ceres::LossFunction> ceres_loss(MakeCeresLoss(robust, 0.3));
    for (double s : {0.01, 0.05, 0.5, 2.0}) {
      double rho, drho, rp, rm, unused;
      RobustRho(robust, 0.3, s, &rho, &drho);
      RobustRho(robust, 0.3, s + 1e-6, &rp, &unused);
      RobustRho(robust, 0.3, s - 1e-6, &rm, &unused);
      EXPECT_NEAR(drho, (rp - rm) / 2e-6, 1e-5);
      if (ceres_loss) {
        double c[3];
        ceres_loss->Evaluate(s, c);
        EXPECT_NEAR(c[0], rho, 1e-12);
        EXPECT_NEAR(c[1], drho, 1e-12);
      }
    }
  }
  // The angle function tends to the angle itself.
  double rho, drho;
  RobustRho(HeadLoss::Robust::kAngle, 1e-6, 0.25, &rho, &drho);
  EXPECT_NEAR(rho, 0.5, 1e-5);
}

}  // namespace
}  // namespace posereg::cost_functions
