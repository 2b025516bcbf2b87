// `posereg eval --predictions=... --ground_truth=... --out=...` run as a
// process: good input writes the five outputs, bad input exits non-zero with
// one line naming the problem and writes nothing; third-party layouts
// (quoted fields, extra columns, the PASCAL3D+ pose list, radians) and
// per_sample.csv in both modes. The detection mode (`--detections
// --dataset --split`) on a hand-made dataset whose every number is worked
// out below, and its bad input.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "src/data/dataset.h"
#include "src/data/pascal3d_types.h"
#include "src/features/feature_cache.h"
#include "src/features/synthetic_cache.h"
#include "src/util/csv.h"
#include "tests/apps/detection_test_dataset.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"
#include "tests/fixtures/shared_pascal3d.h"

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

// The rows of a CSV file, header first (util::SplitCsvRecord per line:
// per_sample.csv holds no line breaks inside fields).
std::vector<std::vector<std::string>> ReadCsvRows(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::vector<std::string>> rows;
  std::string line, error;
  while (std::getline(in, line)) {
    std::vector<std::string> fields;
    EXPECT_TRUE(posereg::util::SplitCsvRecord(line, &fields, &error)) << error;
    rows.push_back(fields);
  }
  return rows;
}

nlohmann::json ReadJson(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

double MedianOf(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : (v[n / 2 - 1] + v[n / 2]) / 2;
}

// Checks per_sample.csv in `out` against results.json: its columns, one row
// per run and ground-truth sample, and per run and class the median of its
// error_deg equal to the MedErr of results.json. Returns the rows by
// (run, sample_id).
std::map<std::pair<std::string, std::string>, std::vector<std::string>>
CheckPerSampleAgainstJson(const std::string& out, size_t samples_per_run) {
  const std::vector<std::vector<std::string>> rows =
      ReadCsvRows(out + "/per_sample.csv");
  const std::vector<std::string> header = {"run",
                                           "sample_id",
                                           "class",
                                           "error_deg",
                                           "pred_azimuth_deg",
                                           "pred_elevation_deg",
                                           "pred_theta_deg",
                                           "true_azimuth_deg",
                                           "true_elevation_deg",
                                           "true_theta_deg"};
  EXPECT_FALSE(rows.empty());
  if (rows.empty()) return {};
  EXPECT_EQ(rows[0], header);
  const nlohmann::json json = ReadJson(out + "/results.json");
  EXPECT_EQ(rows.size(), 1 + json["runs"].size() * samples_per_run);
  std::map<std::pair<std::string, std::string>, std::vector<double>> errors;
  std::map<std::pair<std::string, std::string>, std::vector<std::string>> by_id;
  for (size_t i = 1; i < rows.size(); ++i) {
    EXPECT_EQ(rows[i].size(), header.size());
    errors[{rows[i][0], rows[i][2]}].push_back(std::stod(rows[i][3]));
    EXPECT_TRUE(
        by_id.emplace(std::make_pair(rows[i][0], rows[i][1]), rows[i]).second)
        << rows[i][0] << " " << rows[i][1];
  }
  for (const nlohmann::json& run : json["runs"]) {
    const std::string name = run["name"];
    EXPECT_EQ(run["num_samples"].get<size_t>(), samples_per_run);
    int categories = 0;
    for (const auto& [cls, metrics] : run["per_category"].items()) {
      if (metrics.is_null()) continue;
      ++categories;
      const auto it = errors.find({name, cls});
      if (it == errors.end()) {
        ADD_FAILURE() << "no per-sample rows for " << name << " " << cls;
        continue;
      }
      EXPECT_EQ(it->second.size(), metrics["count"].get<size_t>());
      EXPECT_NEAR(MedianOf(it->second), metrics["med_err_deg"].get<double>(),
                  1e-8)
          << name << " " << cls;
    }
    EXPECT_GT(categories, 0);
  }
  return by_id;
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

TEST_F(EvalCliTest, GoodInputWritesTheFiveOutputs) {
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
  for (const char* name : {"results.md", "results.csv", "results.json",
                           "medErr.png", "per_sample.csv"}) {
    EXPECT_TRUE(std::filesystem::exists(dir_ / "out" / name)) << name;
  }
  EXPECT_THAT(r.output,
              HasSubstr("Wrote " + Out() +
                        "/{results.md,results.csv,results.json,medErr.png,"
                        "per_sample.csv}"));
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

// per_sample.csv holds every run's error of every ground-truth sample; its
// medians are results.json's MedErr, and its angles the inputs'.
TEST_F(EvalCliTest, PerSampleCsvReproducesTheMedErr) {
  const std::string p1 = Write("run_one.csv",
                               "sample_id,class,azimuth,elevation,theta\n"
                               "c1,car,230,10,-2\n"
                               "a1,aeroplane,20,5,0\n"
                               "a2,aeroplane,100,-5,3\n");
  const std::string p2 = Write("run_two.csv",
                               "sample_id,class,azimuth,elevation,theta\n"
                               "c1,car,200,30,-2\n"
                               "a1,aeroplane,50,5,0\n"
                               "a2,aeroplane,101,-5,8\n");
  const Result r = RunPosereg("--predictions=" + p1 + "," + p2 +
                              " --ground_truth=" + gt_ + " --out=" + Out());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto rows = CheckPerSampleAgainstJson(Out(), 3);
  ASSERT_EQ(rows.size(), 6u);
  const std::vector<std::string>& c1 = rows.at({"run_one", "c1"});
  EXPECT_EQ(c1[2], "car");
  EXPECT_NEAR(std::stod(c1[3]), 30.0, 1e-9);
  EXPECT_NEAR(std::stod(c1[4]), 230.0, 1e-6);  // predicted azimuth
  EXPECT_NEAR(std::stod(c1[5]), 10.0, 1e-6);
  EXPECT_NEAR(std::stod(c1[6]), -2.0, 1e-6);
  EXPECT_NEAR(std::stod(c1[7]), 200.0, 1e-6);  // true azimuth
  EXPECT_NEAR(std::stod(rows.at({"run_two", "a1"})[3]), 40.0, 1e-9);
  EXPECT_NEAR(std::stod(rows.at({"run_two", "c1"})[5]), 30.0, 1e-6);
}

TEST_F(EvalCliTest, HeadsModeWritesPerSampleCsv) {
  const std::string dir = dir_.string();
  posereg::features::SyntheticCacheOptions o;
  o.class_names = {"car", "chair"};
  o.feature_dim = 16;
  o.hidden_dim = 8;
  o.samples_per_class = 40;
  o.sample_seed = 5;
  posereg::features::WriteFeatureCache(
      dir + "/train.h5", posereg::features::MakeSyntheticCache(o));
  o.samples_per_class = 15;
  o.sample_seed = 6;
  posereg::features::WriteFeatureCache(
      dir + "/test.h5", posereg::features::MakeSyntheticCache(o));
  std::string output;
  ASSERT_EQ(posereg::test_util::RunPosereg(
                "fit --cache=" + dir +
                    "/train.h5 --hidden=8 --stage1_iterations=2 "
                    "--stage2_iterations=2 --out=" +
                    dir + "/heads.h5",
                &output),
            0)
      << output;
  const Result r = RunPosereg("--heads=" + dir + "/heads.h5 --cache=" + dir +
                              "/test.h5 --out=" + Out());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("medErr.png,per_sample.csv}"));
  const auto rows = CheckPerSampleAgainstJson(Out(), 30);
  EXPECT_EQ(rows.size(), 30u);
  // --units and --id_columns are about CSVs.
  const Result refused =
      RunPosereg("--heads=" + dir + "/heads.h5 --cache=" + dir +
                 "/test.h5 --units=degrees --out=" + Out());
  EXPECT_NE(refused.exit_code, 0);
  EXPECT_THAT(refused.output,
              HasSubstr("--units and --id_columns apply to --predictions"));
}

// RFC 4180 quoting, a pandas index column and a score column: read, and one
// note lists what was ignored.
TEST_F(EvalCliTest, QuotedFieldsAndExtraColumnsPrintOneNote) {
  const std::string p = Write("pandas.csv",
                              ",\"sample_id\",\"class\",azimuth,elevation,"
                              "theta,score\n"
                              "0,\"c1\",car,230,10,-2,0.5\n"
                              "1,a1,\"aeroplane\",20,5,0,\"0,7\"\n"
                              "2,a2,aeroplane,100,-5,3,\"multi\nline\"\n");
  const Result r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt_ +
                              " --out=" + Out());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string note = p + ": ignoring columns (unnamed column 1), score\n";
  EXPECT_THAT(r.output, HasSubstr(note));
  EXPECT_EQ(r.output.find(note), r.output.rfind(note)) << r.output;
  EXPECT_THAT(r.output, HasSubstr("| pandas | 5.0 | - |"));
  // An unterminated quote is one error line naming where it opened.
  std::filesystem::remove_all(dir_ / "out");
  const std::string out = ExpectFailure(
      "sample_id,class,azimuth,elevation,theta\n"
      "a1,aeroplane,10,5,0\n"
      "a2,\"aeroplane,10,5,0\n"
      "c1,car,200,10,-2\n");
  EXPECT_THAT(out, HasSubstr("bad_pred.csv:3: field 'class': the double "
                             "quote opening this field is never closed"));
}

TEST_F(EvalCliTest, UnitsFlag) {
  const double kDeg = 3.14159265358979323846 / 180;
  auto radians_csv = [&](const std::string& name, double a1, double c1) {
    std::ostringstream csv;
    csv.precision(17);
    csv << "sample_id,class,azimuth,elevation,theta\n"
        << "a1,aeroplane," << a1 * kDeg << "," << 5 * kDeg << ",0\n"
        << "a2,aeroplane," << 100 * kDeg << "," << -5 * kDeg << "," << 3 * kDeg
        << "\n"
        << "c1,car," << c1 * kDeg << "," << 10 * kDeg << "," << -2 * kDeg
        << "\n";
    return Write(name, csv.str());
  };
  const std::string gt = radians_csv("gt_rad.csv", 10, 200);
  const std::string p = radians_csv("p_rad.csv", 20, 230);
  // Without --units: refused, naming the flag.
  Result r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt +
                        " --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_THAT(r.output, HasSubstr("gt_rad.csv:1: field "
                                  "'azimuth,elevation,theta': every angle"));
  EXPECT_THAT(r.output, HasSubstr("--units=radians"));
  EXPECT_FALSE(std::filesystem::exists(dir_ / "out" / "results.md"));
  // With it: the table of the degree files (aeroplane 10, 0 -> 5.0).
  r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt +
                 " --units=radians --out=" + Out());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("| p_rad | 5.0 | - |"));
  // A column that states degrees contradicts --units=radians.
  const std::string deg = Write("deg.csv",
                                "sample_id,class,azimuth_deg,elevation_deg,"
                                "theta_deg\na1,aeroplane,10,5,0\n");
  r = RunPosereg("--predictions=" + deg + " --ground_truth=" + gt +
                 " --units=radians --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output,
              HasSubstr("deg.csv:1: field 'azimuth_deg': --units=radians was "
                        "given but the column name says degrees"));
  r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt +
                 " --units=grads --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("unknown value 'grads' (degrees, radians)"));
}

