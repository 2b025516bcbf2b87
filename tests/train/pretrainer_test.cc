// posereg pretrain: a tiny run learns, an interrupted and resumed run ends
// with the same weights as an uninterrupted one, bad settings give one clear
// error, and the shipped default feature network loads and classifies
// held-out renders (`posereg pretrain` itself:
// tests/apps/pretrain_cli_test.cc).
#include "src/train/pretrainer.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>

#include "network/model_file.h"
#include "src/util/atomic_file.h"
#include "src/util/progress.h"
#include "tests/fixtures/network_difference.h"
#include "tests/fixtures/scoped_temp_dir.h"
#include "tests/train/pretrain_test_architecture.h"

namespace posereg::train {
namespace {

class PretrainerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    util::Progress::SetEnabled(false);
    dir_ = temp_dir_.path();
    test_util::WriteTinyPretrainArchitecture(dir_, &arch_);
  }

  // Category target (12 classes), 32 x 32 crops of 48 x 48 renders.
  PretrainOptions Tiny(const std::string& name) const {
    PretrainOptions o;
    o.architecture = arch_;
    o.out = dir_ + "/" + name + ".h5";
    o.target = PretrainTarget::kCategory;
    o.cad_per_class = 2;
    o.render_size = 48;
    o.supersample = 1;
    o.batch_size = 32;
    o.images_per_epoch = 32 * 20;
    o.epochs = 2;
    o.val_images = 96;
    o.dropout = 0;
    o.optimizer = "adam";
    o.learning_rate = 3e-3;
    o.schedule = "constant";
    o.warmup_steps = 5;
    o.weight_decay = 0;
    o.log_every = 5;
    o.checkpoint_every = 7;
    o.show_progress = false;
    return o;
  }

  const test_util::ScopedTempDir temp_dir_{"pretrainer"};
  std::string dir_;
  std::string arch_;
};

// Every training image of the shipped schedule (20 epochs x 12800) and every
// held-out image has its own seed: no image repeats, and none is shared by
// the training and the held-out streams.
TEST(PretrainSeedTest, TrainingAndHeldOutImagesAreDistinct) {
  std::set<uint64_t> seeds;
  int64_t draws = 0;
  for (uint64_t epoch = 0; epoch < 20; ++epoch) {
    for (uint64_t i = 0; i < 12800; ++i, ++draws)
      seeds.insert(PretrainSeed({1, 1, epoch, i}));
  }
  for (uint64_t i = 0; i < 1920; ++i, ++draws)
    seeds.insert(PretrainSeed({1, 2, i}));
  EXPECT_EQ(static_cast<int64_t>(seeds.size()), draws);
  EXPECT_NE(PretrainSeed({1, 2}), PretrainSeed({2, 1}));
  EXPECT_NE(PretrainSeed({0}), PretrainSeed({0, 0}));
}

TEST_F(PretrainerTest, TinyRunLowersTheLoss) {
  PretrainOptions o = Tiny("learn");
  o.epochs = 4;
  PretrainResult result;
  std::string error;
  ASSERT_TRUE(Pretrain(o, &result, &error)) << error;
  ASSERT_TRUE(result.finished);
  EXPECT_EQ(result.num_classes, 12);
  EXPECT_EQ(result.steps, 80);
  ASSERT_EQ(result.epochs.size(), 4u);
  ASSERT_EQ(result.step_log.size(), 16u);
  // Softmax over 12 classes starts at ln 12 = 2.48 (small classifier init).
  const double first = result.step_log.front().loss;
  const double last = result.step_log.back().loss;
  EXPECT_NEAR(first, std::log(12.0), 0.15);
  EXPECT_LT(last, first - 0.3) << "first window " << first << ", last " << last;
  EXPECT_LT(result.epochs[3].train_loss, result.epochs[0].train_loss - 0.2);
  // Held-out: better than the uniform prediction and than chance.
  EXPECT_LT(result.epochs[3].val_loss, std::log(12.0) - 0.2);
  EXPECT_GT(result.epochs[3].val_accuracy, 2.0 / 12);
  // Outputs: model with preprocessing, logs; the checkpoint is removed.
  network::ModelMetadata metadata;
  auto net = network::LoadModel(o.out, &error, &metadata);
  ASSERT_NE(net, nullptr) << error;
  EXPECT_EQ(net->output_shape(), (network::Shape{12}));
  ASSERT_TRUE(metadata.has_preprocessing);
  EXPECT_EQ(metadata.preprocessing.input_height, 32);
  EXPECT_EQ(metadata.preprocessing.channel_order, "BGR");
  ASSERT_EQ(metadata.preprocessing.mean.size(), 3u);
  EXPECT_EQ(metadata.preprocessing.mean, result.mean);
  EXPECT_DOUBLE_EQ(metadata.preprocessing.scale, result.scale);
  EXPECT_TRUE(util::FileExists(o.out + ".log.csv"));
  EXPECT_TRUE(util::FileExists(o.out + ".steps.csv"));
  EXPECT_FALSE(util::FileExists(o.out + ".ckpt.h5"));
  // The saved model reproduces the run's last held-out figures.
  PretrainEvaluation eval;
  ASSERT_TRUE(EvaluatePretrainedNetwork(o, metadata.preprocessing, o.val_images,
                                        o.seed, net.get(), &eval, &error))
      << error;
  EXPECT_NEAR(eval.accuracy, result.epochs[3].val_accuracy, 1e-12);
  EXPECT_NEAR(eval.loss, result.epochs[3].val_loss, 1e-5);
}

