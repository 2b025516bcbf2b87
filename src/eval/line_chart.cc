#include "src/eval/line_chart.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "src/eval/chart.h"

namespace posereg::eval {
namespace {

using chart::kBlack;
using chart::kFont;
const cv::Scalar kGrid(225, 225, 225);
const cv::Scalar kMinorGrid(243, 243, 243);

// One axis: values to pixels, and its ticks.
class Axis {
 public:
  struct Tick {
    double value;
    bool major;  // major ticks have a label and a darker grid line
    std::string label;
  };

  // Log: the decades covering [min_value, max_value]; linear: [0, max].
  Axis(LineChartOptions::Scale scale, double min_value, double max_value,
       int pixel_lo, int pixel_hi)
      : log_(scale == LineChartOptions::Scale::kLog),
        pixel_lo_(pixel_lo),
        pixel_hi_(pixel_hi) {
    if (log_) {
      int lo, hi;
      chart::DecadeRange(min_value, max_value, &lo, &hi);
      lo_ = lo, hi_ = hi;
    } else {
      lo_ = 0;
      hi_ = max_value > 0 ? max_value : 1;
    }
  }

  bool Drawable(double v) const { return std::isfinite(v) && (!log_ || v > 0); }

  int Pixel(double v) const {
    const double t = log_ ? (std::log10(v) - lo_) / (hi_ - lo_)
                          : std::clamp(v, lo_, hi_) / hi_;
    return pixel_lo_ +
           static_cast<int>(std::lround(t * (pixel_hi_ - pixel_lo_)));
  }

  std::vector<Tick> Ticks() const {
    std::vector<Tick> ticks;
    if (log_) {
      for (int e = static_cast<int>(lo_); e <= static_cast<int>(hi_); ++e) {
        for (int m = 2; m <= 9 && e < hi_; ++m)
          ticks.push_back({m * std::pow(10.0, e), false, ""});
        ticks.push_back({std::pow(10.0, e), true, chart::DecadeLabel(e)});
      }
      return ticks;
    }
    const double step = chart::NiceStep(hi_, 6);
    // Thousands as "k": image counts in the hundreds of thousands.
    const bool thousands = step >= 1000;
    const int decimals = chart::StepDecimals(thousands ? step / 1000 : step);
    for (double v : chart::TickValues(hi_, step)) {
      ticks.push_back({v, true,
                       thousands ? chart::Fixed(v / 1000, decimals) + "k"
                                 : chart::Fixed(v, decimals)});
    }
    return ticks;
  }

