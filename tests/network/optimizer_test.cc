// Optimiser steps against hand-computed values and an independent scalar
// re-implementation of the PyTorch update rules; schedules; groups;
// checkpoint / resume of the optimiser state (bit-identical continuation).
#include "network/optimizer.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <memory>
#include <random>

#include "network/architecture.h"
#include "network/kernels.h"
#include "network/model_file.h"
#include "network/network.h"
#include "src/util/hdf5_file.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::network {
namespace {

// A one-element parameter with its own storage.
struct ScalarParam {
  explicit ScalarParam(double w) {
    p.name = "w";
    p.shape = Shape{1};
    p.value = TensorT<double>(Shape{1});
    p.grad = TensorT<double>(Shape{1});
    p.value[0] = w;
  }
  double& value() { return p.value[0]; }
  double& grad() { return p.grad[0]; }
  ParameterT<double> p;
};

std::vector<ParameterGroupT<double>> Group(ParameterT<double>* p, double wd,
                                           double lr_scale = 1.0) {
  ParameterGroupT<double> g;
  g.name = "all";
  g.parameters = {p};
  g.weight_decay = wd;
  g.lr_scale = lr_scale;
  return {g};
}

TEST(SgdTest, MomentumAndWeightDecayHandComputed) {
  ScalarParam w(1.0);
  SgdOptions options;
  options.momentum = 0.9;
  SgdT<double> sgd(Group(&w.p, 0.1), options);
  w.grad() = 0.2;
  sgd.Step(0.5);
  // d = 0.2 + 0.1 * 1 = 0.3; buf = 0.3; w = 1 - 0.5 * 0.3
  EXPECT_NEAR(w.value(), 0.85, 1e-15);
  w.grad() = -0.4;
  sgd.Step(0.5);
  // d = -0.4 + 0.085 = -0.315; buf = 0.27 - 0.315 = -0.045; w += 0.0225
  EXPECT_NEAR(w.value(), 0.8725, 1e-15);
}

TEST(SgdTest, NesterovDampeningAndPlain) {
  ScalarParam a(1.0), b(1.0), c(1.0);
  SgdOptions nesterov;
  nesterov.momentum = 0.9;
  nesterov.nesterov = true;
  SgdT<double> opt_a(Group(&a.p, 0.1), nesterov);
  a.grad() = 0.2;
  opt_a.Step(0.5);
  EXPECT_NEAR(a.value(), 1 - 0.5 * (0.3 + 0.9 * 0.3), 1e-15);
  SgdOptions damp;
  damp.momentum = 0.5;
  damp.dampening = 0.5;
  SgdT<double> opt_b(Group(&b.p, 0.0), damp);
  b.grad() = 1.0;
  opt_b.Step(0.1);  // first step: buf = g (no dampening), PyTorch
  EXPECT_NEAR(b.value(), 0.9, 1e-15);
  opt_b.Step(0.1);  // buf = 0.5 * 1 + 0.5 * 1 = 1
  EXPECT_NEAR(b.value(), 0.8, 1e-15);
  SgdOptions plain;
  plain.momentum = 0;
  SgdT<double> opt_c(Group(&c.p, 0.5), plain);
  c.grad() = 2.0;
  opt_c.Step(0.1);  // w -= 0.1 * (2 + 0.5)
  EXPECT_NEAR(c.value(), 0.75, 1e-15);
}

// Independent scalar Adam (the formulas of torch.optim.Adam).
struct ReferenceAdam {
  double b1, b2, eps, wd, lr;
  bool decoupled;
  double m = 0, v = 0;
  int t = 0;
  double Step(double w, double g) {
    ++t;
    if (decoupled) {
      w *= 1 - lr * wd;
    } else {
      g += wd * w;
    }
    m = b1 * m + (1 - b1) * g;
    v = b2 * v + (1 - b2) * g * g;
    const double m_hat = m / (1 - std::pow(b1, t));
    const double v_hat = v / (1 - std::pow(b2, t));
    return w - lr * m_hat / (std::sqrt(v_hat) + eps);
  }
};

TEST(AdamTest, FirstStepHandComputed) {
  ScalarParam w(1.0);
  AdamT<double> adam(Group(&w.p, 0.0), AdamOptions());
  w.grad() = 0.2;
  adam.Step(0.1);
  // m_hat = 0.2, v_hat = 0.04: w = 1 - 0.1 * 0.2 / (0.2 + 1e-8)
  EXPECT_NEAR(w.value(), 1 - 0.1 * 0.2 / (0.2 + 1e-8), 1e-15);
}

TEST(AdamTest, MatchesReferenceWithLargeEpsilonAndWeightDecay) {
  // eps = 0.05 is large enough that eps inside the sqrt would differ by far
  // more than the tolerance.
  for (bool decoupled : {false, true}) {
    ScalarParam w(0.7);
    AdamOptions options;
    options.beta1 = 0.8;
    options.beta2 = 0.95;
    options.epsilon = 0.05;
    options.decoupled_weight_decay = decoupled;
    AdamT<double> adam(Group(&w.p, 0.3), options);
    ReferenceAdam ref{0.8, 0.95, 0.05, 0.3, 0.02, decoupled};
    double w_ref = 0.7;
    const double grads[5] = {0.5, -1.0, 0.25, 2.0, -0.3};
    for (double g : grads) {
      w.grad() = g;
      adam.Step(0.02);
      w_ref = ref.Step(w_ref, g);
      EXPECT_NEAR(w.value(), w_ref, 1e-14) << "decoupled " << decoupled;
    }
    EXPECT_EQ(adam.steps(), 5);
  }
}

TEST(OptimizerTest, FrozenGroupAndLearningRateScale) {
  ScalarParam frozen(1.0), scaled(1.0), normal(1.0);
  ParameterGroupT<double> g0, g1, g2;
  g0.parameters = {&frozen.p};
  g0.frozen = true;
  g1.parameters = {&scaled.p};
  g1.lr_scale = 0.5;
  g2.parameters = {&normal.p};
  SgdOptions plain;
  plain.momentum = 0;
  SgdT<double> sgd({g0, g1, g2}, plain);
  frozen.grad() = scaled.grad() = normal.grad() = 1.0;
  sgd.Step(0.2);
  EXPECT_EQ(frozen.value(), 1.0);
  EXPECT_NEAR(scaled.value(), 0.9, 1e-15);
  EXPECT_NEAR(normal.value(), 0.8, 1e-15);
  AdamT<double> adam({g0, g1}, AdamOptions());
  adam.Step(0.2);
  EXPECT_EQ(frozen.value(), 1.0);
  EXPECT_NEAR(scaled.value(), 0.9 - 0.1 * 1 / (1 + 1e-8), 1e-12);
}

TEST(OptimizerTest, FloatTensorsMatchDouble) {
  // A big float parameter (takes the multi-threaded update path).
  const int n = 100000;
  ParameterT<float> p;
  p.shape = Shape{n};
  p.value = Tensor(p.shape);
  p.grad = Tensor(p.shape);
  for (int i = 0; i < n; ++i) {
    p.value[i] = std::sin(0.001f * i);
    p.grad[i] = std::cos(0.003f * i);
  }
  ParameterGroupT<float> g;
  g.parameters = {&p};
  g.weight_decay = 0.01;
  Adam adam({g}, AdamOptions());
  ReferenceAdam ref{0.9, 0.999, 1e-8, 0.01, 1e-3, false};
  adam.Step(1e-3);
  adam.Step(1e-3);
  for (int i = 0; i < n; i += 997) {
    ReferenceAdam r = ref;
    double w = std::sin(0.001f * i);
    w = r.Step(w, std::cos(0.003f * i));
    w = r.Step(w, std::cos(0.003f * i));
    EXPECT_NEAR(p.value[i], w, 1e-6);
  }
}

TEST(LearningRateScheduleTest, Schedules) {
  const auto inv = LearningRateSchedule::InverseEpoch(0.01);
  EXPECT_DOUBLE_EQ(inv.At(0), 0.01);
  EXPECT_DOUBLE_EQ(inv.At(3), 0.0025);
  const auto step = LearningRateSchedule::Step(0.1, 0.5, 2);
  EXPECT_DOUBLE_EQ(step.At(0), 0.1);
  EXPECT_DOUBLE_EQ(step.At(1), 0.1);
  EXPECT_DOUBLE_EQ(step.At(2), 0.05);
  EXPECT_DOUBLE_EQ(step.At(5), 0.025);
  EXPECT_DOUBLE_EQ(LearningRateSchedule::Constant(0.3).At(100), 0.3);
  LearningRateSchedule parsed;
  std::string error;
  ASSERT_TRUE(LearningRateSchedule::Parse("step:10:0.1", 0.2, &parsed, &error));
  EXPECT_EQ(parsed.kind, LearningRateSchedule::Kind::kStep);
  EXPECT_DOUBLE_EQ(parsed.At(25), 0.2 * 0.1 * 0.1);
  ASSERT_TRUE(LearningRateSchedule::Parse("inverse", 0.2, &parsed, &error));
  EXPECT_DOUBLE_EQ(parsed.At(1), 0.1);
  ASSERT_TRUE(LearningRateSchedule::Parse("constant", 0.2, &parsed, &error));
  for (const char* bad :
       {"step:0:0.1", "step:10", "step:x:0.1", "cosine", ""}) {
    EXPECT_FALSE(LearningRateSchedule::Parse(bad, 0.2, &parsed, &error)) << bad;
    EXPECT_NE(error.find("schedule"), std::string::npos);
  }
}

// ---- checkpoint / resume

using ::testing::HasSubstr;
using util::HdfFile;

ArchitectureSpec CheckpointHead(uint64_t seed) {
  PoseHeadOptions options;
  options.name = "head";
  options.input_dim = 16;
  options.hidden = {12, 8};
  options.seed = seed;
  return PoseHeadSpec(options);
}

// Two groups (different rate scales and weight decays) over the head.
std::vector<ParameterGroup> CheckpointGroups(Network& net) {
  std::vector<ParameterGroup> groups(2);
  groups[0].name = "lower";
  groups[0].parameters = net.LayerParameters(0, net.LayerIndex("relu1"));
  groups[0].lr_scale = 0.5;
  groups[0].weight_decay = 1e-3;
  groups[1].name = "upper";
  groups[1].parameters =
      net.LayerParameters(net.LayerIndex("relu1") + 1, net.num_layers() - 1);
  return groups;
}

using OptimizerFactory =
    std::function<std::unique_ptr<Optimizer>(std::vector<ParameterGroup>)>;

// Training step `step` (0-based) on data that depends only on the step index:
// MSE on a batch of 8, then an optimiser step.
void TrainStep(Network& net, Optimizer& optimizer, int step) {
  std::mt19937 rng(1000 + step);
  std::uniform_real_distribution<float> u(-1, 1);
  Tensor x(Shape{8, 16}), target(Shape{8, 3}), grad(Shape{8, 3});
  for (int64_t i = 0; i < x.size(); ++i) x[i] = u(rng);
  for (int64_t i = 0; i < target.size(); ++i) target[i] = u(rng);
  const Tensor& y = net.Forward(x);
  MeanSquaredError(y.data(), target.data(), 8, 3, grad.data());
  net.Backward(grad);
  optimizer.Step(0.01);
}

std::vector<float> Values(Network& net) {
  const Tensor& flat = net.flat_parameters();
  return std::vector<float>(flat.data(), flat.data() + flat.size());
}

// Bit-identical (not merely close) element sequences.
bool BitIdentical(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() &&
         std::memcmp(a.data(), b.data(), sizeof(float) * a.size()) == 0;
}

class OptimizerCheckpointTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = temp_dir_.path(); }
  std::string Path(const std::string& name) const {
    return (dir_ / name).string();
  }

  // 3 steps, checkpoint (parameters, buffers, optimiser state), 3 more steps;
  // then a fresh network (other initial weights) and optimiser restored from
  // the checkpoint run the same 3 steps: every parameter, BatchNorm buffer
  // and state tensor must be bit-identical. A control run that restores only
  // the network must differ (so the state really matters to the test).
  void CheckResumeIsBitIdentical(const OptimizerFactory& make,
                                 const std::vector<std::string>& kinds) {
    const std::string path = Path("checkpoint.h5");
    Network net(CheckpointHead(1));
    net.SetTraining(true);
    std::unique_ptr<Optimizer> optimizer = make(CheckpointGroups(net));
    for (int step = 0; step < 3; ++step) TrainStep(net, *optimizer, step);
    std::string error;
    {
      HdfFile file(path, HdfFile::Mode::kCreate);
      SaveNetwork(file, "/network", net);
      ASSERT_TRUE(SaveOptimizerState(file, "/optimizer", *optimizer, &error))
          << error;
    }
    for (int step = 3; step < 6; ++step) TrainStep(net, *optimizer, step);
    const std::vector<float> expected = Values(net);

    // The state names: one per parameter and kind, "<param>.<kind>".
    const auto state = optimizer->StateTensors();
    ASSERT_EQ(state.size(), net.parameters().size() * kinds.size());
    for (size_t i = 0; i < state.size(); ++i) {
      const ParameterT<float>* p = net.parameters()[i / kinds.size()];
      EXPECT_EQ(state[i].first, p->name + "." + kinds[i % kinds.size()]);
      EXPECT_EQ(state[i].second->shape(), p->shape);
    }

    Network resumed(CheckpointHead(2));  // other initial weights
    resumed.SetTraining(true);
    ASSERT_FALSE(BitIdentical(Values(resumed), Values(net)));
    std::unique_ptr<Optimizer> restored = make(CheckpointGroups(resumed));
    {
      HdfFile file(path, HdfFile::Mode::kRead);
      ASSERT_TRUE(LoadNetworkWeights(file, "/network", &resumed, &error))
          << error;
      ASSERT_TRUE(
          LoadOptimizerState(file, "/optimizer", restored.get(), &error))
          << error;
    }
    EXPECT_EQ(restored->steps(), 3);
    for (int step = 3; step < 6; ++step) TrainStep(resumed, *restored, step);
    EXPECT_EQ(restored->steps(), 6);
    EXPECT_TRUE(BitIdentical(Values(resumed), expected));
    for (size_t b = 0; b < net.buffers().size(); ++b) {
      const Tensor& want = net.buffers()[b]->value;
      const Tensor& got = resumed.buffers()[b]->value;
      EXPECT_TRUE(BitIdentical(
          std::vector<float>(got.data(), got.data() + got.size()),
          std::vector<float>(want.data(), want.data() + want.size())))
          << net.buffers()[b]->name;
    }
    const auto restored_state = restored->StateTensors();
    for (size_t i = 0; i < state.size(); ++i) {
      const Tensor& want = *state[i].second;
      const Tensor& got = *restored_state[i].second;
      EXPECT_TRUE(BitIdentical(
          std::vector<float>(got.data(), got.data() + got.size()),
          std::vector<float>(want.data(), want.data() + want.size())))
          << state[i].first;
    }

    // Control: the network alone, with a fresh optimiser, does not resume.
    Network control(CheckpointHead(2));
    control.SetTraining(true);
    std::unique_ptr<Optimizer> fresh = make(CheckpointGroups(control));
    {
      HdfFile file(path, HdfFile::Mode::kRead);
      ASSERT_TRUE(LoadNetworkWeights(file, "/network", &control, &error))
          << error;
    }
    for (int step = 3; step < 6; ++step) TrainStep(control, *fresh, step);
    EXPECT_FALSE(BitIdentical(Values(control), expected));
  }

  const test_util::ScopedTempDir temp_dir_{"posereg_optimizer_test"};
  std::filesystem::path dir_;
};

