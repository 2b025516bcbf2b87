// posereg finetune's library entry point (src/train/finetuner.h) on a small
// real fixture that the posereg binary makes: render two classes, cache
// features of a random VGG-M-shaped model, fit heads. (Moved from
// tests/train/finetuner_test.cc: tests that run the binary live here.)
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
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
#include "tests/fixtures/network_difference.h"
#include "tests/fixtures/random_model.h"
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
    // More training objects that only fine-tuning sees (as the demo's
    // finetune_train).
    ASSERT_EQ(RunPosereg("render --out=" + dir_ +
                         "/data --classes=car,chair --images_per_class=12 "
                         "--size=96 --split=train --source=finetune --seed=6 "
                         "--quiet"),
              0);
    ASSERT_TRUE(test_util::SaveRandomModel(dir_ + "/model.h5", 9, &error))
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

// The differences (test_util::CompareNetworks) between the heads of two
// heads files, summed over the classes that have a head in `path_b` (each
// must have one of the same shape in `path_a`).
test_util::NetworkDifference CompareHeads(const std::string& path_a,
                                          const std::string& path_b) {
  const HeadSet a = LoadHeads(path_a), b = LoadHeads(path_b);
  test_util::NetworkDifference total;
  int64_t compared_heads = 0;
  for (size_t cb = 0; cb < b.heads.size(); ++cb) {
    if (!b.heads[cb]) continue;
    const auto in_a = std::find(a.class_names.begin(), a.class_names.end(),
                                b.class_names[cb]);
    const size_t ca = in_a - a.class_names.begin();
    if (in_a == a.class_names.end() || ca >= a.heads.size() || !a.heads[ca]) {
      ADD_FAILURE() << "no head for " << b.class_names[cb] << " in " << path_a;
      continue;
    }
    ++compared_heads;
    const test_util::NetworkDifference d =
        test_util::CompareNetworks(*a.heads[ca], *b.heads[cb]);
    EXPECT_TRUE(d.same_shape) << b.class_names[cb];
    total.parameters += d.parameters;
    total.buffer_values += d.buffer_values;
  }
  EXPECT_GT(compared_heads, 0) << path_b << " has no heads";
  return total;
}

