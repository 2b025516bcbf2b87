// posereg finetune's library entry point (src/train/finetuner.h) on a small
// real fixture that the posereg binary makes: render two classes, cache
// features of a random VGG-M-shaped model, fit heads. (Moved from
// tests/train/finetuner_test.cc: tests that run the binary live here.)
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "network/architecture.h"
#include "network/model_file.h"
#include "src/train/finetuner.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::train {
namespace {

using ::testing::HasSubstr;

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
  static void TearDownTestSuite() {
    delete temp_dir_;  // removes the directory
    temp_dir_ = nullptr;
  }
  static void SetUpTestSuite() {
    temp_dir_ =
        new test_util::ScopedTempDir("finetune", test_util::BuildTestTmp());
    dir_ = temp_dir_->path();
    std::string error;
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
  static test_util::ScopedTempDir* temp_dir_;
  static std::string dir_;
};
test_util::ScopedTempDir* FinetuneRunTest::temp_dir_ = nullptr;
std::string FinetuneRunTest::dir_;

// Parameters (of all heads) that differ between two heads files of the
// same classes.
int64_t CountDifferentParameters(const std::string& path_a,
                                 const std::string& path_b) {
  const HeadSet a = LoadHeads(path_a), b = LoadHeads(path_b);
  EXPECT_EQ(a.heads.size(), b.heads.size());
  int64_t different = 0;
  for (size_t c = 0; c < a.heads.size() && c < b.heads.size(); ++c) {
    if (!a.heads[c] || !b.heads[c]) {
      ADD_FAILURE() << "no head for " << a.class_names[c];
      continue;
    }
    for (int64_t k = 0; k < a.heads[c]->num_parameters(); ++k) {
      different += a.heads[c]->flat_parameters().data()[k] !=
                   b.heads[c]->flat_parameters().data()[k];
    }
  }
  return different;
}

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
  EXPECT_EQ(CountDifferentParameters(straight.heads_path, resumed.heads_path),
            0);
  // The fine-tuned heads record the settings (the checkpoint's fingerprint,
  // which a resumed run shares).
  const HeadSet a = LoadHeads(straight.heads_path),
                b = LoadHeads(resumed.heads_path);
  EXPECT_EQ(a.options.value("epochs", -1), Options(dir_).epochs);
  EXPECT_EQ(a.options.value("samples", -1), 48);
  EXPECT_FALSE(a.options.contains("out_dir"));
  EXPECT_EQ(a.options, b.options);
}

// Box jitter re-cuts every training crop each epoch: the heads differ from
// those of the same run without it, and an interrupted run still resumes
// to the same weights (the draws depend on seed and epoch only).
TEST_F(FinetuneRunTest, BoxJitterChangesTheCropsAndResumesExactly) {
  std::string error;
  FinetuneOptions plain = Options(dir_ + "/ft_plain2");
  plain.epochs = 2;
  FinetuneResult unjittered;
  ASSERT_TRUE(Finetune(plain, &unjittered, &error)) << error;
  FinetuneOptions o = Options(dir_ + "/ft_jitter");
  o.epochs = 2;
  o.box_shift = 0.05;
  o.box_scale = 0.1;
  FinetuneResult straight;
  ASSERT_TRUE(Finetune(o, &straight, &error)) << error;
  ASSERT_TRUE(straight.finished);
  EXPECT_GT(
      CountDifferentParameters(unjittered.heads_path, straight.heads_path), 0);

  FinetuneOptions first = o;
  first.out_dir = dir_ + "/ft_jitter_resumed";
  first.max_epochs_this_run = 1;
  FinetuneResult partial, resumed;
  ASSERT_TRUE(Finetune(first, &partial, &error)) << error;
  EXPECT_FALSE(partial.finished);
  first.max_epochs_this_run = 0;
  ASSERT_TRUE(Finetune(first, &resumed, &error)) << error;
  ASSERT_TRUE(resumed.finished && resumed.resumed);
  EXPECT_EQ(resumed.final_loss, straight.final_loss);
  EXPECT_EQ(CountDifferentParameters(straight.heads_path, resumed.heads_path),
            0);
}

TEST_F(FinetuneRunTest, BadOptionsAreOneClearError) {
  FinetuneResult result;
  std::string error;
  FinetuneOptions o = Options(dir_ + "/ft_bad");
  o.optimizer = "rmsprop";
  EXPECT_FALSE(Finetune(o, &result, &error));
  EXPECT_NE(error.find("optimizer: unknown value 'rmsprop'"), std::string::npos)
      << error;
  o = Options(dir_ + "/ft_bad");
  o.box_shift = 0.6;
  EXPECT_FALSE(Finetune(o, &result, &error));
  EXPECT_NE(error.find("box_shift must be in [0, 0.5], got 0.6"),
            std::string::npos)
      << error;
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

// The library's check names FinetuneOptions' fields (epochs, optimizer);
// the command names its flags, which carry a finetune_ prefix. The options
// are refused before any file is read.
TEST(FinetuneCliTest, BadOptionsNameTheFlag) {
  const std::string common =
      "finetune --dataset=none --model=none.h5 --heads=none.h5 --out=none ";
  std::string output;
  EXPECT_EQ(test_util::RunPosereg(common + "--finetune_epochs=0", &output), 1);
  EXPECT_THAT(output,
              HasSubstr("finetune: --finetune_epochs must be >= 1, got 0"));
  EXPECT_EQ(
      test_util::RunPosereg(common + "--finetune_optimizer=rmsprop", &output),
      1);
  EXPECT_THAT(output, HasSubstr("finetune: --finetune_optimizer: unknown "
                                "value 'rmsprop' (sgd, adam)"));
}

}  // namespace
}  // namespace posereg::train