TEST_F(OptimizerCheckpointTest, AdamResumesBitIdentically) {
  CheckResumeIsBitIdentical(
      [](std::vector<ParameterGroup> groups) {
        return std::make_unique<Adam>(std::move(groups), AdamOptions());
      },
      {"exp_avg", "exp_avg_sq"});
}

TEST_F(OptimizerCheckpointTest, AdamWResumesBitIdentically) {
  CheckResumeIsBitIdentical(
      [](std::vector<ParameterGroup> groups) {
        AdamOptions options;
        options.decoupled_weight_decay = true;
        return std::make_unique<Adam>(std::move(groups), options);
      },
      {"exp_avg", "exp_avg_sq"});
}

TEST_F(OptimizerCheckpointTest, SgdMomentumResumesBitIdentically) {
  CheckResumeIsBitIdentical(
      [](std::vector<ParameterGroup> groups) {
        SgdOptions options;
        options.momentum = 0.9;
        return std::make_unique<Sgd>(std::move(groups), options);
      },
      {"momentum_buffer"});
}

TEST_F(OptimizerCheckpointTest, SgdNesterovResumesBitIdentically) {
  CheckResumeIsBitIdentical(
      [](std::vector<ParameterGroup> groups) {
        SgdOptions options;
        options.momentum = 0.8;
        options.dampening = 0.1;
        options.nesterov = true;
        return std::make_unique<Sgd>(std::move(groups), options);
      },
      {"momentum_buffer"});
}