 private:
  bool log_;
  double lo_ = 0, hi_ = 1;  // log: decade exponents
  int pixel_lo_, pixel_hi_;
};

}  // namespace

void DrawLineChartInto(cv::Mat* image, const cv::Rect& area,
                       const std::vector<LineSeries>& series,
                       const LineChartOptions& options) {
  const bool x_log = options.x_scale == LineChartOptions::Scale::kLog;
  const bool y_log = options.y_scale == LineChartOptions::Scale::kLog;
  // The range of what can be drawn.
  double min_x = std::numeric_limits<double>::infinity(), max_x = 0;
  double min_y = std::numeric_limits<double>::infinity(), max_y = 0;
  bool any = false;
  for (const LineSeries& s : series) {
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i]) ||
          (x_log && !(s.x[i] > 0)) || (y_log && !(s.y[i] > 0)))
        continue;
      any = true;
      min_x = std::min(min_x, s.x[i]);
      max_x = std::max(max_x, s.x[i]);
      min_y = std::min(min_y, s.y[i]);
      max_y = std::max(max_y, s.y[i]);
    }
  }
  if (!any) min_x = 1, max_x = 10, min_y = 1, max_y = 10;
  if (!x_log && options.x_max > 0) max_x = options.x_max;
  if (!y_log && options.y_max > 0) max_y = options.y_max;

  const int left = area.x + options.margin_left;
  const int right = area.x + area.width - options.margin_right;
  const int top = area.y + options.margin_top;
  const int bottom = area.y + area.height - options.margin_bottom;
  const Axis x_axis(options.x_scale, min_x, max_x, left, right);
  const Axis y_axis(options.y_scale, min_y, max_y, bottom, top);

  // Grid and tick labels.
  for (const Axis::Tick& t : x_axis.Ticks()) {
    const int x = x_axis.Pixel(t.value);
    cv::line(*image, {x, top}, {x, bottom}, t.major ? kGrid : kMinorGrid, 1);
    if (t.major) {
      chart::PutCentred(image, t.label, x, bottom + 20, 0.45, 1, kBlack);
    }
  }
  for (const Axis::Tick& t : y_axis.Ticks()) {
    const int y = y_axis.Pixel(t.value);
    cv::line(*image, {left, y}, {right, y}, t.major ? kGrid : kMinorGrid, 1);
    if (t.major) {
      const cv::Size size = chart::TextSize(t.label, 0.45, 1);
      cv::putText(*image, t.label, {left - 8 - size.width, y + 5}, kFont, 0.45,
                  kBlack, 1, cv::LINE_AA);
    }
  }
  cv::rectangle(*image, {left, top}, {right, bottom}, kBlack, 1);

  int legend_y =
      top + (options.legend_inside
                 ? 18 + static_cast<int>(options.legend_top * (bottom - top))
                 : 20);
  for (size_t k = 0; k < series.size(); ++k) {
    const LineSeries& s = series[k];
    std::vector<cv::Point> points;
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!x_axis.Drawable(s.x[i]) || !y_axis.Drawable(s.y[i])) continue;
      const cv::Point p(x_axis.Pixel(s.x[i]), y_axis.Pixel(s.y[i]));
      if (options.steps && !points.empty())
        points.emplace_back(p.x, points.back().y);
      points.push_back(p);
    }
    const cv::Scalar colour =
        s.colour[0] < 0 ? chart::PaletteColour(k) : s.colour;
    for (size_t i = 1; i < points.size(); ++i) {
      if (s.dashed && i % 2 == 0) continue;
      cv::line(*image, points[i - 1], points[i], colour, 2, cv::LINE_AA);
    }
    if (s.markers == LineSeries::Markers::kEvery) {
      for (const cv::Point& p : points)
        cv::circle(*image, p, 4, colour, cv::FILLED, cv::LINE_AA);
    } else if (s.markers == LineSeries::Markers::kLast && !points.empty()) {
      cv::circle(*image, points.back(), 4, colour, cv::FILLED, cv::LINE_AA);
    }
    // Legend entry: a stroke of the colour, then the name.
    const int key_x = options.legend_inside ? right - 210 : right + 15;
    cv::line(*image, {key_x, legend_y - 5}, {key_x + 28, legend_y - 5}, colour,
             3, cv::LINE_AA);
    cv::putText(*image, s.name, {key_x + 36, legend_y}, kFont, 0.5, kBlack, 1,
                cv::LINE_AA);
    legend_y += options.legend_inside ? 20 : 24;
  }
  cv::putText(*image, options.title, {left, top - 20}, kFont, 0.65, kBlack, 1,
              cv::LINE_AA);
  // Below the tick labels (at bottom + 20).
  chart::PutCentred(image, options.x_label, (left + right) / 2,
                    std::min(bottom + 44, area.y + area.height - 6), 0.5, 1,
                    kBlack);
  if (!options.y_label.empty()) {
    chart::PutVertical(image, options.y_label, area.x + 12, (top + bottom) / 2,
                       0.5);
  }
}

cv::Mat DrawLineChart(const std::vector<LineSeries>& series,
                      const LineChartOptions& options) {
  cv::Mat image(options.height, options.width, CV_8UC3, chart::kWhite);
  DrawLineChartInto(&image, cv::Rect(0, 0, options.width, options.height),
                    series, options);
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