TEST_F(EvalCliTest, IdColumnsFlagErrors) {
  const std::string p = Write("p.csv", kGt);
  Result r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt_ +
                        " --id_columns=a,,b --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--id_columns='a,,b': empty column name"));
  r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt_ +
                 " --id_columns=a,a --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("column 'a' appears twice"));
  // Files without the id columns keep their sample_id column.
  r = RunPosereg("--predictions=" + p + " --ground_truth=" + gt_ +
                 " --id_columns=voc_image_id,object_index --out=" + Out());
  EXPECT_EQ(r.exit_code, 0) << r.output;
}

// The PASCAL3D+ pose list as third-party predictions, with --id_columns,
// against the project's ground truth of the V&K test set (the sample ids and
// rotations data::ListSamples gives, as a cache holds them): every error 0.
TEST_F(EvalCliTest, SharedPoseListAgainstTheProjectsGroundTruth) {
  const std::string poses =
      posereg::test_fixtures::SharedPascal3dFile("voc12val_easy_poses.csv");
  const std::string records =
      posereg::test_fixtures::SharedPascal3dFile("voc12val_records.mat");
  if (!std::filesystem::exists(poses) || !std::filesystem::exists(records)) {
    GTEST_SKIP() << "real PASCAL3D+ data not found at " << poses << " and "
                 << records << " (set POSEREG_SHARED_DIR)";
  }
  posereg::data::Dataset dataset;
  std::string error;
  ASSERT_TRUE(posereg::data::LoadDataset(
      posereg::test_fixtures::SharedPascal3dDir(), {}, &dataset, &error))
      << error;
  const std::vector<posereg::data::ObjectSample> samples =
      posereg::data::ListSamples(dataset, posereg::data::VkTestFilter());
  ASSERT_EQ(samples.size(), 2108u);
  std::ostringstream gt;
  gt.precision(17);
  gt << "sample_id,class,r11,r12,r13,r21,r22,r23,r31,r32,r33\n";
  for (const posereg::data::ObjectSample& s : samples) {
    gt << s.sample_id << "," << posereg::data::Pascal3dClasses()[s.class_id];
    for (int k = 0; k < 9; ++k) gt << "," << s.rotation(k / 3, k % 3);
    gt << "\n";
  }
  const std::string gt_path = Write("project_gt.csv", gt.str());
  Result r = RunPosereg("--predictions=" + poses +
                        " --ground_truth=" + gt_path + " --out=" + Out());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.output, HasSubstr("--id_columns=voc_image_id,object_index"));
  r = RunPosereg("--predictions=" + poses + " --ground_truth=" + gt_path +
                 " --id_columns=voc_image_id,object_index --out=" + Out());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, testing::Not(HasSubstr("ignoring columns")));
  const nlohmann::json run = ReadJson(Out() + "/results.json")["runs"][0];
  EXPECT_EQ(run["num_samples"].get<int>(), 2108);
  EXPECT_TRUE(run["all_categories_present"].get<bool>());
  EXPECT_LT(run["mean_med_err_deg"].get<double>(), 1e-6);
  const auto rows = CheckPerSampleAgainstJson(Out(), 2108);
  EXPECT_EQ(rows.count({"voc12val_easy_poses", "2008_000021_1"}), 1u);
}

