#include "src/eval/chart.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <vector>

#include "src/eval/line_chart.h"

namespace posereg::eval {
namespace {

TEST(ChartTicksTest, NiceStepsAreOneTwoTwoAndAHalfOrFiveTimesAPowerOfTen) {
  EXPECT_DOUBLE_EQ(chart::NiceStep(80, 8), 10);
  EXPECT_DOUBLE_EQ(chart::NiceStep(20, 8), 2.5);
  EXPECT_DOUBLE_EQ(chart::NiceStep(1, 6), 0.2);
  EXPECT_DOUBLE_EQ(chart::NiceStep(4.6, 6), 1);
  EXPECT_DOUBLE_EQ(chart::NiceStep(128000, 6), 25000);
  EXPECT_DOUBLE_EQ(chart::NiceStep(0.003, 6), 0.0005);
}

TEST(ChartTicksTest, TickValuesAreMultiplesOfTheStepUpToTheMaximum) {
  EXPECT_EQ(chart::TickValues(1.0, 0.2),
            (std::vector<double>{0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0}));
  EXPECT_EQ(chart::TickValues(45, 10),
            (std::vector<double>{0, 10, 20, 30, 40}));
  EXPECT_EQ(chart::TickValues(0, 1), (std::vector<double>{0}));
}

TEST(ChartTicksTest, LabelsPrintEveryTickExactly) {
  EXPECT_EQ(chart::StepDecimals(10), 0);
  EXPECT_EQ(chart::StepDecimals(2.5), 1);
  EXPECT_EQ(chart::StepDecimals(0.25), 2);
  EXPECT_EQ(chart::StepDecimals(0.2), 1);
  EXPECT_EQ(chart::Fixed(7.5, chart::StepDecimals(2.5)), "7.5");
}

TEST(ChartTicksTest, DecadesCoverTheRange) {
  int lo = 0, hi = 0;
  chart::DecadeRange(0.03, 250, &lo, &hi);
  EXPECT_EQ(lo, -2);
  EXPECT_EQ(hi, 3);
  chart::DecadeRange(10, 10, &lo, &hi);  // at least one decade
  EXPECT_EQ(lo, 1);
  EXPECT_EQ(hi, 2);
  EXPECT_EQ(chart::DecadeLabel(3), "1000");
  EXPECT_EQ(chart::DecadeLabel(-2), "0.01");
  EXPECT_EQ(chart::DecadeLabel(-5), "1e-5");
}

// Pixels of `area` at least half covered by a line of pure `channel`
// (0 blue, 1 green, 2 red) drawn anti-aliased on white.
int CountColour(const cv::Mat& image, const cv::Rect& area, int channel) {
  int n = 0;
  for (int y = area.y; y < area.y + area.height; ++y) {
    for (int x = area.x; x < area.x + area.width; ++x) {
      const cv::Vec3b p = image.at<cv::Vec3b>(y, x);
      bool match = p[channel] > 120;
      for (int c = 0; c < 3; ++c) match = match && (c == channel || p[c] < 128);
      n += match;
    }
  }
  return n;
}

TEST(LineChartTest, LinearAxesPlaceValuesProportionally) {
  // A horizontal line at y = 0.5 on [0, 1]: half way up the plot area.
  LineSeries s;
  s.name = "half";
  s.colour = cv::Scalar(0, 0, 255);
  s.markers = LineSeries::Markers::kNone;
  s.Add(0, 0.5);
  s.Add(100, 0.5);
  LineChartOptions o;
  o.width = 400;
  o.height = 300;
  o.x_scale = o.y_scale = LineChartOptions::Scale::kLinear;
  o.y_max = 1;
  o.steps = false;
  o.legend_inside = true;
  o.margin_left = 50, o.margin_right = 20, o.margin_top = 30,
  o.margin_bottom = 50;
  const cv::Mat image = DrawLineChart({s}, o);
  ASSERT_EQ(image.rows, 300);
  ASSERT_EQ(image.cols, 400);
  // Plot area rows 30..250: y = 0.5 is row 140 (the legend's key is at
  // row 43, above the rows checked).
  EXPECT_GT(CountColour(image, cv::Rect(60, 137, 300, 7), 2), 250);
  EXPECT_EQ(CountColour(image, cv::Rect(60, 60, 300, 70), 2), 0);
  EXPECT_EQ(CountColour(image, cv::Rect(60, 150, 300, 90), 2), 0);
}

TEST(LineChartTest, PanelsDrawOnlyInsideTheirArea) {
  LineSeries s;
  s.name = "rising";
  s.colour = cv::Scalar(0, 200, 0);
  s.Add(1, 1);
  s.Add(1000, 100);
  LineChartOptions o;  // log axes
  cv::Mat image(300, 800, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawLineChartInto(&image, cv::Rect(400, 0, 400, 300), {s}, o);
  EXPECT_EQ(CountColour(image, cv::Rect(0, 0, 400, 300), 1), 0);
  EXPECT_GT(CountColour(image, cv::Rect(400, 0, 400, 300), 1), 20);
}

}  // namespace
}  // namespace posereg::eval
