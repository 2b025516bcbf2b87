// `posereg compare` end to end on a small synthetic cache: every solver
// variant runs, the CSVs, the table and the PNG are written, every curve
// ends below its start, and the same seed gives the same curves.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>

#include "src/features/synthetic_cache.h"
#include "src/train/solver_comparison.h"
#include "src/util/atomic_file.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::apps {
namespace {

using ::testing::HasSubstr;

int RunCommand(const std::string& args, std::string* output) {
  return test_util::RunPosereg(args, output, 600);
}

const char* const kVariants[] = {"ceres_lbfgs", "ceres_lm",  "adam",
                                 "sgd",         "ceres_ncg", "ceres_bfgs"};

class CompareCliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    temp_dir_ = new test_util::ScopedTempDir("compare_cli");
    dir_ = temp_dir_->path();
    features::SyntheticCacheOptions o;
    o.class_names = {"car", "chair"};
    o.feature_dim = 24;
    o.hidden_dim = 12;
    o.samples_per_class = 200;
    o.sample_seed = 21;
    features::WriteFeatureCache(dir_ + "/train.h5",
                                features::MakeSyntheticCache(o));
    o.samples_per_class = 60;
    o.sample_seed = 22;
    features::WriteFeatureCache(dir_ + "/val.h5",
                                features::MakeSyntheticCache(o));
  }
  static std::string Args(const std::string& out) {
    return "compare --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
           "/val.h5 --hidden=16,8 --seed=3 --out=" + out +
           " --fit_args=\"--stage1_epochs=3 --stage2_epochs=6 --batch_size=32 "
           "--learning_rate=3e-3 --stage1_iterations=20 --stage2_iterations=60 "
           "--lm_rounds=1 "
           "--lm_lbfgs_iterations=30 --lbfgs_segment=30\"";
  }
  static void TearDownTestSuite() {
    delete temp_dir_;  // removes the directory
    temp_dir_ = nullptr;
  }
  static test_util::ScopedTempDir* temp_dir_;
  static std::string dir_;
};
test_util::ScopedTempDir* CompareCliTest::temp_dir_ = nullptr;
std::string CompareCliTest::dir_;

TEST_F(CompareCliTest, RunsEverySolverWritesOutputsAndIsDeterministic) {
  std::string out;
  const std::string first = dir_ + "/first", second = dir_ + "/second";
  ASSERT_EQ(RunCommand(Args(first), &out), 0) << out;
  EXPECT_THAT(out, HasSubstr("| solver | final MedErr"));
  for (const char* file :
       {"comparison.md", "comparison.csv", "iterations.csv", "curves.png"}) {
    EXPECT_TRUE(util::FileExists(first + "/" + file)) << file;
  }
  const cv::Mat png = cv::imread(first + "/curves.png");
  EXPECT_FALSE(png.empty());
  std::string table;
  ASSERT_TRUE(util::ReadFile(first + "/comparison.csv", &table));
  for (const char* v : kVariants) {
    EXPECT_THAT(table, HasSubstr(std::string("\n") + v + ",ok,")) << table;
  }
  std::string raw;
  ASSERT_TRUE(util::ReadFile(first + "/iterations.csv", &raw));
  EXPECT_THAT(raw, HasSubstr("variant,class,solver,stage,iteration"));

  // Every curve ends below its starting error.
  std::map<std::string, train::Curve> curves;
  for (const char* v : kVariants) {
    const auto records = train::ReadFitLog(first + "/" + v + "/log.csv");
    curves[v] = train::MeanValidationCurve(records);
    ASSERT_GE(curves[v].mederr_deg.size(), 3u) << v;
    std::printf("%-12s start %.2f deg -> end %.2f deg over %.2f s\n", v,
                curves[v].mederr_deg.front(), curves[v].mederr_deg.back(),
                curves[v].seconds.back());
    EXPECT_LT(curves[v].mederr_deg.back(), curves[v].mederr_deg.front()) << v;
  }

  // The same seed gives the same curves: the same validation MedErr at every
  // logged iteration (wall times differ, of course).
  ASSERT_EQ(RunCommand(Args(second), &out), 0) << out;
  double worst = 0;
  for (const char* v : kVariants) {
    const auto a = train::ReadFitLog(first + "/" + v + "/log.csv");
    const auto b = train::ReadFitLog(second + "/" + v + "/log.csv");
    ASSERT_EQ(a.size(), b.size()) << v;
    for (size_t i = 0; i < a.size(); ++i) {
      ASSERT_EQ(a[i].class_name, b[i].class_name);
      ASSERT_EQ(a[i].iteration, b[i].iteration) << v;
      worst =
          std::max(worst, std::abs(a[i].val_mederr_deg - b[i].val_mederr_deg));
      worst = std::max(worst, std::abs(a[i].train_cost - b[i].train_cost) /
                                  std::max(1e-12, std::abs(a[i].train_cost)));
    }
  }
  std::printf("largest difference between two runs with the same seed: %.3g\n",
              worst);
  RecordProperty("max_run_to_run_difference", std::to_string(worst));
  EXPECT_LE(worst, 1e-6);
}