// ------------------------------------------------------------ detections

// The dataset (annotation files only; images are 400 x 300), split
// pascal_val = v1, v2, v3 and pascal_train = t1:
//   car_pascal/v1    A car [1 1 100 100] az 10; B car [201 1 300 100]
//                    difficult; a chair (other class: not a car object)
//   chair_pascal/v1  F chair [101 101 150 150] az 45 (and the cars, which
//                    are not chair objects)
//   car_pascal/v2    C car [1 1 100 100] az 200 el 10
//   chair_pascal/v2  G chair [1 1 50 50] az 90
//   car_pascal/v3    E car [50 50 149 149] without viewpoint
//   car_pascal/t1    a car (not in the split)
// The detections (file order; e = t = 0 unless given):
//   d1 v1 car  .9  = A, az 20         TP, error 10
//   d2 v1 car  .8  = B                FP (difficult objects are removed)
//   d3 v2 car  .7  [11 1 110 100] az 250 el 10: IoU 9000/11000 with C, TP,
//                  error 50 (equal e and t: R_C^T R = Rz(200 - 250))
//   d4 v2 car  .6  = C, az 200 el 10  FP (C taken), but C's largest IoU
//   d5 v3 car  .95 = E                TP, never a correct view
//   d6 v3 car  .5  elsewhere          FP
//   d7 v1 chair .4 = F, az 45 theta 40: TP, error 40 (in-plane only)
//   d8 v1 bus  .3                     no bus ground truth: not evaluated
// Car, N_gt 3, score order d5 d1 d2 d3 d4 d6: TP 1 2 2 3 3 3,
//   rec 1/3 2/3 2/3 1 1 1, prec 1 1 2/3 3/4 3/5 1/2; envelope at the recall
//   steps: 1, 1, 3/4 -> AP = (1 + 1 + 3/4) / 3 = 11/12.
//   Correct view where only d1 is right (AVP4, AVP8, AVP24: 20 and 10 in one
//   bin; d3's 250 and 200 never; ARP: 10 < 30, 50 not): views 0 1 1 1 1 1,
//   acc 0 1/2 1/3 1/4 1/5 1/6, envelope at the steps 1/2, 1/2, 1/4 ->
//   (1/2 + 1/2 + 1/4) / 3 = 5/12. AVP16 (width 22.5): 10 in bin 0, 20 in
//   bin 1 -> no correct view, 0.
//   MedErr: A -> d1 (IoU 1; d2 IoU 0) 10; C -> d4 (IoU 1 > d3's .82) 0;
//   median 5; no box without detection.
// Chair, N_gt 2: d7 only, rec 1/2 prec 1: AP = every AVP = 1/2, ARP 0;
//   MedErr: F -> d7 40; G has no chair detection: no det. 1.
// Means over car and chair: AP 17/24, AVP4 = AVP8 = AVP24 11/24, AVP16 1/4,
//   ARP 5/24, MedErr 22.5.
class EvalDetectionsCliTest : public testing::Test {
 protected:
  void SetUp() override {
    using posereg::test_util::DetectionObject;
    using posereg::test_util::WriteDetectionRecord;
    dataset_ = (dir_.path() + "/ds");
    const auto a = DetectionObject("car", {1, 1, 100, 100}, 10);
    const auto b = DetectionObject("car", {201, 1, 300, 100}, 100, 0, 0,
                                   /*difficult=*/true);
    const auto f = DetectionObject("chair", {101, 101, 150, 150}, 45);
    auto without_view = [](posereg::data::Object o) {
      o.viewpoint.reset();
      return o;
    };
    WriteDetectionRecord(dataset_, "car", "v1", {a, b, without_view(f)});
    WriteDetectionRecord(dataset_, "chair", "v1",
                         {without_view(a), without_view(b), f});
    WriteDetectionRecord(dataset_, "car", "v2",
                         {DetectionObject("car", {1, 1, 100, 100}, 200, 10)});
    WriteDetectionRecord(dataset_, "chair", "v2",
                         {DetectionObject("chair", {1, 1, 50, 50}, 90)});
    WriteDetectionRecord(
        dataset_, "car", "v3",
        {DetectionObject("car", {50, 50, 149, 149}, 0, 0, 0, false,
                         /*has_viewpoint=*/false)});
    WriteDetectionRecord(dataset_, "car", "t1",
                         {DetectionObject("car", {1, 1, 100, 100}, 0)});
    posereg::test_util::WriteDetectionSplit(dataset_, "val",
                                            {"v1", "v2", "v3"});
    posereg::test_util::WriteDetectionSplit(dataset_, "train", {"t1"});
  }

