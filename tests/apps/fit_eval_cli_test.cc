// End-to-end CLI test of `posereg fit` and `posereg eval --heads` on a
// synthetic feature cache (features = random nonlinear embedding of the
// rotation plus noise).
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "src/features/synthetic_cache.h"
#include "src/so3/distance.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::apps {
namespace {

using ::testing::HasSubstr;

int RunCommand(const std::string& args, std::string* output) {
  return test_util::RunPosereg(args, output);
}

class FitEvalCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = temp_dir_.path();
    features::SyntheticCacheOptions o;
    o.class_names = {"car", "chair"};
    o.feature_dim = 32;
    o.hidden_dim = 16;
    o.samples_per_class = 300;
    o.sample_seed = 5;
    features::WriteFeatureCache(dir_ + "/train.h5",
                                features::MakeSyntheticCache(o));
    o.samples_per_class = 100;
    o.sample_seed = 6;
    features::WriteFeatureCache(dir_ + "/test.h5",
                                features::MakeSyntheticCache(o));
  }
  const test_util::ScopedTempDir temp_dir_{"fit_eval_cli"};
  std::string dir_;
};

TEST_F(FitEvalCliTest, FitThenEvalHeadsReportsLowErrorAndWritesTables) {
  std::string out;
  ASSERT_EQ(RunCommand("fit --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                           "/test.h5 --hidden=64,32 --solver=ceres_lbfgs "
                           "--stage1_iterations=50 "
                           "--stage2_iterations=150 --out=" +
                           dir_ + "/heads.h5",
                       &out),
            0)
      << out;
  EXPECT_TRUE(util::FileExists(dir_ + "/heads.h5"));
  EXPECT_TRUE(util::FileExists(dir_ + "/heads.h5.log.csv"));
  EXPECT_TRUE(util::FileExists(dir_ + "/heads.h5.ckpt/head_car.h5"));
  ASSERT_EQ(RunCommand("eval --heads=" + dir_ + "/heads.h5 --cache=" + dir_ +
                           "/test.h5 --out=" + dir_ + "/eval",
                       &out),
            0)
      << out;
  std::ifstream json_file(dir_ + "/eval/results.json");
  ASSERT_TRUE(json_file.good());
  std::stringstream json_text;
  json_text << json_file.rdbuf();
  EXPECT_THAT(json_text.str(), HasSubstr("car"));
  // Random rotations have a median error near 126 degrees; the heads must be
  // far better. Also the eval result must agree with the library's own
  // prediction on the same heads.
  train::HeadSet heads = train::LoadHeads(dir_ + "/heads.h5");
  // The heads file records the fit's settings (attribute options: the
  // result-changing fields of FitOptions::ToJson()), not where its log went.
  ASSERT_TRUE(heads.options.is_object()) << heads.options.dump();
  EXPECT_EQ(heads.options.value("stage2_iterations", -1), 150);
  EXPECT_EQ(heads.options.value("solver", ""), "ceres_lbfgs");
  EXPECT_EQ(heads.options.value("hidden", std::vector<int>()),
            std::vector<int>({64, 32}));
  EXPECT_FALSE(heads.options.contains("log_csv"));
  const features::FeatureCache test =
      features::ReadFeatureCache(dir_ + "/test.h5");
  for (int32_t c = 0; c < 2; ++c) {
    const train::ClassData data = train::GatherClass(test, c);
    const auto predicted =
        train::PredictRotations(heads.heads[c].get(), heads.representation,
                                data.data.features, data.data.num_samples);
    std::vector<double> errors;
    for (size_t i = 0; i < predicted.size(); ++i) {
      errors.push_back(so3::RadToDeg(
          so3::GeodesicDistance(predicted[i], data.rotations[i])));
    }
    std::sort(errors.begin(), errors.end());
    const double median = 0.5 * (errors[49] + errors[50]);
    EXPECT_LT(median, 10.0) << test.metadata.class_names[c];
    char expected[32];
    std::snprintf(expected, sizeof(expected), "%.1f", median);
    EXPECT_THAT(out, HasSubstr(expected))
        << "the eval table should show " << expected;
  }
  // Resuming: a second fit with the same settings (the validation cache
  // too: it chooses the kept iterate) reuses the checkpoints.
  ASSERT_EQ(
      RunCommand("fit --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                     "/test.h5 --hidden=64,32 --solver=ceres_lbfgs "
                     "--stage1_iterations=50 --stage2_iterations=150 --out=" +
                     dir_ + "/heads.h5",
                 &out),
      0);
  EXPECT_THAT(out, HasSubstr("finished head found"));
}

