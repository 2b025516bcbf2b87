// Cost1 / Cost2 / density against hand-computed values, Table 3 counts, and
// the Markdown and JSON output (`posereg stats` on the command line:
// tests/apps/stats_cli_test.cc).
#include "src/data/viewpoint_stats.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "src/data/pascal3d_writer.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "tests/data/mat_test_util.h"
#include "tests/data/stats_test_dataset.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::data {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using namespace ::posereg::data::testing;  // NOLINT

constexpr double kDeg = so3::kPi / 180;

Eigen::Matrix3d View(double azimuth_deg, double elevation_deg = 0,
                     double theta_deg = 0) {
  return so3::ViewpointToRotation(azimuth_deg * kDeg, elevation_deg * kDeg,
                                  theta_deg * kDeg);
}

TEST(PoseCoverageTest, HandComputedRotationsAboutOneAxis) {
  // Rotations about z compose additively, so d(Rz(a), Rz(b)) = |a - b|.
  const std::vector<Eigen::Matrix3d> train = {so3::RotZ(0.0), so3::RotZ(0.5)};
  const std::vector<Eigen::Matrix3d> test = {so3::RotZ(0.05), so3::RotZ(0.3),
                                             so3::RotZ(1.0), so3::RotX(0.08)};
  // Nearest distances: 0.05, 0.2, 0.5, 0.08 (the last to the identity).
  const PoseCoverage c = ComputePoseCoverage(train, test, 0.1);
  EXPECT_EQ(c.num_train, 2);
  EXPECT_EQ(c.num_test, 4);
  EXPECT_NEAR(c.cost1, (0.05 + 0.2 + 0.5 + 0.08) / 4, 1e-12);
  EXPECT_DOUBLE_EQ(c.cost2, 2.0 / 4);  // 0.3 and 1.0 have nothing within 0.1
  // Training poses within 0.1: 1 of 2 for the first and last test pose.
  EXPECT_DOUBLE_EQ(c.density, (0.5 + 0 + 0 + 0.5) / 4);

  const PoseCoverage wide = ComputePoseCoverage(train, test, 0.25);
  EXPECT_DOUBLE_EQ(wide.cost2, 1.0 / 4);  // only 1.0 is uncovered
  EXPECT_DOUBLE_EQ(wide.density, (0.5 + 0.5 + 0 + 0.5) / 4);
}

TEST(PoseCoverageTest, SameSetAndEdgeCases) {
  std::vector<Eigen::Matrix3d> poses;
  for (int i = 0; i < 20; ++i) poses.push_back(View(i * 17, i - 10, i % 5));
  const PoseCoverage same = ComputePoseCoverage(poses, poses, 0.1);
  EXPECT_NEAR(same.cost1, 0, 1e-7);
  EXPECT_EQ(same.cost2, 0);
  EXPECT_GE(same.density, 1.0 / 20);

  const PoseCoverage no_test = ComputePoseCoverage(poses, {}, 0.1);
  EXPECT_TRUE(std::isnan(no_test.cost1));
  EXPECT_TRUE(std::isnan(no_test.cost2));
  const PoseCoverage no_train = ComputePoseCoverage({}, poses, 0.1);
  EXPECT_TRUE(std::isinf(no_train.cost1));
  EXPECT_EQ(no_train.cost2, 1);
  EXPECT_EQ(no_train.density, 0);
}

TEST(PoseCoverageTest, AgreesWithBruteForceGeodesicDistance) {
  std::vector<Eigen::Matrix3d> train, test;
  for (int i = 0; i < 30; ++i)
    train.push_back(View(i * 37.0, (i * 7) % 60 - 30, i % 9 - 4));
  for (int i = 0; i < 12; ++i)
    test.push_back(View(i * 29.0 + 3, (i * 11) % 50 - 20, i % 5));
  double sum = 0;
  int uncovered = 0;
  for (const auto& R : test) {
    double best = 1e9;
    for (const auto& S : train) {
      best = std::min(best, so3::GeodesicDistanceTrace<double>(R, S));
    }
    sum += best;
    if (best > 0.3) ++uncovered;
  }
  const PoseCoverage c = ComputePoseCoverage(train, test, 0.3);
  EXPECT_NEAR(c.cost1, sum / test.size(), 1e-6);
  EXPECT_DOUBLE_EQ(c.cost2, static_cast<double>(uncovered) / test.size());
}