  std::string Write(const std::string& name, const std::string& contents) {
    const std::string path = dir_.path() + "/" + name;
    std::ofstream(path) << contents;
    return path;
  }

  std::string Out() const { return dir_.path() + "/out"; }
  std::string Common() const {
    return " --dataset=" + dataset_ + " --split=pascal_val --out=" + Out();
  }

  static constexpr const char* kHeader =
      "image,class,score,x1,y1,x2,y2,azimuth,elevation,theta\n";
  static constexpr const char* kDetections =
      "Images/car_pascal/v1.jpg,car,0.9,1,1,100,100,20,0,0\n"
      "Images/car_pascal/v1.jpg,car,0.8,201,1,300,100,100,0,0\n"
      "v2.jpg,car,0.7,11,1,110,100,250,10,0\n"
      "v2.jpg,car,0.6,1,1,100,100,200,10,0\n"
      "v3,car,0.95,50,50,149,149,0,0,0\n"
      "v3,car,0.5,300,250,350,290,0,0,0\n"
      "Images/chair_pascal/v1.jpg,chair,0.4,101,101,150,150,45,0,40\n"
      "v1,bus,0.3,1,1,10,10,0,0,0\n";

  // Runs with a bad setup and checks the failure contract; returns the line.
  std::string ExpectFailure(const std::string& arguments) {
    const Result r = RunPosereg(arguments);
    EXPECT_EQ(r.exit_code, 1) << r.output;
    EXPECT_THAT(r.output, testing::StartsWith("posereg: eval: "));
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1)
        << r.output;
    EXPECT_FALSE(std::filesystem::exists(Out())) << arguments;
    return r.output;
  }

  const posereg::test_util::ScopedTempDir dir_{"posereg_eval_detections"};
  std::string dataset_;
};

