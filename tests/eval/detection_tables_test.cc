// The detection tables (tables.h, NamedDetectionReport): Markdown, CSV and
// JSON layout on a report whose numbers are set by hand, and the writer's
// three files.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "src/eval/results_writer.h"
#include "src/eval/tables.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::eval {
namespace {

using ::testing::HasSubstr;

// Car: AP .9, AVP .8 .7 .6 .5, ARP .4, MedErr 12.34 over 3 boxes, 1 box
// without detection; chair: AP .5, every view metric .25, no detected-box
// error (MedErr NaN), 2 boxes without detection.
NamedDetectionReport MakeRun(const std::string& name) {
  NamedDetectionReport run;
  run.name = name;
  DetectionReport& r = run.report;
  CategoryDetectionMetrics car;
  car.num_ground_truth = 4;
  car.num_detections = 7;
  car.num_true_positives = 3;
  car.num_difficult = 1;
  car.average_precision = 0.9;
  car.view_average_precision = {0.8, 0.7, 0.6, 0.5};
  car.arp = 0.4;
  car.num_errors = 3;
  car.median_error_deg = 12.34;
  car.num_no_detection = 1;
  CategoryDetectionMetrics chair;
  chair.num_ground_truth = 2;
  chair.num_detections = 1;
  chair.num_true_positives = 1;
  chair.average_precision = 0.5;
  chair.view_average_precision = {0.25, 0.25, 0.25, 0.25};
  chair.arp = 0.25;
  chair.median_error_deg = std::nan("");
  chair.num_no_detection = 2;
  r.categories[5] = car;
  r.categories[6] = chair;
  r.num_categories_present = 2;
  r.num_categories_with_errors = 1;
  r.mean_average_precision = 0.7;
  r.mean_view_average_precision = {0.525, 0.475, 0.425, 0.375};
  r.mean_arp = 0.325;
  r.mean_median_error_deg = 12.34;
  r.num_ground_truth = 6;
  r.num_detections = 8;
  r.num_no_detection = 3;
  r.num_unevaluated_detections = 5;
  return run;
}

TEST(DetectionTablesTest, MarkdownInThePapersLayout) {
  const std::string md = ResultsMarkdown({MakeRun("frcnn | posereg")});
  // Percent with one decimal, the run name escaped, '*' on partial means.
  EXPECT_THAT(md, HasSubstr("### AP (detection, VOC all-point"));
  EXPECT_THAT(md, HasSubstr("| run | aero | bike | boat | bottle | bus | car "
                            "| chair | table | mbike | sofa | train | tv | "
                            "mean |\n|---|"));
  EXPECT_THAT(md, HasSubstr("| frcnn \\| posereg | - | - | - | - | - | 90.0 "
                            "| 50.0 | - | - | - | - | - | 70.0* |"));
  EXPECT_THAT(md, HasSubstr("### AVP_4 "));
  EXPECT_THAT(md, HasSubstr("| 80.0 | 25.0 | - | - | - | - | - | 52.5* |"));
  EXPECT_THAT(md, HasSubstr("### AVP_24 "));
  EXPECT_THAT(md, HasSubstr("| 50.0 | 25.0 | - | - | - | - | - | 37.5* |"));
  EXPECT_THAT(md, HasSubstr("### ARP_pi/6 "));
  EXPECT_THAT(md, HasSubstr("| 40.0 | 25.0 | - | - | - | - | - | 32.5* |"));
  // MedErr in degrees with the "no det." column (the run's total).
  EXPECT_THAT(md, HasSubstr("| mean | no det. |\n"));
  EXPECT_THAT(md, HasSubstr("| 12.3 | - | - | - | - | - | - | 12.3* | 3 |"));
  // Counts per category and in total.
  EXPECT_THAT(md, HasSubstr("| frcnn \\| posereg | ground truth | - | - | - "
                            "| - | - | 4 | 2 | - | - | - | - | - | 6 |"));
  EXPECT_THAT(md, HasSubstr("| detections | - | - | - | - | - | 7 | 1 |"));
  EXPECT_THAT(md, HasSubstr("| no det. | - | - | - | - | - | 1 | 2 | - | - | "
                            "- | - | - | 3 |"));
  EXPECT_THAT(md, HasSubstr("\\* mean over the categories present only"));
  EXPECT_THAT(md, HasSubstr("5 detections of classes without ground truth"));
  // Tables in order.
  EXPECT_LT(md.find("### AP "), md.find("### AVP_4 "));
  EXPECT_LT(md.find("### AVP_16 "), md.find("### AVP_24 "));
  EXPECT_LT(md.find("### ARP_pi/6"), md.find("### MedErr"));
}

TEST(DetectionTablesTest, CsvRowsPerMetricThenCounts) {
  const std::string csv = ResultsCsv({MakeRun("a"), MakeRun("b")});
  std::istringstream in(csv);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(in, line)) lines.push_back(line);
  ASSERT_EQ(lines.size(), 1u + 2 * 7 + 2 * 3);
  EXPECT_EQ(lines[0],
            "metric,run,aeroplane,bicycle,boat,bottle,bus,car,chair,"
            "diningtable,motorbike,sofa,train,tvmonitor,mean");
  EXPECT_EQ(lines[1], "AP,a,,,,,,0.900000,0.500000,,,,,,0.700000");
  EXPECT_EQ(lines[2], "AP,b,,,,,,0.900000,0.500000,,,,,,0.700000");
  EXPECT_EQ(lines[3], "AVP4,a,,,,,,0.800000,0.250000,,,,,,0.525000");
  EXPECT_EQ(lines[9], "AVP24,a,,,,,,0.500000,0.250000,,,,,,0.375000");
  EXPECT_EQ(lines[11], "ARP@pi/6,a,,,,,,0.400000,0.250000,,,,,,0.325000");
  EXPECT_EQ(lines[13], "MedErr,a,,,,,,12.340000,,,,,,,12.340000");
  EXPECT_EQ(lines[15], "NumGroundTruth,a,,,,,,4,2,,,,,,");
  EXPECT_EQ(lines[17], "NumDetections,a,,,,,,7,1,,,,,,");
  EXPECT_EQ(lines[19], "NoDetection,a,,,,,,1,2,,,,,,");
}

