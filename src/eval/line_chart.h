// Line chart of several series, drawn with the pieces of chart.h: grid
// lines with tick labels, a legend, a title and axis titles. Each axis is
// logarithmic (whole decades, e.g. compare's validation MedErr against wall
// time, one curve per solver) or linear from 0 (pretrain's loss and
// accuracy against training images seen).
#ifndef POSEREG_SRC_EVAL_LINE_CHART_H_
#define POSEREG_SRC_EVAL_LINE_CHART_H_

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace posereg::eval {

struct LineSeries {
  enum class Markers { kLast, kEvery, kNone };

  std::string name;
  std::vector<double> x;  // same length as y; on a log axis, points with
  std::vector<double> y;  // x <= 0 or y <= 0 cannot be drawn and are skipped
  // Negative: the palette colour of the series' index.
  cv::Scalar colour = cv::Scalar(-1, -1, -1);
  Markers markers = Markers::kLast;
  bool dashed = false;  // every other segment left out

  void Add(double px, double py) {
    x.push_back(px);
    y.push_back(py);
  }
};

struct LineChartOptions {
  enum class Scale { kLog, kLinear };

  std::string title;
  std::string x_label;
  std::string y_label;  // drawn vertically left of the axis; may be empty
  int width = 960;      // of the image DrawLineChart makes
  int height = 600;
  Scale x_scale = Scale::kLog;
  Scale y_scale = Scale::kLog;
  // Linear axes run from 0 to these; <= 0: the largest value drawn.
  // Values above are drawn at the top.
  double x_max = 0;
  double y_max = 0;
  // Each series is drawn as a staircase (the value holds until the next
  // point), as a best-so-far or last-logged curve should be.
  bool steps = true;
  // The legend right of the plot (in the right margin), or inside it at
  // its right edge, starting legend_top of the plot height from the top.
  bool legend_inside = false;
  double legend_top = 0;
  // Plot area inside the image (or the area DrawLineChartInto is given).
  int margin_left = 80, margin_right = 220, margin_top = 50, margin_bottom = 70;
};

// 8-bit BGR image of options.width x options.height. Log axes cover every
// drawable point, widened to whole decades.
cv::Mat DrawLineChart(const std::vector<LineSeries>& series,
                      const LineChartOptions& options);

// The same chart drawn into `area` of an existing image (a panel of a
// figure); options.width and height are not used.
void DrawLineChartInto(cv::Mat* image, const cv::Rect& area,
                       const std::vector<LineSeries>& series,
                       const LineChartOptions& options);

// The chart as PNG bytes.
bool EncodeLineChartPng(const std::vector<LineSeries>& series,
                        const LineChartOptions& options,
                        std::vector<unsigned char>* png, std::string* error);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_LINE_CHART_H_