TEST(OptimizerStateTest, PlainSgdHasNoStateTensors) {
  ScalarParam w(1.0);
  SgdOptions plain;
  plain.momentum = 0;
  SgdT<double> sgd(Group(&w.p, 0.0), plain);
  EXPECT_TRUE(sgd.StateTensors().empty());
  sgd.set_steps(7);
  EXPECT_EQ(sgd.steps(), 7);
}

// Restoring the step counter alone changes Adam's bias correction exactly as
// the reference does after that many steps.
TEST(OptimizerStateTest, SetStepsDrivesAdamBiasCorrection) {
  ScalarParam w(0.5);
  AdamT<double> adam(Group(&w.p, 0.0), AdamOptions());
  ReferenceAdam ref{0.9, 0.999, 1e-8, 0.0, 0.1, false};
  double w_ref = 0.5;
  for (int i = 0; i < 4; ++i) w_ref = ref.Step(w_ref, 0.3);
  // Copy the reference's moments and t into the optimiser, take one step.
  w.value() = w_ref;
  auto state = adam.StateTensors();
  ASSERT_EQ(state.size(), 2u);
  EXPECT_EQ(state[0].first, "w.exp_avg");
  EXPECT_EQ(state[1].first, "w.exp_avg_sq");
  (*state[0].second)[0] = ref.m;
  (*state[1].second)[0] = ref.v;
  adam.set_steps(4);
  w.grad() = -0.2;
  adam.Step(0.1);
  EXPECT_NEAR(w.value(), ref.Step(w_ref, -0.2), 1e-15);
  EXPECT_EQ(adam.steps(), 5);
}