// The factorised viewpoint target trains through the same loop: the loss
// starts at the uniform prediction's and falls, and the classifier has the
// category and per-category angle outputs.
TEST_F(PretrainerTest, ViewpointTargetLearns) {
  PretrainOptions o = Tiny("viewpoint");
  o.target = PretrainTarget::kViewpoint;
  o.view_bins = 4;
  o.elevation_bins = 2;
  o.theta_bins = 2;
  o.epochs = 6;
  PretrainResult result;
  std::string error;
  ASSERT_TRUE(Pretrain(o, &result, &error)) << error;
  ASSERT_TRUE(result.finished);
  EXPECT_EQ(result.num_classes, 12 + 12 * 8);
  const double first = result.step_log.front().loss;
  const double last = result.step_log.back().loss;
  EXPECT_NEAR(first, PretrainUniformLoss(o), 0.2);
  EXPECT_LT(last, first - 0.3) << "first window " << first << ", last " << last;
  EXPECT_LT(result.epochs.back().val_loss, PretrainUniformLoss(o) - 0.2);
  std::printf(
      "viewpoint: loss %.3f -> %.3f, held-out azimuth acc %.3f, category "
      "%.3f\n",
      first, last, result.epochs.back().val_accuracy,
      result.epochs.back().val_category_accuracy);
  network::ModelMetadata metadata;
  auto net = network::LoadModel(o.out, &error, &metadata);
  ASSERT_NE(net, nullptr) << error;
  EXPECT_EQ(net->output_shape(), (network::Shape{12 + 12 * 8}));
  EXPECT_NE(metadata.source.find("viewpoint (108 outputs, category softmax"),
            std::string::npos)
      << metadata.source;
}

TEST_F(PretrainerTest, ResumeReproducesAnUninterruptedRun) {
  PretrainOptions whole = Tiny("whole");
  whole.images_per_epoch = 32 * 4;
  whole.epochs = 2;
  whole.log_every = 1;
  whole.checkpoint_every = 100;
  whole.optimizer = "sgd";  // momentum state must be restored too
  whole.dropout = 0.5;      // dropout masks must be reproduced too
  whole.learning_rate = 0.02;
  whole.weight_decay = 5e-4;
  PretrainResult uninterrupted;
  std::string error;
  ASSERT_TRUE(Pretrain(whole, &uninterrupted, &error)) << error;
  ASSERT_TRUE(uninterrupted.finished);

  // The same run in three pieces: 3 steps (mid-epoch), 3 more (across the
  // epoch boundary), then the rest.
  PretrainOptions pieces = whole;
  pieces.out = dir_ + "/pieces.h5";
  pieces.max_steps = 3;
  PretrainResult part;
  ASSERT_TRUE(Pretrain(pieces, &part, &error)) << error;
  EXPECT_FALSE(part.finished);
  EXPECT_EQ(part.steps, 3);
  EXPECT_TRUE(util::FileExists(pieces.out + ".ckpt.h5"));
  EXPECT_FALSE(util::FileExists(pieces.out));
  ASSERT_TRUE(Pretrain(pieces, &part, &error)) << error;
  EXPECT_TRUE(part.resumed);
  EXPECT_FALSE(part.finished);
  EXPECT_EQ(part.steps, 6);
  pieces.max_steps = 0;
  PretrainResult resumed;
  ASSERT_TRUE(Pretrain(pieces, &resumed, &error)) << error;
  ASSERT_TRUE(resumed.finished);
  EXPECT_TRUE(resumed.resumed);

  auto a = network::LoadModel(whole.out, &error);
  ASSERT_NE(a, nullptr) << error;
  auto b = network::LoadModel(pieces.out, &error);
  ASSERT_NE(b, nullptr) << error;
  const test_util::NetworkDifference d = test_util::CompareNetworks(*a, *b);
  ASSERT_TRUE(d.same_shape);
  EXPECT_EQ(d.parameters, 0) << "of " << a->num_parameters() << " parameters";
  // The history is the same too.
  ASSERT_EQ(resumed.epochs.size(), uninterrupted.epochs.size());
  for (size_t e = 0; e < resumed.epochs.size(); ++e) {
    EXPECT_EQ(resumed.epochs[e].train_loss, uninterrupted.epochs[e].train_loss);
    EXPECT_EQ(resumed.epochs[e].val_loss, uninterrupted.epochs[e].val_loss);
    EXPECT_EQ(resumed.epochs[e].val_accuracy,
              uninterrupted.epochs[e].val_accuracy);
  }
  ASSERT_EQ(resumed.step_log.size(), uninterrupted.step_log.size());
  for (size_t s = 0; s < resumed.step_log.size(); ++s)
    EXPECT_EQ(resumed.step_log[s].loss, uninterrupted.step_log[s].loss);
}

