// The V&K test set of the real data (../shared/data/pascal3d/
// voc12val_easy_poses.csv), converted to the eval CSV format and evaluated.
// With the same elevation and theta, R1^T R2 = Rz(a1) Rz(-a2) = Rz(a1 - a2),
// so shifting every azimuth by 30 degrees gives errors of exactly 30 (up to
// rounding) on all 2108 objects: MedErr 30 and Acc@pi/6 1 in every category;
// a shift of 30.001 gives Acc@pi/6 0. Skipped when the data are absent.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "src/data/pascal3d_types.h"
#include "src/eval/metrics.h"
#include "src/eval/pose_csv.h"
#include "tests/fixtures/scoped_temp_dir.h"
#include "tests/fixtures/shared_pascal3d.h"

namespace posereg::eval {
namespace {

struct Row {
  std::string cls, id;
  double azimuth, elevation, theta;
};

std::string PosesPath() {
  return test_fixtures::SharedPascal3dFile("voc12val_easy_poses.csv");
}

TEST(RealTestSetTest, AzimuthShiftOfThirtyDegrees) {
  const std::string path = PosesPath();
  std::ifstream in(path);
  if (!in) GTEST_SKIP() << "real PASCAL3D+ test poses not found at " << path;
  std::vector<Row> rows;
  std::string line;
  std::getline(in, line);  // class,voc_image_id,object_index,az,el,theta
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string cls, image, index, a, e, t;
    std::getline(fields, cls, ',');
    std::getline(fields, image, ',');
    std::getline(fields, index, ',');
    std::getline(fields, a, ',');
    std::getline(fields, e, ',');
    std::getline(fields, t, ',');
    rows.push_back(
        {cls, image + "_" + index, std::stod(a), std::stod(e), std::stod(t)});
  }
  ASSERT_EQ(rows.size(), 2108u);

  const test_util::ScopedTempDir dir("posereg_real_eval");
  auto write = [&](const std::string& name, double shift) {
    const std::string file = dir.File(name);
    std::ofstream out(file);
    out << "sample_id,class,azimuth,elevation,theta\n";
    out.precision(17);
    for (const Row& r : rows) {
      out << r.id << "," << r.cls << "," << r.azimuth + shift << ","
          << r.elevation << "," << r.theta << "\n";
    }
    return file;
  };
  std::vector<PoseGroundTruth> gt;
  std::vector<PosePrediction> shifted, beyond;
  std::string error;
  ASSERT_TRUE(ReadGroundTruthCsv(write("gt.csv", 0), {}, &gt, &error)) << error;
  ASSERT_TRUE(ReadPredictionsCsv(write("p30.csv", 30), {}, &shifted, &error))
      << error;
  ASSERT_TRUE(
      ReadPredictionsCsv(write("p30001.csv", 30.001), {}, &beyond, &error))
      << error;

  ASSERT_FALSE(CheckPredictionsMatch(shifted, gt).has_value());
  const EvalReport report = EvaluatePredictions(shifted, gt);
  // Class counts of the V&K protocol (conventions doc).
  const std::map<std::string, int> counts = {
      {"aeroplane", 275}, {"bicycle", 118}, {"boat", 232},  {"bottle", 248},
      {"bus", 154},       {"car", 308},     {"chair", 244}, {"diningtable", 21},
      {"motorbike", 134}, {"sofa", 39},     {"train", 113}, {"tvmonitor", 222}};
  ASSERT_TRUE(report.AllCategoriesPresent());
  for (int c = 0; c < kNumCategories; ++c) {
    const char* name = data::Pascal3dClasses()[c];
    EXPECT_EQ(report.categories[c]->count, counts.at(name)) << name;
    EXPECT_NEAR(report.categories[c]->median_error_deg, 30.0, 1e-9) << name;
    EXPECT_DOUBLE_EQ(report.categories[c]->accuracy, 1.0) << name;
  }
  for (const SampleError& s : report.samples) {
    ASSERT_NEAR(s.error_deg, 30.0, 1e-9) << s.sample_id;
  }
  const EvalReport beyond_report = EvaluatePredictions(beyond, gt);
  EXPECT_DOUBLE_EQ(beyond_report.mean_accuracy, 0.0);
  EXPECT_NEAR(beyond_report.mean_median_error_deg, 30.001, 1e-9);
}

}  // namespace
}  // namespace posereg::eval