TEST(DatasetStatsTest, ReproducesHandComputedCosts) {
  const test_util::ScopedTempDir dir("stats");
  const std::string& root = dir.path();
  WriteStatsDataset(root);
  Dataset dataset;
  std::string error;
  ASSERT_TRUE(LoadDataset(root, {}, &dataset, &error)) << error;
  StatsOptions options;
  options.train_splits = {"pascal_train"};
  StatsReport report;
  ASSERT_TRUE(ComputeDatasetStats(dataset, options, &report, &error)) << error;

  const int car = Pascal3dClassId("car"), bus = Pascal3dClassId("bus");
  ASSERT_EQ(report.train_splits.size(), 1u);
  const PoseCoverage& c = report.coverage[0][car];
  EXPECT_EQ(c.num_train, 2);
  EXPECT_EQ(c.num_test, 4);
  EXPECT_NEAR(c.cost1, (10 + 40 + 110 + 1) / 4.0 * kDeg, 1e-9);
  EXPECT_DOUBLE_EQ(c.cost2, 3.0 / 4);  // only 91 has a pose within 5.7 deg
  EXPECT_DOUBLE_EQ(c.density, 0.5 / 4);
  const PoseCoverage& b = report.coverage[0][bus];
  EXPECT_NEAR(b.cost1, 20 * kDeg, 1e-9);
  EXPECT_EQ(b.cost2, 1);
  EXPECT_TRUE(std::isnan(report.coverage[0][0].cost1));  // no aeroplanes
  EXPECT_NEAR(report.mean_coverage[0].cost1,
              ((10 + 40 + 110 + 1) / 4.0 * kDeg + 20 * kDeg) / 2, 1e-9);
  EXPECT_DOUBLE_EQ(report.mean_coverage[0].cost2, (0.75 + 1) / 2);
  EXPECT_EQ(report.test_skipped.Count("occluded"), 1);

  // Table 3: images per category and split.
  ASSERT_EQ(report.count_splits,
            (std::vector<std::string>{"pascal_train", "pascal_val"}));
  EXPECT_EQ(report.counts[0].images[car], 2);
  EXPECT_EQ(report.counts[0].images[bus], 1);
  EXPECT_EQ(report.counts[1].images[car], 4);  // v5 is occluded
  EXPECT_EQ(report.counts[1].objects[bus], 1);

  const std::string markdown = FormatStatsMarkdown(report);
  EXPECT_THAT(markdown, HasSubstr("| car | 2 (2) | 4 (4) |"));
  EXPECT_THAT(markdown, HasSubstr("| car | 4 | 2 | 0.7025 | 0.7500 |"));
  EXPECT_THAT(markdown, HasSubstr("| bus | 1 | 1 | 0.3491 | 1.0000 |"));
  EXPECT_THAT(markdown, HasSubstr("| aeroplane | 0 | 0 | n/a | n/a |"));

  const nlohmann::json json = nlohmann::json::parse(FormatStatsJson(report));
  EXPECT_NEAR(json["table4"][0]["categories"]["car"]["cost1"].get<double>(),
              c.cost1, 1e-12);
  EXPECT_TRUE(json["table4"][0]["categories"]["aeroplane"]["cost1"].is_null());
  EXPECT_EQ(json["table3"]["pascal_val"]["car"]["images"].get<int>(), 4);

  // Unknown split names are errors unless lenient.
  options.train_splits = {"pascal_train+imagenet_train"};
  EXPECT_FALSE(ComputeDatasetStats(dataset, options, &report, &error));
  EXPECT_THAT(error, HasSubstr("unknown split 'imagenet_train'"));
  options.lenient_splits = true;
  ASSERT_TRUE(ComputeDatasetStats(dataset, options, &report, &error)) << error;
  EXPECT_EQ(report.train_splits, (std::vector<std::string>{"pascal_train"}));
  EXPECT_NEAR(report.coverage[0][car].cost1, c.cost1, 1e-12);
}

// A training split with no object left after the training rules (v5 is the
// occluded car): every category with test poses has no nearest training
// pose, which the table says instead of printing a distance of inf.
TEST(DatasetStatsTest, EmptyTrainingSplitSaysItHasNoPose) {
  const test_util::ScopedTempDir dir("stats");
  const std::string& root = dir.path();
  WriteStatsDataset(root);
  WriteText(root + "/Image_sets/pascal_occluded.txt", "v5\n");
  Dataset dataset;
  std::string error;
  ASSERT_TRUE(LoadDataset(root, {}, &dataset, &error)) << error;
  StatsOptions options;
  options.train_splits = {"pascal_occluded"};
  StatsReport report;
  ASSERT_TRUE(ComputeDatasetStats(dataset, options, &report, &error)) << error;
  const int car = Pascal3dClassId("car");
  EXPECT_EQ(report.coverage[0][car].num_train, 0);
  EXPECT_TRUE(std::isinf(report.coverage[0][car].cost1));
  EXPECT_EQ(report.coverage[0][car].cost2, 1);

  const std::string markdown = FormatStatsMarkdown(report);
  EXPECT_THAT(markdown,
              HasSubstr("| car | 4 | 0 | no training pose | 1.0000 |"));
  EXPECT_THAT(markdown, HasSubstr("| **mean** | 5 | 0 | no training pose |"));
  EXPECT_THAT(markdown, HasSubstr("Cost1 \"no training pose\": the training "
                                  "split has no pose of the category"));
  EXPECT_THAT(markdown, HasSubstr("Note: training split 'pascal_occluded' has "
                                  "no objects after the training rules"));
  EXPECT_THAT(markdown, Not(HasSubstr("| inf |")));
  const nlohmann::json json = nlohmann::json::parse(FormatStatsJson(report));
  EXPECT_TRUE(json["table4"][0]["categories"]["car"]["cost1"].is_null());
  EXPECT_TRUE(json["table4"][0]["mean"]["cost1"].is_null());

  // A category with training poses keeps its number; the note is only for
  // the categories without.
  options.train_splits = {"pascal_train"};
  ASSERT_TRUE(ComputeDatasetStats(dataset, options, &report, &error)) << error;
  const std::string covered = FormatStatsMarkdown(report);
  EXPECT_THAT(covered, Not(HasSubstr("| no training pose |")));
  EXPECT_THAT(covered, Not(HasSubstr("Cost1 \"no training pose\"")));
}

}  // namespace
}  // namespace posereg::data
