#include "src/eval/tables.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "src/eval/plot.h"

namespace posereg::eval {
namespace {

using testing::HasSubstr;

// A report with chosen per-category numbers; `present` selects categories.
EvalReport MakeReport(const std::vector<int>& present, double med_base,
                      double acc) {
  EvalReport report;
  double sum_med = 0, sum_acc = 0;
  for (int c : present) {
    CategoryMetrics m;
    m.count = 3 + c;
    m.median_error_deg = med_base + c;
    m.accuracy = acc;
    m.accuracy_pi18 = acc / 2;
    report.categories[c] = m;
    sum_med += m.median_error_deg;
    sum_acc += m.accuracy;
    ++report.num_categories_present;
  }
  report.mean_median_error_deg = sum_med / present.size();
  report.mean_accuracy = sum_acc / present.size();
  report.mean_accuracy_pi18 = report.mean_accuracy / 2;
  return report;
}

std::vector<int> AllCategories() {
  std::vector<int> all;
  for (int c = 0; c < kNumCategories; ++c) all.push_back(c);
  return all;
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  size_t start = 0;
  while (start < text.size()) {
    const size_t end = text.find('\n', start);
    lines.push_back(text.substr(start, end - start));
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return lines;
}

TEST(TablesTest, MarkdownHasOneRowPerRunAndThirteenValueColumns) {
  const std::vector<NamedReport> runs = {
      {"fc6 lbfgs", MakeReport(AllCategories(), 10.0, 0.75)},
      {"fc7|adam", MakeReport(AllCategories(), 20.0, 0.5)}};
  const std::string md = ResultsMarkdown(runs);
  EXPECT_THAT(md, HasSubstr("### MedErr (degrees"));
  EXPECT_THAT(md, HasSubstr("### Acc@pi/6"));
  EXPECT_THAT(md, HasSubstr("### Acc@pi/18 (fraction with error <= 10"));
  EXPECT_THAT(md,
              HasSubstr("| run | aero | bike | boat | bottle | bus | car | "
                        "chair | table | mbike | sofa | train | tv | mean |"));
  // MedErr row of the first run: 10.0 .. 21.0, mean 15.5.
  EXPECT_THAT(md, HasSubstr("| fc6 lbfgs | 10.0 | 11.0 | 12.0 | 13.0 | 14.0 | "
                            "15.0 | 16.0 | 17.0 | 18.0 | 19.0 | 20.0 | 21.0 | "
                            "15.5 |"));
  // '|' in a run name is escaped.
  EXPECT_THAT(md, HasSubstr("| fc7\\|adam | 20.0 |"));
  EXPECT_THAT(md, HasSubstr("| fc6 lbfgs | 0.75 | 0.75 |"));
  EXPECT_THAT(md, testing::Not(HasSubstr("*")));
}

TEST(TablesTest, AbsentCategoriesAreDashesAndTheMeanIsMarked) {
  const std::vector<NamedReport> runs = {
      {"partial", MakeReport({0, 2}, 10.0, 1.0)}};
  const std::string md = ResultsMarkdown(runs);
  EXPECT_THAT(md, HasSubstr("| partial | 10.0 | - | 12.0 | - |"));
  EXPECT_THAT(md, HasSubstr("| 11.0* |"));
  EXPECT_THAT(md, HasSubstr("mean over the categories present only"));
}

TEST(TablesTest, CsvHoldsTheThreeTables) {
  const std::vector<NamedReport> runs = {
      {"a,b", MakeReport({0, 1}, 10.0, 0.25)},
      {"c", MakeReport(AllCategories(), 5.0, 1.0)}};
  const std::vector<std::string> lines = Lines(ResultsCsv(runs));
  ASSERT_EQ(lines.size(), 7u);
  EXPECT_EQ(lines[0],
            "metric,run,aeroplane,bicycle,boat,bottle,bus,car,chair,"
            "diningtable,motorbike,sofa,train,tvmonitor,mean");
  EXPECT_EQ(lines[1], "MedErr,\"a,b\",10.000000,11.000000,,,,,,,,,,,10.500000");
  EXPECT_THAT(lines[2], testing::StartsWith("MedErr,c,5.000000,6.000000,"));
  EXPECT_THAT(lines[2], testing::EndsWith(",16.000000,10.500000"));
  EXPECT_EQ(lines[3], "Acc@pi/6,\"a,b\",0.250000,0.250000,,,,,,,,,,,0.250000");
  EXPECT_THAT(lines[4], testing::StartsWith("Acc@pi/6,c,1.000000"));
  EXPECT_EQ(lines[5], "Acc@pi/18,\"a,b\",0.125000,0.125000,,,,,,,,,,,0.125000");
  EXPECT_THAT(lines[6], testing::StartsWith("Acc@pi/18,c,0.500000"));
}

TEST(TablesTest, JsonRoundTrips) {
  const std::vector<NamedReport> runs = {
      {"x", MakeReport({3, 4, 5}, 7.0, 0.5)}};
  const nlohmann::json j = nlohmann::json::parse(ResultsJson(runs));
  ASSERT_EQ(j["categories"].size(), 12u);
  EXPECT_EQ(j["categories"][7], "diningtable");
  const auto& run = j["runs"][0];
  EXPECT_EQ(run["name"], "x");
  EXPECT_EQ(run["num_categories_present"], 3);
  EXPECT_EQ(run["all_categories_present"], false);
  EXPECT_DOUBLE_EQ(run["mean_med_err_deg"].get<double>(), 11.0);
  EXPECT_TRUE(run["per_category"]["aeroplane"].is_null());
  EXPECT_EQ(run["per_category"]["bottle"]["count"], 6);
  EXPECT_DOUBLE_EQ(run["per_category"]["bus"]["med_err_deg"].get<double>(),
                   11.0);
  const auto& med = j["tables"]["MedErr"];
  ASSERT_EQ(med["columns"].size(), 13u);
  EXPECT_EQ(med["columns"][12], "mean");
  EXPECT_EQ(med["rows"][0]["run"], "x");
  EXPECT_TRUE(med["rows"][0]["values"][0].is_null());
  EXPECT_DOUBLE_EQ(med["rows"][0]["values"][5].get<double>(), 12.0);
  EXPECT_DOUBLE_EQ(med["rows"][0]["values"][12].get<double>(), 11.0);
  EXPECT_DOUBLE_EQ(
      j["tables"]["Acc@pi/6"]["rows"][0]["values"][4].get<double>(), 0.5);
  EXPECT_DOUBLE_EQ(
      j["tables"]["Acc@pi/18"]["rows"][0]["values"][4].get<double>(), 0.25);
  EXPECT_DOUBLE_EQ(run["mean_acc_pi18"].get<double>(), 0.25);
  EXPECT_DOUBLE_EQ(run["per_category"]["bus"]["acc_pi18"].get<double>(), 0.25);
}

TEST(PlotTest, BarsHaveTheRunColoursAndHeightsFollowTheValues) {
  // Run 0 has a tall bar for aeroplane and a short one for bicycle.
  EvalReport report = MakeReport(AllCategories(), 10.0, 0.5);
  report.categories[0]->median_error_deg = 80.0;
  report.categories[1]->median_error_deg = 5.0;
  const cv::Mat image = DrawMedianErrorChart({{"run", report}});
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.type(), CV_8UC3);
  // Pixels of the first palette colour (BGR 180,119,31) inside the plot area
  // (above the x axis, so the legend swatch is excluded) in the column bands
  // of the first two groups. Layout: left margin 86, right 24, 13 groups,
  // plot area from y = 56 to 436.
  const cv::Vec3b colour(180, 119, 31);
  auto bar_pixels = [&](int x_begin, int x_end) {
    int count = 0;
    for (int y = 0; y < 436; ++y) {
      for (int x = x_begin; x < x_end; ++x) {
        if (image.at<cv::Vec3b>(y, x) == colour) ++count;
      }
    }
    return count;
  };
  const int group_width = (image.cols - 86 - 24) / 13;
  const int first = bar_pixels(86, 86 + group_width);
  const int second = bar_pixels(86 + group_width, 86 + 2 * group_width);
  // 80 vs 5 degrees: heights in ratio 16 (same bar width).
  EXPECT_GT(second, 0);
  EXPECT_NEAR(static_cast<double>(first) / second, 16.0, 1.5);
  std::vector<unsigned char> png;
  std::string error;
  ASSERT_TRUE(EncodeMedianErrorChartPng({{"run", report}}, &png, &error));
  const cv::Mat decoded = cv::imdecode(png, cv::IMREAD_COLOR);
  EXPECT_EQ(decoded.size(), image.size());
}

}  // namespace
}  // namespace posereg::eval
