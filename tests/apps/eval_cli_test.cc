// `posereg eval --predictions=... --ground_truth=... --out=...` run as a
// process: good input writes the five outputs, bad input exits non-zero with
// one line naming the problem and writes nothing; third-party layouts
// (quoted fields, extra columns, the PASCAL3D+ pose list, radians) and
// per_sample.csv in both modes.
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

}  // namespace