TEST_F(FitEvalCliTest, BadInputGivesOneClearError) {
  std::string out;
  EXPECT_NE(
      RunCommand("fit --cache=" + dir_ + "/missing.h5 --out=" + dir_ + "/h.h5",
                 &out),
      0);
  EXPECT_THAT(out, HasSubstr("missing.h5"));
  EXPECT_NE(RunCommand("fit --cache=" + dir_ +
                           "/train.h5 --solver=newton --out=" + dir_ + "/h.h5",
                       &out),
            0);
  EXPECT_THAT(out, HasSubstr("--solver"));
  EXPECT_NE(RunCommand("fit --cache=" + dir_ +
                           "/train.h5 --hidden=64,x --out=" + dir_ + "/h.h5",
                       &out),
            0);
  EXPECT_THAT(out, HasSubstr("--hidden"));
  // The library's check names its field (line_search_direction); fit names
  // the flag that sets it.
  EXPECT_EQ(RunCommand("fit --cache=" + dir_ +
                           "/train.h5 --batch_size=1 "
                           "--out=" +
                           dir_ + "/h.h5",
                       &out),
            1);
  EXPECT_THAT(out,
              HasSubstr("fit: --batch_size must be at least 2 (BatchNorm), "
                        "got 1"));
  EXPECT_EQ(RunCommand("fit --cache=" + dir_ +
                           "/train.h5 --line_search=nope "
                           "--out=" +
                           dir_ + "/h.h5",
                       &out),
            1);
  EXPECT_THAT(out, HasSubstr("fit: --line_search: unknown direction 'nope'"));
  // A validation cache with another feature dimension.
  features::SyntheticCacheOptions o;
  o.class_names = {"car", "chair"};
  o.feature_dim = 16;
  o.samples_per_class = 10;
  features::WriteFeatureCache(dir_ + "/other.h5",
                              features::MakeSyntheticCache(o));
  EXPECT_NE(RunCommand("fit --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                           "/other.h5 --hidden=8 --stage1_iterations=1 "
                           "--stage2_iterations=1 --out=" +
                           dir_ + "/h.h5",
                       &out),
            0);
  EXPECT_THAT(out, HasSubstr("feature dimension"));
  // A class name that is not a PASCAL3D+ category cannot be evaluated.
  o.class_names = {"car", "spaceship"};
  o.feature_dim = 32;
  features::WriteFeatureCache(dir_ + "/alien.h5",
                              features::MakeSyntheticCache(o));
  EXPECT_NE(RunCommand("eval --heads=" + dir_ + "/nothing.h5 --cache=" + dir_ +
                           "/alien.h5 --out=" + dir_ + "/e",
                       &out),
            0);
  EXPECT_THAT(out, HasSubstr("spaceship"));
}

// Heads and caches that do not fit together: a test cache with a class the
// heads file has no head for, another feature dimension, a training cache
// whose class list is empty of samples. Each is one clear error, exit 1.
TEST_F(FitEvalCliTest, HeadsAndCachesThatDoNotMatchAreRefused) {
  std::string out;
  ASSERT_EQ(RunCommand("fit --cache=" + dir_ +
                           "/train.h5 --hidden=8 --stage1_iterations=2 "
                           "--stage2_iterations=2 --out=" +
                           dir_ + "/small.h5",
                       &out),
            0)
      << out;
  features::SyntheticCacheOptions o;
  o.feature_dim = 32;
  o.hidden_dim = 16;
  o.samples_per_class = 5;
  o.class_names = {"car", "bus"};
  features::WriteFeatureCache(dir_ + "/bus.h5",
                              features::MakeSyntheticCache(o));
  EXPECT_EQ(RunCommand("eval --heads=" + dir_ + "/small.h5 --cache=" + dir_ +
                           "/bus.h5 --out=" + dir_ + "/e1",
                       &out),
            1);
  EXPECT_THAT(out, HasSubstr("no head for class 'bus'"));
  o.class_names = {"car", "chair"};
  o.feature_dim = 24;
  features::WriteFeatureCache(dir_ + "/dim24.h5",
                              features::MakeSyntheticCache(o));
  EXPECT_EQ(RunCommand("eval --heads=" + dir_ + "/small.h5 --cache=" + dir_ +
                           "/dim24.h5 --out=" + dir_ + "/e2",
                       &out),
            1);
  EXPECT_THAT(out, HasSubstr("heads take 32-dimensional features"));
  EXPECT_THAT(out, HasSubstr("has 24"));
  o.samples_per_class = 0;
  features::WriteFeatureCache(dir_ + "/empty.h5",
                              features::MakeSyntheticCache(o));
  EXPECT_EQ(RunCommand("fit --cache=" + dir_ +
                           "/empty.h5 --hidden=8 --out=" + dir_ + "/e.h5",
                       &out),
            1);
  EXPECT_THAT(out, HasSubstr("no class has training samples"));
  EXPECT_FALSE(util::FileExists(dir_ + "/e.h5"));
}