TEST_F(EvalDetectionsCliTest, HandWorkedMetricsEndToEnd) {
  const std::string dets =
      Write("hand.csv", std::string(kHeader) + kDetections);
  const Result r = RunPosereg("--detections=" + dets + Common());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("ground truth: 6 objects in 3 images of "
                                  "split pascal_val (1 difficult"));
  EXPECT_THAT(r.output, HasSubstr("1 without a viewpoint"));
  for (const char* name : {"results.md", "results.csv", "results.json"}) {
    EXPECT_TRUE(std::filesystem::exists(Out() + "/" + name)) << name;
  }
  const nlohmann::json j = ReadJson(Out() + "/results.json");
  ASSERT_EQ(j["runs"].size(), 1u);
  const nlohmann::json& run = j["runs"][0];
  EXPECT_EQ(run["name"], "hand");
  const nlohmann::json& car = run["per_category"]["car"];
  const nlohmann::json& chair = run["per_category"]["chair"];
  auto num = [](const nlohmann::json& v) { return v.get<double>(); };
  EXPECT_EQ(car["num_ground_truth"], 3);
  EXPECT_EQ(car["num_difficult"], 1);
  EXPECT_EQ(car["num_without_viewpoint"], 1);
  EXPECT_EQ(car["num_detections"], 6);
  EXPECT_EQ(car["num_true_positives"], 3);
  EXPECT_NEAR(num(car["ap"]), 11.0 / 12, 1e-12);
  EXPECT_NEAR(num(car["avp4"]), 5.0 / 12, 1e-12);
  EXPECT_NEAR(num(car["avp8"]), 5.0 / 12, 1e-12);
  EXPECT_NEAR(num(car["avp16"]), 0.0, 1e-12);
  EXPECT_NEAR(num(car["avp24"]), 5.0 / 12, 1e-12);
  EXPECT_NEAR(num(car["arp_pi6"]), 5.0 / 12, 1e-12);
  EXPECT_NEAR(num(car["med_err_deg"]), 5.0, 1e-9);
  EXPECT_EQ(car["num_errors"], 2);
  EXPECT_EQ(car["num_no_detection"], 0);
  EXPECT_EQ(chair["num_ground_truth"], 2);
  EXPECT_NEAR(num(chair["ap"]), 0.5, 1e-12);
  for (const char* k : {"avp4", "avp8", "avp16", "avp24"}) {
    EXPECT_NEAR(num(chair[k]), 0.5, 1e-12) << k;
  }
  EXPECT_NEAR(num(chair["arp_pi6"]), 0.0, 1e-12);
  EXPECT_NEAR(num(chair["med_err_deg"]), 40.0, 1e-9);
  EXPECT_EQ(chair["num_no_detection"], 1);
  EXPECT_TRUE(run["per_category"]["bus"].is_null());
  EXPECT_EQ(run["num_unevaluated_detections"], 1);
  EXPECT_EQ(run["num_ground_truth"], 5);
  EXPECT_EQ(run["num_detections"], 7);
  EXPECT_EQ(run["num_no_detection"], 1);
  EXPECT_NEAR(num(run["mean_ap"]), 17.0 / 24, 1e-12);
  EXPECT_NEAR(num(run["mean_avp4"]), 11.0 / 24, 1e-12);
  EXPECT_NEAR(num(run["mean_avp16"]), 0.25, 1e-12);
  EXPECT_NEAR(num(run["mean_arp_pi6"]), 5.0 / 24, 1e-12);
  EXPECT_NEAR(num(run["mean_med_err_deg"]), 22.5, 1e-9);
  // The printed tables (percent; MedErr in degrees with the no-det. total).
  EXPECT_THAT(r.output, HasSubstr("| hand | - | - | - | - | - | 91.7 | 50.0 "
                                  "| - | - | - | - | - | 70.8* |"));
  EXPECT_THAT(r.output, HasSubstr("| hand | - | - | - | - | - | 0.0 | 50.0 | "
                                  "- | - | - | - | - | 25.0* |"));
  EXPECT_THAT(r.output, HasSubstr("| hand | - | - | - | - | - | 5.0 | 40.0 | "
                                  "- | - | - | - | - | 22.5* | 1 |"));
  EXPECT_THAT(r.output, HasSubstr("1 detections of classes without ground "
                                  "truth in the split are not evaluated"));
  EXPECT_THAT(r.output, HasSubstr("Wrote " + Out() +
                                  "/{results.md,results.csv,results.json}"));
  const auto rows = ReadCsvRows(Out() + "/results.csv");
  ASSERT_GE(rows.size(), 2u);
  EXPECT_EQ(rows[1][0], "AP");
  EXPECT_EQ(rows[1][7], "0.916667");  // car
}

