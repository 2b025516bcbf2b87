#include "src/eval/line_chart.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace posereg::eval {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kGrid(225, 225, 225);
const cv::Scalar kMinorGrid(243, 243, 243);

cv::Scalar SeriesColour(size_t k) {
  // Tableau-10 in BGR, as the bar chart.
  static const cv::Scalar kPalette[] = {
      {180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
      {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127},
      {34, 189, 188},  {207, 190, 23}};
  return kPalette[k % (sizeof(kPalette) / sizeof(kPalette[0]))];
}

std::string DecadeLabel(int exponent) {
  char buffer[32];
  if (exponent >= 0 && exponent <= 4) {
    std::snprintf(buffer, sizeof(buffer), "%g", std::pow(10.0, exponent));
  } else if (exponent < 0 && exponent >= -3) {
    std::snprintf(buffer, sizeof(buffer), "%.*f", -exponent,
                  std::pow(10.0, exponent));
  } else {
    std::snprintf(buffer, sizeof(buffer), "1e%d", exponent);
  }
  return buffer;
}

// Whole-decade range [lo, hi] (log10) covering the values.
void DecadeRange(double min_value, double max_value, int* lo, int* hi) {
  *lo = static_cast<int>(std::floor(std::log10(min_value)));
  *hi = static_cast<int>(std::ceil(std::log10(max_value)));
  if (*hi <= *lo) *hi = *lo + 1;
}

}  // namespace

cv::Mat DrawLineChart(const std::vector<LineSeries>& series,
                      const LineChartOptions& options) {
  cv::Mat image(options.height, options.width, CV_8UC3,
                cv::Scalar(255, 255, 255));
  double min_x = std::numeric_limits<double>::infinity(), max_x = 0;
  double min_y = std::numeric_limits<double>::infinity(), max_y = 0;
  for (const LineSeries& s : series) {
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!(s.x[i] > 0) || !(s.y[i] > 0) || !std::isfinite(s.x[i]) ||
          !std::isfinite(s.y[i]))
        continue;
      min_x = std::min(min_x, s.x[i]);
      max_x = std::max(max_x, s.x[i]);
      min_y = std::min(min_y, s.y[i]);
      max_y = std::max(max_y, s.y[i]);
    }
  }
  if (!(max_x > 0)) {  // nothing drawable
    min_x = 1, max_x = 10, min_y = 1, max_y = 10;
  }
  int x_lo, x_hi, y_lo, y_hi;
  DecadeRange(min_x, max_x, &x_lo, &x_hi);
  DecadeRange(min_y, max_y, &y_lo, &y_hi);

  const int left = 80, right = 220, top = 50, bottom = 70;
  const int plot_w = options.width - left - right;
  const int plot_h = options.height - top - bottom;
  auto px = [&](double x) {
    return left + static_cast<int>(std::lround((std::log10(x) - x_lo) /
                                               (x_hi - x_lo) * plot_w));
  };
  auto py = [&](double y) {
    return top + plot_h -
           static_cast<int>(
               std::lround((std::log10(y) - y_lo) / (y_hi - y_lo) * plot_h));
  };
  // Grid: decades with labels, and 2..9 within each decade.
  for (int e = x_lo; e <= x_hi; ++e) {
    for (int m = 2; m <= 9 && e < x_hi; ++m) {
      const int x = px(m * std::pow(10.0, e));
      cv::line(image, {x, top}, {x, top + plot_h}, kMinorGrid, 1);
    }
    const int x = px(std::pow(10.0, e));
    cv::line(image, {x, top}, {x, top + plot_h}, kGrid, 1);
    const std::string label = DecadeLabel(e);
    int baseline = 0;
    const cv::Size size = cv::getTextSize(label, kFont, 0.45, 1, &baseline);
    cv::putText(image, label, {x - size.width / 2, top + plot_h + 20}, kFont,
                0.45, kBlack, 1, cv::LINE_AA);
  }
  for (int e = y_lo; e <= y_hi; ++e) {
    for (int m = 2; m <= 9 && e < y_hi; ++m) {
      const int y = py(m * std::pow(10.0, e));
      cv::line(image, {left, y}, {left + plot_w, y}, kMinorGrid, 1);
    }
    const int y = py(std::pow(10.0, e));
    cv::line(image, {left, y}, {left + plot_w, y}, kGrid, 1);
    const std::string label = DecadeLabel(e);
    int baseline = 0;
    const cv::Size size = cv::getTextSize(label, kFont, 0.45, 1, &baseline);
    cv::putText(image, label, {left - 8 - size.width, y + 5}, kFont, 0.45,
                kBlack, 1, cv::LINE_AA);
  }
  cv::rectangle(image, {left, top}, {left + plot_w, top + plot_h}, kBlack, 1);

  for (size_t k = 0; k < series.size(); ++k) {
    const LineSeries& s = series[k];
    std::vector<cv::Point> points;
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!(s.x[i] > 0) || !(s.y[i] > 0) || !std::isfinite(s.x[i]) ||
          !std::isfinite(s.y[i]))
        continue;
      const cv::Point p(px(s.x[i]), py(s.y[i]));
      if (options.steps && !points.empty())
        points.emplace_back(p.x, points.back().y);
      points.push_back(p);
    }
    const cv::Scalar colour = SeriesColour(k);
    if (points.size() >= 2) {
      cv::polylines(image, points, false, colour, 2, cv::LINE_AA);
    }
    if (!points.empty())
      cv::circle(image, points.back(), 4, colour, cv::FILLED, cv::LINE_AA);
    // Legend entry.
    const int ly = top + 20 + static_cast<int>(k) * 24;
    cv::line(image, {left + plot_w + 15, ly - 5}, {left + plot_w + 45, ly - 5},
             colour, 3, cv::LINE_AA);
    cv::putText(image, s.name, {left + plot_w + 52, ly}, kFont, 0.5, kBlack, 1,
                cv::LINE_AA);
  }
  cv::putText(image, options.title, {left, 30}, kFont, 0.65, kBlack, 1,
              cv::LINE_AA);
  {
    int baseline = 0;
    const cv::Size size =
        cv::getTextSize(options.x_label, kFont, 0.5, 1, &baseline);
    cv::putText(image, options.x_label,
                {left + plot_w / 2 - size.width / 2, options.height - 20},
                kFont, 0.5, kBlack, 1, cv::LINE_AA);
  }
  {
    // Vertical y label: draw horizontally, rotate, paste.
    int baseline = 0;
    const cv::Size size =
        cv::getTextSize(options.y_label, kFont, 0.5, 1, &baseline);
    cv::Mat text(size.height + baseline + 4, size.width + 4, CV_8UC3,
                 cv::Scalar(255, 255, 255));
    cv::putText(text, options.y_label, {2, size.height + 1}, kFont, 0.5, kBlack,
                1, cv::LINE_AA);
    cv::Mat rotated;
    cv::rotate(text, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int x = 12, y = top + plot_h / 2 - rotated.rows / 2;
    if (y >= 0 && y + rotated.rows <= image.rows &&
        x + rotated.cols <= image.cols) {
      rotated.copyTo(image(cv::Rect(x, y, rotated.cols, rotated.rows)));
    }
  }
  return image;
}

bool EncodeLineChartPng(const std::vector<LineSeries>& series,
                        const LineChartOptions& options,
                        std::vector<unsigned char>* png, std::string* error) {
  const cv::Mat image = DrawLineChart(series, options);
  if (!cv::imencode(".png", image, *png)) {
    *error = "cannot encode the line chart as PNG";
    return false;
  }
  return true;
}

}  // namespace posereg::eval