TEST_F(PretrainerTest, CheckpointOfOtherSettingsIsRefused) {
  PretrainOptions o = Tiny("other");
  o.learning_rate = 2e-3;
  o.max_steps = 2;
  PretrainResult result;
  std::string error;
  ASSERT_TRUE(Pretrain(o, &result, &error)) << error;
  ASSERT_TRUE(util::FileExists(o.out + ".ckpt.h5"));
  o.learning_rate = 1e-3;
  EXPECT_FALSE(Pretrain(o, &result, &error));
  EXPECT_NE(error.find("other.h5.ckpt.h5"), std::string::npos) << error;
  EXPECT_NE(error.find("learning_rate = 0.002 there, 0.001 now"),
            std::string::npos)
      << error;
  // A file that is not a checkpoint.
  o.learning_rate = 2e-3;
  ASSERT_TRUE(util::WriteFileAtomically(o.out + ".ckpt.h5", "junk", &error));
  EXPECT_FALSE(Pretrain(o, &result, &error));
  EXPECT_NE(error.find("other.h5.ckpt.h5"), std::string::npos) << error;
}

TEST_F(PretrainerTest, OptionsAreChecked) {
  struct Case {
    void (*change)(PretrainOptions*);
    const char* expected;
  };
  const Case cases[] = {
      {[](PretrainOptions* o) { o->epochs = 0; }, "epochs must be >= 1, got 0"},
      {[](PretrainOptions* o) { o->images_per_epoch = 100; },
       "images_per_epoch must be a positive multiple of batch_size (32), got "
       "100"},
      {[](PretrainOptions* o) { o->batch_size = 0; }, "batch_size"},
      {[](PretrainOptions* o) { o->learning_rate = -1; }, "learning_rate"},
      {[](PretrainOptions* o) { o->learning_rate = NAN; }, "learning_rate"},
      {[](PretrainOptions* o) { o->optimizer = "rmsprop"; },
       "optimizer must be sgd or adam, got 'rmsprop'"},
      {[](PretrainOptions* o) { o->schedule = "cosine"; }, "schedule"},
      {[](PretrainOptions* o) { o->flip_probability = 1.5; },
       "flip_probability"},
      {[](PretrainOptions* o) { o->cad_per_class = 0; }, "cad_per_class"},
      {[](PretrainOptions* o) { o->render_size = 8; }, "render_size"},
      {[](PretrainOptions* o) { o->val_images = 5; }, "val_images"},
      {[](PretrainOptions* o) { o->momentum = 1; }, "momentum"},
      {[](PretrainOptions* o) { o->dropout = 1; }, "dropout"},
      {[](PretrainOptions* o) { o->context_padding = -0.1; },
       "context_padding"},
      {[](PretrainOptions* o) { o->out.clear(); }, "out"},
  };
  for (const Case& c : cases) {
    PretrainOptions o = Tiny("checked");
    c.change(&o);
    std::string error = o.Check().Message();
    EXPECT_NE(error.find(c.expected), std::string::npos)
        << "got '" << error << "', expected '" << c.expected << "'";
    PretrainResult result;
    EXPECT_FALSE(Pretrain(o, &result, &error));
  }
  PretrainOptions ok = Tiny("checked");
  EXPECT_TRUE(ok.Check().ok()) << ok.Check().Message();
  std::string error;

  // An architecture without a classifier at the end.
  std::string text = test_util::kTinyPretrainArchitecture;
  const size_t fc8 = text.find(",\n    {\"name\": \"fc8\"");
  ASSERT_NE(fc8, std::string::npos);
  text = text.substr(0, fc8) + "\n  ]\n}";
  const std::string bad_arch = dir_ + "/no_classifier.json";
  ASSERT_TRUE(util::WriteFileAtomically(bad_arch, text, &error));
  ok.architecture = bad_arch;
  network::ArchitectureSpec spec;
  EXPECT_FALSE(PretrainArchitecture(ok, &spec, &error));
  EXPECT_NE(error.find("no_classifier.json: the last layer must be an "
                       "inner_product"),
            std::string::npos)
      << error;
  ok.architecture = dir_ + "/missing.json";
  EXPECT_FALSE(PretrainArchitecture(ok, &spec, &error));
  EXPECT_NE(error.find("missing.json"), std::string::npos) << error;
}