TEST_F(EvalDetectionsCliTest, TwoRunsAndIgnoredColumns) {
  const std::string one = Write("one.csv", std::string(kHeader) + kDetections);
  // The same detections with the matrix columns and an extra column; the
  // chair found with theta 0 this time (ARP 1/2 for chairs).
  std::string text =
      "image,class,score,x1,y1,x2,y2,azimuth,elevation,theta,r11,note\n";
  std::istringstream in(kDetections);
  std::string line;
  while (std::getline(in, line)) {
    if (line.find(",chair,") != std::string::npos) {
      line = line.substr(0, line.size() - 2) + "0";
    }
    text += line + ",0.5,x\n";
  }
  const std::string two = Write("two.csv", text);
  const Result r = RunPosereg("--detections=" + one + "," + two +
                              " --names=first,second" + Common());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr(two + ": ignoring columns note"));
  const nlohmann::json j = ReadJson(Out() + "/results.json");
  ASSERT_EQ(j["runs"].size(), 2u);
  EXPECT_EQ(j["runs"][1]["name"], "second");
  EXPECT_NEAR(j["runs"][0]["per_category"]["chair"]["arp_pi6"].get<double>(),
              0.0, 1e-12);
  EXPECT_NEAR(j["runs"][1]["per_category"]["chair"]["arp_pi6"].get<double>(),
              0.5, 1e-12);
  EXPECT_NEAR(
      j["runs"][1]["per_category"]["chair"]["med_err_deg"].get<double>(), 0.0,
      1e-9);
  EXPECT_THAT(r.output, HasSubstr("| first |"));
  EXPECT_THAT(r.output, HasSubstr("| second |"));
}