// Parameters that differ between the heads of two heads files (CompareHeads).
int64_t CountDifferentParameters(const std::string& path_a,
                                 const std::string& path_b) {
  return CompareHeads(path_a, path_b).parameters;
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

// Runs `o` into out_dir stopped after one epoch, then resumed to the end;
// the resumed run's result (checked: the first stopped unfinished, the
// second finished from the checkpoint).
FinetuneResult InterruptAndResume(FinetuneOptions o,
                                  const std::string& out_dir) {
  std::string error;
  o.out_dir = out_dir;
  o.max_epochs_this_run = 1;
  FinetuneResult partial, resumed;
  EXPECT_TRUE(Finetune(o, &partial, &error)) << error;
  EXPECT_FALSE(partial.finished);
  o.max_epochs_this_run = 0;
  EXPECT_TRUE(Finetune(o, &resumed, &error)) << error;
  EXPECT_TRUE(resumed.finished && resumed.resumed);
  return resumed;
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

  const FinetuneResult resumed =
      InterruptAndResume(o, dir_ + "/ft_jitter_resumed");
  ASSERT_TRUE(resumed.finished && resumed.resumed);
  EXPECT_EQ(resumed.final_loss, straight.final_loss);
  EXPECT_EQ(CountDifferentParameters(straight.heads_path, resumed.heads_path),
            0);
}

// Parameters of the fine-tuned feature network (the input model cut at the
// heads' layer) that differ from the input model's; their number in
// *num_parameters.
int64_t CountMovedFeatureParameters(const std::string& input_model,
                                    const std::string& finetuned_model,
                                    int64_t* num_parameters = nullptr) {
  std::string error;
  const std::unique_ptr<network::Network> before =
      network::LoadModel(input_model, &error);
  const std::unique_ptr<network::Network> after =
      network::LoadModel(finetuned_model, &error);
  if (!before || !after) {
    ADD_FAILURE() << error;
    return -1;
  }
  const int64_t n = after->num_parameters();
  EXPECT_LE(n, before->num_parameters());
  if (num_parameters) *num_parameters = n;
  int64_t moved = 0;
  for (int64_t k = 0; k < n && k < before->num_parameters(); ++k) {
    moved += before->flat_parameters().data()[k] !=
             after->flat_parameters().data()[k];
  }
  return moved;
}

// head_lr_scale = 0 trains the features towards the fitted heads: every
// head parameter is the input's (no rescale, so nothing else rewrites them)
// while the feature network's weights move.
TEST_F(FinetuneRunTest, FrozenHeadsKeepTheirParametersWhileFeaturesTrain) {
  FinetuneOptions o = Options(dir_ + "/ft_frozen_heads");
  o.epochs = 2;
  o.head_lr_scale = 0;
  o.rescale_heads = false;
  FinetuneResult result;
  std::string error;
  ASSERT_TRUE(Finetune(o, &result, &error)) << error;
  ASSERT_TRUE(result.finished);
  EXPECT_EQ(CountDifferentParameters(o.heads, result.heads_path), 0);

  int64_t num_parameters = 0;
  EXPECT_GT(
      CountMovedFeatureParameters(o.model, result.model_path, &num_parameters),
      num_parameters / 2);

  // The same run training the heads too ends elsewhere.
  FinetuneOptions both = o;
  both.out_dir = dir_ + "/ft_heads_train";
  both.head_lr_scale = 1;
  FinetuneResult trained;
  ASSERT_TRUE(Finetune(both, &trained, &error)) << error;
  EXPECT_GT(CountDifferentParameters(o.heads, trained.heads_path), 0);
}

// Buffer values (BatchNorm running statistics) that differ between the
// heads of two heads files (CompareHeads).
int64_t CountDifferentBuffers(const std::string& path_a,
                              const std::string& path_b) {
  return CompareHeads(path_a, path_b).buffer_values;
}

// With a validation split, a run whose every epoch scores worse than its
// start keeps epoch 0: the input heads exactly as given, with the
// statistics they were fitted with (not ones recomputed over the
// fine-tuning images, nor rescaled), and the input feature weights.
TEST_F(FinetuneRunTest, KeepingEpochZeroWritesTheInputUnchanged) {
  FinetuneOptions o = Options(dir_ + "/ft_keep_zero");
  o.epochs = 1;
  o.val_split = "imagenet_train";
  // A rate that wrecks the heads in one epoch, so epoch 0 is the best.
  o.learning_rate = 0.5;
  FinetuneResult result;
  std::string error;
  ASSERT_TRUE(Finetune(o, &result, &error)) << error;
  ASSERT_TRUE(result.finished);
  ASSERT_EQ(result.epochs.size(), 1u);
  ASSERT_GT(result.epochs[0].val_mederr_deg, result.initial_val_mederr_deg);
  EXPECT_EQ(result.kept_epoch, 0);
  EXPECT_EQ(CountDifferentParameters(o.heads, result.heads_path), 0);
  EXPECT_EQ(CountDifferentBuffers(o.heads, result.heads_path), 0);
  EXPECT_EQ(CountMovedFeatureParameters(o.model, result.model_path), 0);
}

// Refreshed, the heads' statistics come from at most statistics_max_objects
// objects per head: a cap above the 24 objects of each class changes nothing; a
// cap of 2 gives other statistics (and, through the rescale, other weights).
TEST_F(FinetuneRunTest, StatisticsComeFromAtMostTheCappedObjects) {
  std::string error;
  auto run = [&](const std::string& name, int cap) {
    FinetuneOptions o = Options(dir_ + "/" + name);
    o.epochs = 1;
    o.refresh_head_statistics = true;
    o.statistics_max_objects = cap;
    FinetuneResult result;
    EXPECT_TRUE(Finetune(o, &result, &error)) << error;
    return result.heads_path;
  };
  const std::string all = run("ft_stats_all", 0);
  const std::string above = run("ft_stats_above", 1000);
  const std::string two = run("ft_stats_two", 2);
  EXPECT_EQ(CountDifferentBuffers(all, above), 0);
  EXPECT_EQ(CountDifferentParameters(all, above), 0);
  EXPECT_GT(CountDifferentBuffers(all, two), 0);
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
  EXPECT_EQ(test_util::RunPosereg(
                common + "--head_lr_scale=0 --feature_lr_scale=0", &output),
            1);
  EXPECT_THAT(output, HasSubstr("finetune: --head_lr_scale is 0 and so is "
                                "feature_lr_scale: nothing would train"));
}

// By default the heads keep the statistics they were fitted with, so an
// epoch scores the function its steps trained: at a vanishing rate the
// validation MedErr after the epoch is the one before it, even with a cap
// of 2 objects that, refreshed, gives statistics far from the fit's.
TEST_F(FinetuneRunTest, FixedHeadStatisticsLeaveTheFunctionToTheSteps) {
  std::string error;
  auto run = [&](const std::string& name, bool refresh) {
    FinetuneOptions o = Options(dir_ + "/" + name);
    o.epochs = 1;
    o.val_split = "imagenet_train";
    o.learning_rate = 1e-12;
    o.statistics_max_objects = 2;
    o.refresh_head_statistics = refresh;
    FinetuneResult result;
    EXPECT_TRUE(Finetune(o, &result, &error)) << error;
    EXPECT_EQ(result.epochs.size(), 1u);
    return result;
  };
  const FinetuneResult fixed = run("ft_fixed_statistics", false);
  const FinetuneResult refreshed = run("ft_refreshed_statistics", true);
  ASSERT_EQ(fixed.epochs.size(), 1u);
  ASSERT_EQ(refreshed.epochs.size(), 1u);
  EXPECT_NEAR(fixed.epochs[0].val_mederr_deg, fixed.initial_val_mederr_deg,
              1e-3);
  EXPECT_GT(std::abs(refreshed.epochs[0].val_mederr_deg -
                     refreshed.initial_val_mederr_deg),
            0.01);
}

// Statistics from the fit's own objects (statistics_split) reproduce the
// fitted ones while the steps see more objects: at a vanishing rate the
// validation MedErr after an epoch over imagenet_train + finetune_train is
// the one before it; statistics over all of those objects move it.
TEST_F(FinetuneRunTest, StatisticsFromTheFitsObjectsKeepTheFittedFunction) {
  // Heads whose statistics are those of every row of the cache (the
  // suite's heads hold some rows out for validation).
  const std::string heads = dir_ + "/heads_no_holdout.h5";
  ASSERT_EQ(RunPosereg("fit --cache=" + dir_ +
                       "/train.h5 --hidden=32,16 --stage1_iterations=20 "
                       "--stage2_iterations=20 --holdout_fraction=0 --out=" +
                       heads + " --quiet"),
            0);
  std::string error;
  auto run = [&](const std::string& name, const std::string& statistics) {
    FinetuneOptions o = Options(dir_ + "/" + name);
    o.heads = heads;
    o.split = "imagenet_train+finetune_train";
    o.statistics_split = statistics;
    o.statistics_max_objects = 0;
    o.epochs = 1;
    o.val_split = "imagenet_train";
    o.learning_rate = 1e-12;
    FinetuneResult result;
    EXPECT_TRUE(Finetune(o, &result, &error)) << error;
    EXPECT_EQ(result.epochs.size(), 1u);
    return result;
  };
  const FinetuneResult fits = run("ft_statistics_of_fit", "imagenet_train");
  const FinetuneResult all = run("ft_statistics_of_all", "");
  ASSERT_EQ(fits.epochs.size(), 1u);
  ASSERT_EQ(all.epochs.size(), 1u);
  EXPECT_NEAR(fits.epochs[0].val_mederr_deg, fits.initial_val_mederr_deg, 1e-3);
  EXPECT_GT(std::abs(all.epochs[0].val_mederr_deg - all.initial_val_mederr_deg),
            0.01);
}

// A statistics split must be part of the training split; the message says
// how many of its objects are not.
TEST_F(FinetuneRunTest, StatisticsSplitOutsideTheTrainingSplitIsRefused) {
  FinetuneOptions o = Options(dir_ + "/ft_statistics_outside");
  o.statistics_split = "imagenet_train+finetune_train";
  FinetuneResult result;
  std::string error;
  EXPECT_FALSE(Finetune(o, &result, &error));
  EXPECT_NE(error.find("statistics_split=imagenet_train+finetune_train: 24 "
                       "of its 72 objects are not in the training split"),
            std::string::npos)
      << error;
}

// With a validation split the best epoch, its weights and its per-object
// validation errors (for the one-standard-error comparison) are in the
// checkpoint: an interrupted run resumes to the same kept epoch and heads.
TEST_F(FinetuneRunTest, ValidatedRunResumesToTheSameKeptEpoch) {
  std::string error;
  FinetuneOptions o = Options(dir_ + "/ft_val_straight");
  o.epochs = 3;
  o.val_split = "imagenet_train";
  FinetuneResult straight;
  ASSERT_TRUE(Finetune(o, &straight, &error)) << error;
  ASSERT_TRUE(straight.finished);
  const FinetuneResult resumed =
      InterruptAndResume(o, dir_ + "/ft_val_resumed");
  ASSERT_TRUE(resumed.finished && resumed.resumed);
  EXPECT_EQ(resumed.kept_epoch, straight.kept_epoch);
  EXPECT_EQ(CountDifferentParameters(straight.heads_path, resumed.heads_path),
            0);
  EXPECT_EQ(CountDifferentBuffers(straight.heads_path, resumed.heads_path), 0);
}

}  // namespace
}  // namespace posereg::train