// The shipped default feature network (data/models/README.md): it loads,
// cut after fc6 it gives 1024 finite features, it carries the preprocessing
// it was trained with, and it classifies fresh renders (a seed stream that
// training never drew) far above chance.
TEST(ShippedModelTest, LoadsAndClassifiesHeldOutRenders) {
  const std::string path =
      std::string(POSEREG_SOURCE_DIR) + "/data/models/vggm_small.h5";
  ASSERT_TRUE(util::FileExists(path)) << path;
  std::string error;
  network::ModelMetadata metadata;
  auto features = network::LoadModel(path, "fc6", &error, &metadata);
  ASSERT_NE(features, nullptr) << error;
  EXPECT_EQ(features->output_shape(), (network::Shape{1024}));
  EXPECT_EQ(features->input_shape(), (network::Shape{3, 96, 96}));
  ASSERT_TRUE(metadata.has_preprocessing);
  const network::Preprocessing& pre = metadata.preprocessing;
  EXPECT_EQ(pre.input_height, 96);
  EXPECT_EQ(pre.input_width, 96);
  EXPECT_EQ(pre.channel_order, "BGR");
  ASSERT_EQ(pre.mean.size(), 3u);
  EXPECT_TRUE(pre.Check(3, &error)) << error;
  EXPECT_NE(metadata.source.find("context_padding 0.1"), std::string::npos)
      << metadata.source;
  const int64_t bytes = std::ifstream(path, std::ios::ate).tellg();
  EXPECT_LE(bytes, 20 << 20);  // the limit
  network::Tensor images(network::Shape{2, 3, 96, 96});
  for (int64_t i = 0; i < images.size(); ++i)
    images[i] = static_cast<float>(std::sin(0.37 * i));
  features->SetTraining(false);
  const network::Tensor& fc6 = features->Forward(images);
  ASSERT_EQ(fc6.shape(), (network::Shape{2, 1024}));
  for (int64_t i = 0; i < fc6.size(); ++i) ASSERT_TRUE(std::isfinite(fc6[i]));

  // The shipped run's data settings: the defaults, over the photo packages'
  // backgrounds (procedural clutter where they are not installed).
  PretrainOptions shipped;
  shipped.backgrounds_dir = "auto";
  shipped.architecture = "unused";
  shipped.out = "unused";
  auto classifier = network::LoadModel(path, &error);
  ASSERT_NE(classifier, nullptr) << error;
  EXPECT_EQ(classifier->output_shape(),
            (network::Shape{PretrainNumClasses(shipped)}));
  EXPECT_NE(metadata.source.find(std::string("posereg pretrain: ") +
                                 PretrainTargetName(shipped.target)),
            std::string::npos)
      << metadata.source;
  PretrainEvaluation eval;
  ASSERT_TRUE(EvaluatePretrainedNetwork(shipped, pre, 240, /*seed=*/777,
                                        classifier.get(), &eval, &error))
      << error;
  // Viewpoint target: chance is 1/24 = 0.042 for the azimuth bin (held-out
  // accuracy at the end of training: data/models/README.md) and 1/12 =
  // 0.083 for the category.
  std::printf(
      "shipped model on %d fresh renders: loss %.4f, azimuth bin %.4f, "
      "category %.4f\n",
      eval.images, eval.loss, eval.accuracy, eval.category_accuracy);
  EXPECT_GT(eval.accuracy, 0.15) << "loss " << eval.loss;
  EXPECT_GT(eval.category_accuracy, 0.7);
}

}  // namespace
}  // namespace posereg::train
