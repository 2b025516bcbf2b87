#include "src/train/batch_norm_rescale.h"

#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "network/architecture.h"
#include "src/train/head_fitter.h"

namespace posereg::train {
namespace {

constexpr int kInputs = 6;
constexpr int kRows = 300;

// A head like a strongly weight-decayed fit: small first-layer weights (so
// tiny BatchNorm variances, some below epsilon), random BatchNorm affine
// parameters, population statistics of random features.
struct DecayedHead {
  std::unique_ptr<network::Network> head;
  std::vector<float> features;
};

DecayedHead MakeDecayedHead(network::PoseOutput output, uint64_t seed) {
  network::PoseHeadOptions o;
  o.input_dim = kInputs;
  o.hidden = {5, 4};
  o.output = output;
  o.seed = seed;
  DecayedHead h;
  h.head = std::make_unique<network::Network>(network::PoseHeadSpec(o));
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0, 1);
  std::uniform_real_distribution<float> uniform(0.5f, 2.0f);
  h.features.resize(kRows * kInputs);
  for (float& x : h.features) x = normal(rng);
  for (network::ParameterT<float>* p : h.head->parameters()) {
    const bool batch_norm = p->name.rfind("bn", 0) == 0;
    for (int64_t i = 0; i < p->value.size(); ++i) {
      if (batch_norm && p->name.find(".weight") != std::string::npos) {
        p->value.data()[i] = uniform(rng);
      } else if (batch_norm) {
        p->value.data()[i] = 0.3f * normal(rng);
      } else if (p->name == "fc1.weight" || p->name == "fc1.bias") {
        // Rows of decreasing scale: variances from ~1e-2 down to ~1e-8,
        // around and below epsilon (1e-5).
        const int row =
            static_cast<int>(i / (p->name == "fc1.weight" ? kInputs : 1));
        p->value.data()[i] *= std::pow(10.0f, -1.0f - 0.8f * row);
      }
    }
  }
  RecomputeBatchNormStatistics(h.head.get(), h.features.data(), kRows);
  return h;
}

std::vector<float> InferenceOutputs(network::Network* head,
                                    std::vector<float>& features) {
  head->SetTraining(false);
  const network::Tensor input =
      network::Tensor::View(features.data(), network::Shape{kRows, kInputs});
  const network::Tensor& y = head->Forward(input);
  return std::vector<float>(y.data(), y.data() + y.size());
}

class BatchNormRescaleTest
    : public ::testing::TestWithParam<network::PoseOutput> {};

TEST_P(BatchNormRescaleTest, SameOutputsAndUnitVarianceInputs) {
  DecayedHead h = MakeDecayedHead(GetParam(), 7);
  std::vector<float> before = InferenceOutputs(h.head.get(), h.features);
  const float fc1_row0 = h.head->parameter("fc1.weight")->value.data()[0];
  const float var0 = h.head->buffer("bn1.running_var")->value.data()[0];
  ASSERT_LT(h.head->buffer("bn1.running_var")->value.data()[4], 1e-6f);

  // Every channel of both BatchNorm layers (5 + 4) has variance > 0.
  EXPECT_EQ(RescaleBatchNormInputsToUnitVariance(h.head.get()), 9);
  std::vector<float> after = InferenceOutputs(h.head.get(), h.features);
  ASSERT_EQ(before.size(), after.size());
  for (size_t i = 0; i < before.size(); ++i)
    EXPECT_NEAR(after[i], before[i], 2e-5f * (1 + std::abs(before[i]))) << i;
  EXPECT_NEAR(h.head->parameter("fc1.weight")->value.data()[0],
              fc1_row0 / std::sqrt(var0), 1e-5f * std::abs(fc1_row0 / var0));

  // The statistics it wrote are the population's at the new weights: the
  // inputs of every BatchNorm channel now have unit variance.
  RecomputeBatchNormStatistics(h.head.get(), h.features.data(), kRows);
  for (const char* bn : {"bn1", "bn2"}) {
    const network::BufferT<float>* var =
        h.head->buffer(std::string(bn) + ".running_var");
    for (int64_t c = 0; c < var->value.size(); ++c)
      EXPECT_NEAR(var->value.data()[c], 1.0f, 1e-3f) << bn << " " << c;
  }
}

TEST_P(BatchNormRescaleTest, FirstSgdStepMovesOutputsAtUnitScale) {
  // The reason for the rescale: with frozen statistics, the output change of
  // one SGD step on fc1 grows as 1 / var. Measured before and after.
  auto output_change = [](bool rescale, network::PoseOutput output) {
    DecayedHead h = MakeDecayedHead(output, 11);
    if (rescale) RescaleBatchNormInputsToUnitVariance(h.head.get());
    std::vector<float> before = InferenceOutputs(h.head.get(), h.features);
    network::Tensor ones(network::Shape{kRows, network::PoseOutputDim(output)});
    for (int64_t i = 0; i < ones.size(); ++i) ones.data()[i] = 1.0f / kRows;
    h.head->ZeroGradients();
    h.head->Backward(ones);
    network::ParameterT<float>* w = h.head->parameter("fc1.weight");
    for (int64_t i = 0; i < w->value.size(); ++i)
      w->value.data()[i] -= 1e-3f * w->grad.data()[i];
    std::vector<float> after = InferenceOutputs(h.head.get(), h.features);
    double change = 0;
    for (size_t i = 0; i < before.size(); ++i)
      change = std::max(change, std::abs(double(after[i]) - before[i]));
    return change;
  };
  const double raw = output_change(false, GetParam());
  const double rescaled = output_change(true, GetParam());
  EXPECT_GT(raw, 100 * rescaled) << raw << " vs " << rescaled;
  EXPECT_GT(rescaled, 0);
}

TEST(BatchNormRescale, ConstantChannelIsLeftAlone) {
  DecayedHead h = MakeDecayedHead(network::PoseOutput::kQuaternion, 3);
  network::ParameterT<float>* w = h.head->parameter("fc1.weight");
  for (int i = 0; i < kInputs; ++i) w->value.data()[2 * kInputs + i] = 0;
  RecomputeBatchNormStatistics(h.head.get(), h.features.data(), kRows);
  ASSERT_EQ(h.head->buffer("bn1.running_var")->value.data()[2], 0.0f);
  const float mean = h.head->buffer("bn1.running_mean")->value.data()[2];
  EXPECT_EQ(RescaleBatchNormInputsToUnitVariance(h.head.get()), 8);
  EXPECT_EQ(h.head->buffer("bn1.running_var")->value.data()[2], 0.0f);
  EXPECT_EQ(h.head->buffer("bn1.running_mean")->value.data()[2], mean);
}

INSTANTIATE_TEST_SUITE_P(Outputs, BatchNormRescaleTest,
                         ::testing::Values(network::PoseOutput::kAxisAngle,
                                           network::PoseOutput::kQuaternion));

}  // namespace
}  // namespace posereg::train