TEST_F(EvalDetectionsCliTest, BadInputGivesOneLine) {
  const std::string good =
      Write("good.csv", std::string(kHeader) + kDetections);
  const std::string heads = Write("h.h5", "");
  EXPECT_THAT(
      ExpectFailure("--detections=" + good + " --heads=" + heads + Common()),
      HasSubstr("--detections is a mode of its own"));
  EXPECT_THAT(ExpectFailure("--detections=" + good + " --predictions=" + good +
                            Common()),
              HasSubstr("--detections is a mode of its own"));
  EXPECT_THAT(ExpectFailure("--detections=" + good + Common() + " --tta=flip"),
              HasSubstr("do not apply to --detections"));
  EXPECT_THAT(ExpectFailure("--detections=" + good + " --dataset=" + dataset_ +
                            " --out=" + Out()),
              HasSubstr("--detections needs --split"));
  EXPECT_THAT(ExpectFailure("--predictions=" + good +
                            " --ground_truth=" + good + Common()),
              HasSubstr("--dataset and --split belong to --detections"));
  EXPECT_THAT(ExpectFailure("--detections=" + good + " --dataset=" + dataset_ +
                            " --split=pascal_test --out=" + Out()),
              HasSubstr("--split: unknown split 'pascal_test'"));
  EXPECT_THAT(
      ExpectFailure("--detections=" + good + " --dataset=" + dir_.path() +
                    "/nope --split=pascal_val --out=" + Out()),
      HasSubstr("nope' does not exist"));
  const std::string train = Write(
      "train.csv", std::string(kHeader) + kDetections +
                       "Images/car_pascal/t1.jpg,car,1,1,1,100,100,0,0,0\n");
  EXPECT_THAT(ExpectFailure("--detections=" + train + Common()),
              HasSubstr(train + ":10: field 'image': "
                                "'Images/car_pascal/t1.jpg' (image id 't1') "
                                "is not an image of split pascal_val"));
  const std::string truck =
      Write("truck.csv", std::string(kHeader) + "v1,truck,1,1,1,2,2,0,0,0\n");
  EXPECT_THAT(ExpectFailure("--detections=" + truck + Common()),
              HasSubstr(truck + ":2: field 'class': unknown class 'truck'"));
  const std::string boxes =
      Write("boxes.csv", "image,class,score,x1,y1,x2,y2\nv1,car,1,1,1,2,2\n");
  EXPECT_THAT(ExpectFailure("--detections=" + boxes + Common()),
              HasSubstr(boxes + ":1: field 'azimuth': missing column"));
  const std::string score =
      Write("score.csv", std::string(kHeader) + "v1,car,high,1,1,2,2,0,0,0\n");
  EXPECT_THAT(ExpectFailure("--detections=" + score + Common()),
              HasSubstr(score + ":2: field 'score': 'high' is not a number"));
  EXPECT_THAT(ExpectFailure("--detections=" + good + "," + good + Common()),
              HasSubstr("run name 'good' appears twice"));
}

}  // namespace
