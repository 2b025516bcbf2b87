#include "src/train/finetuner.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>

#include "network/architecture.h"
#include "network/model_file.h"
#include "src/so3/rotation.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"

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

// Gradients of the weighted geodesic loss through the heads AND the feature
// network (network/pose_model.h), in double precision, against central
// differences, at a few parameters of every layer with parameters.
TEST(FinetunerTest, GradientThroughTheWholeNetworkMatchesFiniteDifferences) {
  for (RotationParam param :
       {RotationParam::kAxisAngle, RotationParam::kQuaternion}) {
    network::ArchitectureSpec spec;
    std::string error;
    ASSERT_TRUE(
        network::ParseArchitectureString(kTinyFeatures, "tiny", &spec, &error))
        << error;
    auto features = std::make_unique<network::NetworkT<double>>(spec);
    std::vector<std::unique_ptr<network::NetworkT<double>>> heads;
    for (int h = 0; h < 2; ++h) {
      network::PoseHeadOptions o;
      o.input_dim = 10;
      o.hidden = {6};
      o.output = param == RotationParam::kAxisAngle
                     ? network::PoseOutput::kAxisAngle
                     : network::PoseOutput::kQuaternion;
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
    for (int64_t k = 0; k < images.size(); ++k) images.data()[k] = normal(rng);
    const int class_ids[n] = {0, 1, 0, 1, 1, 0, 0, 1};
    std::vector<RotationTarget> targets;
    std::vector<double> weights;
    for (int i = 0; i < n; ++i) {
      targets.emplace_back(RandomRotation(&rng));
      weights.push_back(class_ids[i] == 0 ? 0.5 : 1.5);
    }
    network::TensorT<double> grad(network::Shape{n, model.output_dim()});
    auto loss_at = [&]() {
      return WeightedGeodesicLoss<double>(
          param, model.Forward(images, class_ids), targets, weights, nullptr);
    };
    WeightedGeodesicLoss<double>(param, model.Forward(images, class_ids),
                                 targets, weights, &grad);
    model.Backward(grad);
    std::vector<network::ParameterT<double>*> parameters =
        model.features().parameters();
    for (int h = 0; h < 2; ++h) {
      for (auto* p : model.head(h).parameters()) parameters.push_back(p);
    }
    int checked = 0, kinks = 0;
    for (network::ParameterT<double>* p : parameters) {
      // Copy the analytic gradient first: Forward/Backward below overwrite it.
      std::vector<double> analytic(p->grad.data(),
                                   p->grad.data() + p->grad.size());
      for (int64_t k : {int64_t{0}, p->value.size() / 2, p->value.size() - 1}) {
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

int RunPosereg(const std::string& args) {
  const std::string command =
      "'" + std::string(POSEREG_BIN) + "' " + args + " > /dev/null 2>&1";
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// A small real run: render two classes, cache features of a random
// VGG-M-shaped model, fit heads, then fine-tune. The training loss must go
// down, and an interrupted + resumed fine-tuning must end where an
// uninterrupted one does.
class FinetuneRunTest : public ::testing::Test {
 protected:
  static void TearDownTestSuite() { std::filesystem::remove_all(dir_); }
  static void SetUpTestSuite() {
    dir_ = std::string(POSEREG_BINARY_DIR) + "/test_tmp/finetune_" +
           std::to_string(::getpid());
    std::system(("rm -rf '" + dir_ + "'").c_str());
    std::string error;
    ASSERT_TRUE(util::MakeDirectories(dir_, &error)) << error;
    ASSERT_EQ(RunPosereg("render --out=" + dir_ +
                         "/data --classes=car,chair --images_per_class=24 "
                         "--size=96 --split=train --seed=5 --quiet"),
              0);
    network::ArchitectureSpec spec;
    ASSERT_TRUE(network::LoadArchitecture(
        std::string(POSEREG_SOURCE_DIR) + "/data/arch/vggm_small.json", &spec,
        &error))
        << error;
    network::Network net(spec);
    net.InitializeParameters(9);
    network::ModelMetadata metadata;
    metadata.has_preprocessing = true;
    metadata.preprocessing.mean = {104, 117, 123};
    metadata.preprocessing.scale = 1.0 / 64;
    metadata.preprocessing.input_height = metadata.preprocessing.input_width =
        96;
    ASSERT_TRUE(network::SaveModel(dir_ + "/model.h5", net, metadata, &error))
        << error;
    ASSERT_EQ(
        RunPosereg("cache --dataset=" + dir_ +
                   "/data --split=imagenet_train --model=" + dir_ +
                   "/model.h5 --layer=fc6 --out=" + dir_ + "/train.h5 --quiet"),
        0);
    ASSERT_EQ(RunPosereg("fit --cache=" + dir_ +
                         "/train.h5 --hidden=32,16 --stage1_iterations=20 "
                         "--stage2_iterations=20 --out=" +
                         dir_ + "/heads.h5 --quiet"),
              0);
  }
  static FinetuneOptions Options(const std::string& out) {
    FinetuneOptions o;
    o.dataset = dir_ + "/data";
    o.split = "imagenet_train";
    o.model = dir_ + "/model.h5";
    o.heads = dir_ + "/heads.h5";
    o.out_dir = out;
    o.epochs = 3;
    o.batch_size = 8;
    // The heads were fitted on un-mirrored crops only, so the test trains
    // without flips; from a fitted optimum a small rate is needed (1e-4
    // SGD already overshoots on these random features).
    o.flip = false;
    o.learning_rate = 1e-5;
    o.show_progress = false;
    return o;
  }
  static std::string dir_;
};
std::string FinetuneRunTest::dir_;

TEST_F(FinetuneRunTest, LowersTheTrainingLossAndResumesExactly) {
  FinetuneResult straight;
  std::string error;
  ASSERT_TRUE(Finetune(Options(dir_ + "/ft_straight"), &straight, &error))
      << error;
  ASSERT_TRUE(straight.finished);
  EXPECT_EQ(straight.num_samples, 48);
  std::printf("weighted geodesic loss %.4f -> %.4f rad; epochs:",
              straight.initial_loss, straight.final_loss);
  for (const auto& e : straight.epochs) std::printf(" %.4f", e.train_loss);
  std::printf("\n");
  EXPECT_LT(straight.final_loss, straight.initial_loss);

  FinetuneOptions first = Options(dir_ + "/ft_resumed");
  first.max_epochs_this_run = 1;
  FinetuneResult partial;
  ASSERT_TRUE(Finetune(first, &partial, &error)) << error;
  EXPECT_FALSE(partial.finished);
  EXPECT_TRUE(util::FileExists(dir_ + "/ft_resumed/finetune.ckpt.h5"));
  FinetuneResult resumed;
  ASSERT_TRUE(Finetune(Options(dir_ + "/ft_resumed"), &resumed, &error))
      << error;
  ASSERT_TRUE(resumed.finished);
  EXPECT_TRUE(resumed.resumed);
  EXPECT_EQ(resumed.final_loss, straight.final_loss);
  const HeadSet a = LoadHeads(straight.heads_path),
                b = LoadHeads(resumed.heads_path);
  ASSERT_EQ(a.heads.size(), b.heads.size());
  for (size_t c = 0; c < a.heads.size(); ++c) {
    ASSERT_TRUE(a.heads[c] && b.heads[c]);
    for (int64_t k = 0; k < a.heads[c]->num_parameters(); ++k) {
      ASSERT_EQ(a.heads[c]->flat_parameters().data()[k],
                b.heads[c]->flat_parameters().data()[k])
          << a.class_names[c] << " parameter " << k;
    }
  }
}

TEST_F(FinetuneRunTest, BadOptionsAreOneClearError) {
  FinetuneResult result;
  std::string error;
  FinetuneOptions o = Options(dir_ + "/ft_bad");
  o.optimizer = "rmsprop";
  EXPECT_FALSE(Finetune(o, &result, &error));
  EXPECT_NE(error.find("--optimizer"), std::string::npos) << error;
  o = Options(dir_ + "/ft_bad");
  o.heads = dir_ + "/missing.h5";
  EXPECT_FALSE(Finetune(o, &result, &error));
  EXPECT_NE(error.find("missing.h5"), std::string::npos) << error;
  o = Options(dir_ + "/ft_bad");
  o.split = "pascal_val";
  EXPECT_FALSE(Finetune(o, &result, &error));
  EXPECT_NE(error.find("pascal_val"), std::string::npos) << error;
  EXPECT_FALSE(util::FileExists(dir_ + "/ft_bad/heads.h5"));
}

}  // namespace
}  // namespace posereg::train