TEST(DetectionTablesTest, JsonRunsAndTables) {
  const nlohmann::json j = nlohmann::json::parse(ResultsJson({MakeRun("a")}));
  EXPECT_EQ(j["mode"], "detections");
  EXPECT_EQ(j["categories"].size(), 12u);
  const nlohmann::json& run = j["runs"][0];
  EXPECT_EQ(run["name"], "a");
  EXPECT_EQ(run["num_ground_truth"], 6);
  EXPECT_EQ(run["num_no_detection"], 3);
  EXPECT_EQ(run["num_unevaluated_detections"], 5);
  EXPECT_EQ(run["num_categories_present"], 2);
  EXPECT_EQ(run["num_categories_with_errors"], 1);
  EXPECT_EQ(run["all_categories_present"], false);
  EXPECT_DOUBLE_EQ(run["mean_ap"].get<double>(), 0.7);
  EXPECT_DOUBLE_EQ(run["mean_avp8"].get<double>(), 0.475);
  EXPECT_DOUBLE_EQ(run["mean_arp_pi6"].get<double>(), 0.325);
  EXPECT_DOUBLE_EQ(run["mean_med_err_deg"].get<double>(), 12.34);
  const nlohmann::json& car = run["per_category"]["car"];
  EXPECT_DOUBLE_EQ(car["ap"].get<double>(), 0.9);
  EXPECT_DOUBLE_EQ(car["avp16"].get<double>(), 0.6);
  EXPECT_EQ(car["num_difficult"], 1);
  EXPECT_EQ(car["num_true_positives"], 3);
  EXPECT_EQ(car["num_errors"], 3);
  EXPECT_TRUE(run["per_category"]["chair"]["med_err_deg"].is_null());
  EXPECT_TRUE(run["per_category"]["bus"].is_null());
  for (const char* table :
       {"AP", "AVP4", "AVP8", "AVP16", "AVP24", "ARP@pi/6", "MedErr"}) {
    ASSERT_TRUE(j["tables"].contains(table)) << table;
    EXPECT_EQ(j["tables"][table]["columns"].size(), 13u);
    EXPECT_EQ(j["tables"][table]["rows"][0]["values"].size(), 13u);
  }
  EXPECT_DOUBLE_EQ(j["tables"]["AVP4"]["rows"][0]["values"][5].get<double>(),
                   0.8);
  EXPECT_TRUE(j["tables"]["AP"]["rows"][0]["values"][0].is_null());
}

TEST(DetectionTablesTest, WriterCommitsTheThreeFiles) {
  const test_util::ScopedTempDir dir("detection_tables");
  const std::string out = dir.path() + "/sub/out";
  std::string error;
  ASSERT_TRUE(WriteDetectionEvalResults(out, {MakeRun("a")}, &error)) << error;
  for (const char* name : {"results.md", "results.csv", "results.json"}) {
    EXPECT_TRUE(std::filesystem::exists(out + "/" + name)) << name;
  }
  EXPECT_FALSE(std::filesystem::exists(out + "/medErr.png"));
  std::ifstream in(out + "/results.md");
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_EQ(text.str(), ResultsMarkdown({MakeRun("a")}));
  // Nothing but the three files (no temporaries left).
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(out)) {
    (void)entry;
    ++files;
  }
  EXPECT_EQ(files, 3);
}

}  // namespace
}  // namespace posereg::eval
