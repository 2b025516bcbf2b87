// `posereg eval --predictions=... --ground_truth=... --out=...` run as a
// process: good input writes the four outputs, bad input exits non-zero with
// one line naming the problem and writes nothing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace {

using testing::HasSubstr;

struct Result {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

Result RunPosereg(const std::string& arguments) {
  Result result;
  result.exit_code =
      posereg::test_util::RunPosereg("eval " + arguments, &result.output);
  return result;
}

const char kGt[] =
    "sample_id,class,azimuth,elevation,theta\n"
    "a1,aeroplane,10,5,0\n"
    "a2,aeroplane,100,-5,3\n"
    "c1,car,200,10,-2\n";

class EvalCliTest : public testing::Test {
 protected:
  void SetUp() override {
    dir_ = temp_dir_.path();
    gt_ = Write("gt.csv", kGt);
  }

  std::string Write(const std::string& name, const std::string& contents) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path) << contents;
    return path;
  }

  std::string Out() const { return (dir_ / "out").string(); }

  // Runs with a bad prediction file and checks the failure contract.
  std::string ExpectFailure(const std::string& prediction_csv) {
    const std::string pred = Write("bad_pred.csv", prediction_csv);
    const Result r = RunPosereg("--predictions=" + pred +
                                " --ground_truth=" + gt_ + " --out=" + Out());
    EXPECT_NE(r.exit_code, 0) << r.output;
    EXPECT_THAT(r.output, testing::StartsWith("posereg: "));
    // One line.
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1)
        << r.output;
    EXPECT_FALSE(std::filesystem::exists(dir_ / "out" / "results.md"));
    return r.output;
  }

  const posereg::test_util::ScopedTempDir temp_dir_{"posereg_eval_cli_test"};
  std::filesystem::path dir_;
  std::string gt_;
};

TEST_F(EvalCliTest, GoodInputWritesTheFourOutputs) {
  const std::string p1 = Write("run_one.csv",
                               "sample_id,class,azimuth,elevation,theta\n"
                               "c1,car,230,10,-2\n"
                               "a1,aeroplane,20,5,0\n"
                               "a2,aeroplane,100,-5,3\n");
  // Matrix form: identity is az 0, el 90, theta 0; every error is large but
  // finite. Rotations by Rz(90 deg) for one sample.
  const std::string p2 =
      Write("run_two.csv",
            "sample_id,class,r11,r12,r13,r21,r22,r23,r31,r32,r33\n"
            "a1,aeroplane,1,0,0,0,1,0,0,0,1\n"
            "a2,aeroplane,0,-1,0,1,0,0,0,0,1\n"
            "c1,car,1,0,0,0,1,0,0,0,1\n");
  const Result r = RunPosereg("--predictions=" + p1 + "," + p2 +
                              " --ground_truth=" + gt_ + " --out=" + Out());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* name :
       {"results.md", "results.csv", "results.json", "medErr.png"}) {
    EXPECT_TRUE(std::filesystem::exists(dir_ / "out" / name)) << name;
  }
  // Default names are the file stems; aeroplane errors 10, 0 -> MedErr 5.0;
  // car error 30 -> Acc 1.00; mean over the 2 categories present, marked *.
  EXPECT_THAT(r.output, HasSubstr("| run_one | 5.0 | - |"));
  EXPECT_THAT(r.output, HasSubstr("| run_two |"));
  EXPECT_THAT(r.output, HasSubstr("| 17.5* |"));
  EXPECT_THAT(r.output, HasSubstr("| run_one | 1.00 | - |"));
  std::ifstream json_in(dir_ / "out" / "results.json");
  const nlohmann::json j = nlohmann::json::parse(json_in);
  ASSERT_EQ(j["runs"].size(), 2u);
  EXPECT_EQ(j["runs"][0]["name"], "run_one");
  EXPECT_NEAR(j["runs"][0]["per_category"]["car"]["med_err_deg"].get<double>(),
              30.0, 1e-9);
  const cv::Mat png =
      cv::imread((dir_ / "out" / "medErr.png").string(), cv::IMREAD_COLOR);
  EXPECT_FALSE(png.empty());
  // No temporary files left behind.
  for (const auto& entry : std::filesystem::directory_iterator(dir_ / "out")) {
    EXPECT_THAT(entry.path().string(), testing::Not(HasSubstr(".tmp")));
  }
}

TEST_F(EvalCliTest, NamesFlagNamesTheRows) {
  const std::string p = Write("p.csv", kGt);
  const Result r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt_ +
                              " --names=perfect --out=" + Out());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("| perfect | 0.0 | - |"));
}

