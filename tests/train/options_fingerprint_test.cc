// The resumable jobs of src/train fingerprint their options' ToJson()
// (src/util/options_fingerprint.h): a setting that changes the result
// changes the fingerprint, a listed non-result field does not, and every
// non-result field named is one of ToJson()'s.
#include "src/util/options_fingerprint.h"

#include <gtest/gtest.h>

#include <functional>
#include <string>
#include <vector>

#include "src/train/finetuner.h"
#include "src/train/head_fitter.h"
#include "src/train/pretrainer.h"

namespace posereg::train {
namespace {

template <typename Options>
void ExpectFingerprintChanges(
    const std::vector<std::pair<std::string, std::function<void(Options*)>>>&
        changes) {
  const Options base;
  for (const auto& [name, change] : changes) {
    Options changed = base;
    change(&changed);
    EXPECT_NE(util::ResultFingerprint(changed), util::ResultFingerprint(base))
        << name;
    EXPECT_NE(util::FirstDifference(util::ResultFingerprint(base),
                                    util::ResultFingerprint(changed))
                  .find(name),
              std::string::npos)
        << name;
  }
}

template <typename Options>
void ExpectFingerprintUnchanged(const std::function<void(Options*)>& change) {
  const Options base;
  Options changed = base;
  change(&changed);
  EXPECT_NE(changed.ToJson(), base.ToJson()) << "the change changed nothing";
  EXPECT_EQ(util::ResultFingerprint(changed), util::ResultFingerprint(base));
}

// A new option: ToJson() of a struct with one more field.
template <typename Options>
struct WithFakeOption : Options {
  int fake_option = 1;
  nlohmann::json ToJson() const {
    nlohmann::json j = Options::ToJson();
    j["fake_option"] = fake_option;
    return j;
  }
};

template <typename Options>
void ExpectFakeOptionCounts() {
  WithFakeOption<Options> a, b;
  b.fake_option = 2;
  EXPECT_EQ(util::FirstDifference(util::ResultFingerprint(a),
                                  util::ResultFingerprint(b)),
            "fake_option = 1 there, 2 now");
}

TEST(FitOptionsFingerprintTest, ResultSettingsChangeIt) {
  ExpectFingerprintChanges<FitOptions>({
      {"learning_rate", [](FitOptions* o) { o->learning_rate *= 1.0000001; }},
      {"hidden", [](FitOptions* o) { o->hidden = {64}; }},
      {"stage2_loss",
       [](FitOptions* o) {
         o->stage2_loss.kind = cost_functions::HeadLoss::Kind::kMse;
       }},
      {"log_every", [](FitOptions* o) { o->log_every = 2; }},
      {"lbfgs_rank", [](FitOptions* o) { o->lbfgs_rank = 5; }},
  });
  ExpectFakeOptionCounts<FitOptions>();
}

TEST(FitOptionsFingerprintTest, NonResultFieldsDoNotChangeIt) {
  ExpectFingerprintUnchanged<FitOptions>([](FitOptions* o) {
    o->log_csv = "other.csv";
    o->checkpoint_dir = "other.ckpt";
    o->interrupt_after_checkpoints = 3;
    o->max_wall_seconds = 10;
  });
}

TEST(FinetuneOptionsFingerprintTest, ResultSettingsChangeIt) {
  ExpectFingerprintChanges<FinetuneOptions>({
      {"weight_decay", [](FinetuneOptions* o) { o->weight_decay = 0; }},
      {"class_ids", [](FinetuneOptions* o) { o->class_ids = {2}; }},
      {"keep_best", [](FinetuneOptions* o) { o->keep_best = false; }},
      {"head_lr_scale", [](FinetuneOptions* o) { o->head_lr_scale = 0; }},
      {"statistics_max_objects",
       [](FinetuneOptions* o) { o->statistics_max_objects = 5; }},
  });
  ExpectFakeOptionCounts<FinetuneOptions>();
}

TEST(FinetuneOptionsFingerprintTest, NonResultFieldsDoNotChangeIt) {
  ExpectFingerprintUnchanged<FinetuneOptions>([](FinetuneOptions* o) {
    o->out_dir = "elsewhere";
    o->max_epochs_this_run = 1;
    o->show_progress = false;
  });
}

TEST(PretrainOptionsFingerprintTest, ResultSettingsChangeIt) {
  ExpectFingerprintChanges<PretrainOptions>({
      {"dropout", [](PretrainOptions* o) { o->dropout = 0.5; }},
      {"target",
       [](PretrainOptions* o) { o->target = PretrainTarget::kCategory; }},
      {"view_bins", [](PretrainOptions* o) { o->view_bins = 4; }},
  });
  ExpectFakeOptionCounts<PretrainOptions>();
}

TEST(PretrainOptionsFingerprintTest, NonResultFieldsDoNotChangeIt) {
  ExpectFingerprintUnchanged<PretrainOptions>([](PretrainOptions* o) {
    o->out = "m.h5";
    o->ResolvePaths();
    o->render_threads = 2;
    o->log_every = 5;
    o->checkpoint_every = 7;
    o->max_steps = 3;
    o->show_progress = false;
  });
}

}  // namespace
}  // namespace posereg::train
