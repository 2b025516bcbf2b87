// `posereg stats` on the command line: the flags in --help, one-line errors,
// and the tables and JSON of the hand-made dataset of
// tests/data/stats_test_dataset.h (the library's own tests are in
// tests/data/viewpoint_stats_test.cc).
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "src/so3/rotation.h"
#include "tests/data/mat_test_util.h"
#include "tests/data/stats_test_dataset.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::data {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using namespace ::posereg::data::testing;  // NOLINT

constexpr double kDeg = so3::kPi / 180;

struct RunResult {
  int exit_code;
  std::string out;
  std::string err;
};

RunResult RunPosereg(const std::string& args) {
  const test_util::ScopedTempDir dir("cli_out");
  const std::string command = std::string(POSEREG_BIN) + " " + args + " >" +
                              dir.File("out") + " 2>" + dir.File("err");
  const int status = std::system(command.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1,
          ReadBytes(dir.File("out")), ReadBytes(dir.File("err"))};
}

TEST(StatsCommandTest, HelpListsTheFlags) {
  const RunResult r = RunPosereg("stats --help");
  EXPECT_EQ(r.exit_code, 0);
  for (const char* flag :
       {"--dataset", "--train_split", "--test_split", "--epsilon", "--out_json",
        "--count_splits", "--train_filter", "--test_filter"}) {
    EXPECT_THAT(r.out, HasSubstr(flag)) << flag;
  }
}

TEST(StatsCommandTest, BadDatasetDirIsOneLineError) {
  const RunResult r = RunPosereg("stats --dataset=/nonexistent/posereg_data");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_EQ(r.err,
            "posereg: dataset directory '/nonexistent/posereg_data' does not "
            "exist\n");
  EXPECT_EQ(r.out, "");
  const RunResult missing = RunPosereg("stats");
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_THAT(missing.err, HasSubstr("--dataset is required"));
  const RunResult bad_filter =
      RunPosereg("stats --dataset=/tmp --train_filter=nope");
  EXPECT_NE(bad_filter.exit_code, 0);
  EXPECT_THAT(bad_filter.err, HasSubstr("--train_filter='nope'"));
}

TEST(StatsCommandTest, PrintsTablesAndWritesJson) {
  const test_util::ScopedTempDir dir("stats");
  const std::string& root = dir.path();
  WriteStatsDataset(root);
  const std::string json_path = root + "/stats.json";
  const RunResult r =
      RunPosereg("stats --dataset=" + root +
                 " --train_split=pascal_train --out_json=" + json_path);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("Table 3"));
  EXPECT_THAT(r.out, HasSubstr("| car | 4 | 2 | 0.7025 | 0.7500 |"));
  const nlohmann::json json = nlohmann::json::parse(ReadBytes(json_path));
  EXPECT_NEAR(json["table4"][0]["categories"]["car"]["cost1"].get<double>(),
              (10 + 40 + 110 + 1) / 4.0 * kDeg, 1e-9);

  const RunResult unknown =
      RunPosereg("stats --dataset=" + root + " --train_split=rendered_train");
  EXPECT_NE(unknown.exit_code, 0);
  EXPECT_THAT(unknown.err, HasSubstr("unknown split 'rendered_train'"));
}

TEST(StatsCommandTest, EmptyTrainingSplitIsSaidNotPrintedAsInf) {
  const test_util::ScopedTempDir dir("stats");
  const std::string& root = dir.path();
  WriteStatsDataset(root);
  WriteText(root + "/Image_sets/pascal_occluded.txt", "v5\n");  // occluded
  const RunResult r =
      RunPosereg("stats --dataset=" + root + " --train_split=pascal_occluded");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_THAT(r.out, HasSubstr("| car | 4 | 0 | no training pose | 1.0000 |"));
  EXPECT_THAT(r.out, HasSubstr("training split 'pascal_occluded' has no "
                               "objects after the training rules"));
  EXPECT_THAT(r.out, Not(HasSubstr("| inf |")));
}

}  // namespace
}  // namespace posereg::data