TEST_F(EvalCliTest, GroundTruthSampleWithoutPrediction) {
  const std::string out = ExpectFailure(
      "sample_id,class,azimuth,elevation,theta\n"
      "a1,aeroplane,10,5,0\n"
      "c1,car,200,10,-2\n");
  EXPECT_THAT(out, HasSubstr(gt_ + ":3: field 'sample_id': ground-truth "
                                   "sample 'a2' has no prediction"));
}

TEST_F(EvalCliTest, PredictionForUnknownSample) {
  const std::string out = ExpectFailure(
      "sample_id,class,azimuth,elevation,theta\n"
      "a1,aeroplane,10,5,0\n"
      "a2,aeroplane,10,5,0\n"
      "c1,car,200,10,-2\n"
      "x9,car,200,10,-2\n");
  EXPECT_THAT(out, HasSubstr("bad_pred.csv:5: field 'sample_id': prediction "
                             "for sample 'x9' which is not in the ground"));
}

TEST_F(EvalCliTest, DuplicateSample) {
  const std::string out = ExpectFailure(
      "sample_id,class,azimuth,elevation,theta\n"
      "a1,aeroplane,10,5,0\n"
      "a2,aeroplane,10,5,0\n"
      "a1,aeroplane,10,5,0\n"
      "c1,car,200,10,-2\n");
  EXPECT_THAT(out, HasSubstr("bad_pred.csv:4: field 'sample_id': duplicate "
                             "sample 'a1'"));
}

TEST_F(EvalCliTest, ClassMismatch) {
  const std::string out = ExpectFailure(
      "sample_id,class,azimuth,elevation,theta\n"
      "a1,aeroplane,10,5,0\n"
      "a2,aeroplane,10,5,0\n"
      "c1,bus,200,10,-2\n");
  EXPECT_THAT(out, HasSubstr("bad_pred.csv:4: field 'class': sample 'c1'"));
}

TEST_F(EvalCliTest, NonFiniteNumber) {
  const std::string out = ExpectFailure(
      "sample_id,class,azimuth,elevation,theta\n"
      "a1,aeroplane,10,5,0\n"
      "a2,aeroplane,10,-inf,0\n"
      "c1,car,200,10,-2\n");
  EXPECT_THAT(out, HasSubstr("bad_pred.csv:3: field 'elevation': value '-inf' "
                             "is not finite"));
}

TEST_F(EvalCliTest, NonRotationMatrix) {
  const std::string out = ExpectFailure(
      "sample_id,class,r11,r12,r13,r21,r22,r23,r31,r32,r33\n"
      "a1,aeroplane,1,0,0,0,1,0,0,0,1\n"
      "a2,aeroplane,1,0,0,0,1,0,0,0,-1\n"
      "c1,car,1,0,0,0,1,0,0,0,1\n");
  EXPECT_THAT(out, HasSubstr("bad_pred.csv:3: field 'r11..r33': not a "
                             "rotation matrix"));
}

TEST_F(EvalCliTest, UnknownClassName) {
  const std::string out = ExpectFailure(
      "sample_id,class,azimuth,elevation,theta\n"
      "a1,aeroplane,10,5,0\n"
      "a2,airplane,10,5,0\n"
      "c1,car,200,10,-2\n");
  EXPECT_THAT(out, HasSubstr("bad_pred.csv:3: field 'class': unknown class "
                             "'airplane'"));
}

TEST_F(EvalCliTest, BadGroundTruthFile) {
  const std::string bad_gt = Write(
      "bad_gt.csv", "sample_id,class,azimuth,elevation,theta\na1,car,1,2\n");
  const std::string p = Write("p.csv", kGt);
  const Result r = RunPosereg("--predictions=" + p +
                              " --ground_truth=" + bad_gt + " --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("bad_gt.csv:2: expected 5"));
}

TEST_F(EvalCliTest, FlagErrors) {
  const std::string p = Write("p.csv", kGt);
  Result r = RunPosereg("--ground_truth=" + gt_ + " --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--predictions is required"));

  r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt_);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--out is required"));

  r = RunPosereg("--predictions=" + p + "," + p + " --ground_truth=" + gt_ +
                 " --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("appears twice"));

  r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt_ +
                 " --names=a,b --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("has 2 names for 1 prediction files"));

  r = RunPosereg("--predictions=" + (dir_ / "missing.csv").string() +
                 " --ground_truth=" + gt_ + " --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("missing.csv: cannot open the file"));
  EXPECT_FALSE(std::filesystem::exists(dir_ / "out"));
}

}  // namespace
