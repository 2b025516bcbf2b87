// Agreement with the independent SciPy computation of
// tools/make_eval_fixtures.py (committed fixtures in tests/fixtures/eval/): the
// C++ reader, rotation convention, geodesic error, median and accuracy must
// reproduce its per-sample errors and per-category numbers to 1e-6 degrees.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "src/data/pascal3d_types.h"
#include "src/eval/metrics.h"
#include "src/eval/pose_csv.h"

namespace posereg::eval {
namespace {

const std::string kFixtureDir =
    std::string(POSEREG_SOURCE_DIR) + "/tests/fixtures/eval/";

struct ExpectedError {
  double angles;
  double matrix;
};

std::map<std::string, ExpectedError> ReadExpectedErrors() {
  std::ifstream in(kFixtureDir + "expected_errors.csv");
  std::map<std::string, ExpectedError> errors;
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string id, cls, angles, matrix;
    std::getline(fields, id, ',');
    std::getline(fields, cls, ',');
    std::getline(fields, angles, ',');
    std::getline(fields, matrix, ',');
    errors[id] = {std::stod(angles), std::stod(matrix)};
  }
  return errors;
}

class ScipyFixturesTest : public testing::TestWithParam<std::string> {};

TEST_P(ScipyFixturesTest, AgreesWithScipyToMicroDegrees) {
  const std::string run = GetParam();
  std::vector<PoseGroundTruth> gt;
  std::vector<PosePrediction> pred;
  std::string error;
  ASSERT_TRUE(ReadGroundTruthCsv(kFixtureDir + "gt.csv", {}, &gt, &error))
      << error;
  PoseCsvInfo info;
  ASSERT_TRUE(ReadPredictionsCsv(kFixtureDir + "pred_" + run + ".csv", {},
                                 &pred, &error, &info))
      << error;
  EXPECT_EQ(info.form, run == "angles" ? PoseCsvForm::kViewpoint
                                       : PoseCsvForm::kRotationMatrix);
  ASSERT_FALSE(CheckPredictionsMatch(pred, gt).has_value());
  const EvalReport report = EvaluatePredictions(pred, gt);

  const auto expected_errors = ReadExpectedErrors();
  ASSERT_EQ(report.samples.size(), expected_errors.size());
  ASSERT_GT(report.samples.size(), 50u);
  for (const SampleError& sample : report.samples) {
    const ExpectedError& e = expected_errors.at(sample.sample_id);
    EXPECT_NEAR(sample.error_deg, run == "angles" ? e.angles : e.matrix, 1e-6)
        << sample.sample_id;
  }

  std::ifstream json_in(kFixtureDir + "expected_metrics.json");
  const nlohmann::json expected = nlohmann::json::parse(json_in)["runs"][run];
  ASSERT_TRUE(report.AllCategoriesPresent());
  for (int c = 0; c < kNumCategories; ++c) {
    const nlohmann::json& cat =
        expected["per_category"][data::Pascal3dClasses()[c]];
    ASSERT_TRUE(report.categories[c].has_value());
    EXPECT_EQ(report.categories[c]->count, cat["count"].get<int>());
    EXPECT_NEAR(report.categories[c]->median_error_deg,
                cat["med_err_deg"].get<double>(), 1e-6)
        << data::Pascal3dClasses()[c];
    EXPECT_NEAR(report.categories[c]->accuracy, cat["acc_pi6"].get<double>(),
                1e-12)
        << data::Pascal3dClasses()[c];
    EXPECT_NEAR(report.categories[c]->accuracy_pi18,
                cat["acc_pi18"].get<double>(), 1e-12)
        << data::Pascal3dClasses()[c];
  }
  EXPECT_NEAR(report.mean_median_error_deg,
              expected["mean_med_err_deg"].get<double>(), 1e-6);
  EXPECT_NEAR(report.mean_accuracy, expected["mean_acc_pi6"].get<double>(),
              1e-12);
  EXPECT_NEAR(report.mean_accuracy_pi18,
              expected["mean_acc_pi18"].get<double>(), 1e-12);
}

INSTANTIATE_TEST_SUITE_P(BothForms, ScipyFixturesTest,
                         testing::Values("angles", "matrix"));

}  // namespace
}  // namespace posereg::eval