TEST_F(CompareCliTest, BadFlagsAreOneClearError) {
  std::string out;
  EXPECT_EQ(
      RunCommand("compare --cache=" + dir_ + "/train.h5 --out=" + dir_ + "/x",
                 &out),
      1);
  EXPECT_THAT(out, HasSubstr("--val_cache is required"));
  EXPECT_EQ(
      RunCommand("compare --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                     "/val.h5 --solvers=adam,newton --out=" + dir_ + "/x",
                 &out),
      1);
  EXPECT_THAT(out, HasSubstr("unknown variant 'newton'"));
  EXPECT_EQ(
      RunCommand("compare --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                     "/val.h5 --fit_args=--solver=adam --out=" + dir_ + "/x",
                 &out),
      1);
  EXPECT_THAT(out, HasSubstr("may not set --solver="));
  // --fit_args are checked as fit's flags before any fit runs; a quoted
  // value may hold spaces.
  EXPECT_EQ(
      RunCommand("compare --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                     "/val.h5 --fit_args='--stage2_epochs=2 "
                     "--no_such_fit_flag=1' --out=" +
                     dir_ + "/x",
                 &out),
      1);
  EXPECT_THAT(out, HasSubstr("--fit_args: unknown flag --no_such_fit_flag"));
  EXPECT_EQ(
      RunCommand("compare --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                     "/val.h5 --fit_args=\"--schedule='a b\" "
                     "--out=" +
                     dir_ + "/x",
                 &out),
      1);
  EXPECT_THAT(out, HasSubstr("--fit_args: "));
  EXPECT_THAT(out, HasSubstr("unclosed '"));
  // Dense BFGS is skipped on a head above the limit, and the run still
  // succeeds.
  EXPECT_EQ(
      RunCommand("compare --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                     "/val.h5 --solvers=ceres_bfgs,ceres_lbfgs "
                     "--max_bfgs_parameters=100 "
                     "--hidden=8 --fit_args=--stage2_iterations=5 --out=" +
                     dir_ + "/skip",
                 &out),
      0)
      << out;
  EXPECT_THAT(out, HasSubstr("ceres_bfgs: skipped: the head has"));
  // A solver that refuses the head type is reported as skipped with fit's
  // reason, and the others run.
  EXPECT_EQ(
      RunCommand("compare --cache=" + dir_ + "/train.h5 --val_cache=" + dir_ +
                     "/val.h5 --solvers=ceres_lm,ceres_lbfgs "
                     "--representation=matrix_fisher --hidden=8 "
                     "--fit_args=--stage2_iterations=5 --out=" +
                     dir_ + "/refused",
                 &out),
      0)
      << out;
  EXPECT_THAT(out, HasSubstr("skipped: "));
  EXPECT_THAT(out, HasSubstr("ceres_lm needs a Log residual"));
}

}  // namespace
}  // namespace posereg::apps