// --tta=flip on a cache with mirror pairs: each un-flipped sample's
// prediction is fused with its mirror image's, mapped back through
// R(-az, el, -theta). The synthetic features of the mirrored sample are an
// independent noisy embedding, so fusing averages two estimates: the error
// must not grow (it would explode if the mirror's prediction were not mapped
// back). Without --tta=flip the mirror images are not counted as test
// objects of their own: both evaluations score the 160 direct samples. A
// cache without pairs is refused with a clear message.
TEST_F(FitEvalCliTest, EvalTtaFlipFusesMirrorPairs) {
  features::SyntheticCacheOptions o;
  o.class_names = {"car", "chair"};
  o.feature_dim = 32;
  o.hidden_dim = 16;
  o.samples_per_class = 200;
  o.sample_seed = 15;
  o.noise_sigma = 0.05;
  o.mirror_pairs = true;
  features::WriteFeatureCache(dir_ + "/train_flip.h5",
                              features::MakeSyntheticCache(o));
  o.samples_per_class = 80;
  o.sample_seed = 16;
  features::WriteFeatureCache(dir_ + "/test_flip.h5",
                              features::MakeSyntheticCache(o));
  std::string out;
  ASSERT_EQ(
      RunCommand("fit --cache=" + dir_ +
                     "/train_flip.h5 --hidden=64,32 "
                     "--stage1_iterations=50 --stage2_iterations=100 --out=" +
                     dir_ + "/heads_flip.h5",
                 &out),
      0)
      << out;
  auto run_json = [&](const std::string& subdir) {
    std::ifstream json_file(dir_ + "/" + subdir + "/results.json");
    return nlohmann::json::parse(json_file)["runs"][0];
  };
  auto mean_mederr = [&](const std::string& subdir) {
    return run_json(subdir)["mean_med_err_deg"].get<double>();
  };
  ASSERT_EQ(RunCommand("eval --heads=" + dir_ + "/heads_flip.h5 --cache=" +
                           dir_ + "/test_flip.h5 --out=" + dir_ + "/eval_plain",
                       &out),
            0)
      << out;
  EXPECT_THAT(out, HasSubstr("its 160 mirror images are not evaluated"));
  EXPECT_EQ(run_json("eval_plain")["num_samples"].get<int>(), 160);
  ASSERT_EQ(RunCommand("eval --tta=flip --heads=" + dir_ +
                           "/heads_flip.h5 --cache=" + dir_ +
                           "/test_flip.h5 --out=" + dir_ + "/eval_tta",
                       &out),
            0)
      << out;
  EXPECT_THAT(out, HasSubstr("tta=flip: 160 samples fused"));
  EXPECT_EQ(run_json("eval_tta")["num_samples"].get<int>(), 160);
  const double plain = mean_mederr("eval_plain");
  const double tta = mean_mederr("eval_tta");
  std::printf("mean MedErr: plain %.3f deg, tta=flip %.3f deg\n", plain, tta);
  EXPECT_LT(tta, 30.0);
  EXPECT_LE(tta, plain * 1.05);

  EXPECT_EQ(RunCommand("eval --tta=flip --heads=" + dir_ +
                           "/heads_flip.h5 --cache=" + dir_ +
                           "/test.h5 --out=" + dir_ + "/eval_none",
                       &out),
            1);
  EXPECT_THAT(out, HasSubstr("has no mirror pairs"));
  EXPECT_EQ(RunCommand("eval --tta=mirror --heads=" + dir_ +
                           "/heads_flip.h5 --cache=" + dir_ +
                           "/test.h5 --out=" + dir_ + "/eval_none",
                       &out),
            1);
  EXPECT_THAT(out, HasSubstr("--tta: unknown value 'mirror'"));
}

}  // namespace
}  // namespace posereg::apps