TEST_F(OptimizerCheckpointTest, LoadErrorsNameTheProblem) {
  const std::string path = Path("state.h5");
  Network net(CheckpointHead(1));
  Adam adam(CheckpointGroups(net), AdamOptions());
  std::string error;
  {
    HdfFile file(path, HdfFile::Mode::kCreate);
    ASSERT_TRUE(SaveOptimizerState(file, "/opt", adam, &error)) << error;
  }
  HdfFile file(path, HdfFile::Mode::kRead);
  // Wrong optimiser type.
  SgdOptions momentum;
  Sgd sgd(CheckpointGroups(net), momentum);
  EXPECT_FALSE(LoadOptimizerState(file, "/opt", &sgd, &error));
  EXPECT_THAT(error, HasSubstr("'adam'"));
  EXPECT_THAT(error, HasSubstr("'sgd'"));
  // No state in that group.
  Adam other(CheckpointGroups(net), AdamOptions());
  EXPECT_FALSE(LoadOptimizerState(file, "/nothing", &other, &error));
  EXPECT_THAT(error, HasSubstr("no optimizer state"));
  // A wider first layer: shape mismatch named by tensor and dimension.
  PoseHeadOptions wide;
  wide.name = "head";
  wide.input_dim = 16;
  wide.hidden = {13, 8};
  Network wide_net(PoseHeadSpec(wide));
  Adam wide_adam(CheckpointGroups(wide_net), AdamOptions());
  EXPECT_FALSE(LoadOptimizerState(file, "/opt", &wide_adam, &error));
  EXPECT_THAT(error, HasSubstr("fc1.weight.exp_avg: dimension 0 is 12 in the "
                               "file, 13 in the optimizer"));
  EXPECT_EQ(wide_adam.steps(), 0);
  // A deeper head: a state tensor missing from the file, named.
  PoseHeadOptions deep;
  deep.name = "head";
  deep.input_dim = 16;
  deep.hidden = {12, 8, 4};
  Network deep_net(PoseHeadSpec(deep));
  std::vector<ParameterGroup> all(1);
  all[0].parameters = deep_net.parameters();
  Adam deep_adam(all, AdamOptions());
  EXPECT_FALSE(LoadOptimizerState(file, "/opt", &deep_adam, &error));
  EXPECT_THAT(error, HasSubstr("fc3.weight.exp_avg: missing"));
  // A shallower head: the file has tensors the optimiser does not.
  PoseHeadOptions shallow;
  shallow.name = "head";
  shallow.input_dim = 16;
  shallow.hidden = {12};
  Network shallow_net(PoseHeadSpec(shallow));
  std::vector<ParameterGroup> few(1);
  few[0].parameters = shallow_net.parameters();
  Adam shallow_adam(few, AdamOptions());
  EXPECT_FALSE(LoadOptimizerState(file, "/opt", &shallow_adam, &error));
  EXPECT_THAT(error, HasSubstr("but not in the adam optimizer"));
}

}  // namespace
}  // namespace posereg::network
