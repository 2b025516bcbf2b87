#include "src/eval/plot.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "src/eval/chart.h"

namespace posereg::eval {
namespace {

using chart::Fixed;
using chart::kBlack;
using chart::kFont;
using chart::kWhite;
using chart::PaletteColour;
using chart::PutCentred;
using chart::TextSize;
const cv::Scalar kGrid(220, 220, 220);

}  // namespace

cv::Mat DrawMedianErrorChart(const std::vector<NamedReport>& runs) {
  const int num_groups = kNumCategories + 1;  // 12 categories + mean
  const int num_runs = std::max<int>(1, static_cast<int>(runs.size()));
  const bool show_values = runs.size() <= 4;
  const int bar_width = show_values ? (num_runs == 1 ? 34 : 24) : 12;
  const int group_width = std::max(70, num_runs * bar_width + 22);

  // Legend height depends on the number of runs (one line each).
  const int legend_line = 24;
  const int left = 86, right = 24, top = 56;
  const int plot_height = 380;
  const int legend_top_gap = 58;
  const int bottom = legend_top_gap + num_runs * legend_line + 16;
  const int width = left + num_groups * group_width + right;
  const int height = top + plot_height + bottom;
  cv::Mat image(height, width, CV_8UC3, kWhite);

  bool any_partial = false;
  double max_value = 0;
  for (const NamedReport& run : runs) {
    any_partial = any_partial || !run.report.AllCategoriesPresent();
    for (const auto& category : run.report.categories) {
      if (category.has_value() && std::isfinite(category->median_error_deg)) {
        max_value = std::max(max_value, category->median_error_deg);
      }
    }
  }
  if (!(max_value > 0)) max_value = 1;
  const double step = chart::NiceStep(max_value, 8);
  const double axis_max = step * std::ceil(max_value / step * 1.0001 + 0.15);
  auto y_of = [&](double value) {
    return top + plot_height -
           static_cast<int>(std::lround(value / axis_max * plot_height));
  };

  // Title.
  PutCentred(&image, "Median geodesic error per category (MedErr, degrees)",
             width / 2, 34, 0.75, 2, kBlack);

  // Horizontal grid lines and y tick labels.
  const int plot_left = left, plot_right = width - right;
  for (double tick : chart::TickValues(axis_max, step)) {
    const int y = y_of(tick);
    cv::line(image, {plot_left, y}, {plot_right, y}, kGrid, 1);
    const std::string label = Fixed(tick, chart::StepDecimals(step));
    const cv::Size size = TextSize(label, 0.5, 1);
    cv::putText(image, label, {plot_left - 8 - size.width, y + size.height / 2},
                kFont, 0.5, kBlack, 1, cv::LINE_AA);
  }

  chart::PutVertical(&image, "MedErr (degrees)", 8, top + plot_height / 2, 0.6);

  // Bars.
  const std::vector<std::string>& names = ShortCategoryNames();
  const int bars_width = num_runs * bar_width;
  for (int g = 0; g < num_groups; ++g) {
    const int group_x = plot_left + g * group_width;
    const int first_bar_x = group_x + (group_width - bars_width) / 2;
    if (g == kNumCategories) {
      // Separate the mean from the categories.
      cv::line(image, {group_x, top}, {group_x, top + plot_height},
               cv::Scalar(160, 160, 160), 1, cv::LINE_AA);
    }
    for (size_t r = 0; r < runs.size(); ++r) {
      const EvalReport& report = runs[r].report;
      double value;
      if (g == kNumCategories) {
        value = report.mean_median_error_deg;
      } else if (report.categories[g].has_value()) {
        value = report.categories[g]->median_error_deg;
      } else {
        // No samples of this category in this run: a dash instead of a bar.
        PutCentred(
            &image, "-",
            first_bar_x + static_cast<int>(r) * bar_width + bar_width / 2,
            y_of(0) - 4, 0.5, 1, kBlack);
        continue;
      }
      if (!std::isfinite(value)) continue;
      const int x0 = first_bar_x + static_cast<int>(r) * bar_width;
      const int y0 = y_of(value);
      cv::rectangle(image, {x0 + 1, y0}, {x0 + bar_width - 2, y_of(0)},
                    PaletteColour(r), cv::FILLED);
      if (show_values) {
        PutCentred(&image, Fixed(value, 1), x0 + bar_width / 2, y0 - 4,
                   num_runs == 1 ? 0.42 : 0.33, 1, kBlack);
      }
    }
    std::string label = g == kNumCategories ? "mean" : names[g];
    if (g == kNumCategories && any_partial) label += "*";
    PutCentred(&image, label, group_x + group_width / 2, top + plot_height + 22,
               0.55, 1, kBlack);
  }

  // Axes.
  cv::line(image, {plot_left, top}, {plot_left, y_of(0)}, kBlack, 1);
  cv::line(image, {plot_left, y_of(0)}, {plot_right, y_of(0)}, kBlack, 1);
  PutCentred(&image, "category", plot_left + (plot_right - plot_left) / 2,
             top + plot_height + 46, 0.6, 1, kBlack);

  // Legend below the axis label, one run per line.
  int legend_y = top + plot_height + legend_top_gap;
  for (size_t r = 0; r < runs.size(); ++r) {
    const int x = plot_left + 10;
    cv::rectangle(image, {x, legend_y + 4}, {x + 26, legend_y + 18},
                  PaletteColour(r), cv::FILLED);
    std::string text = runs[r].name;
    if (std::isfinite(runs[r].report.mean_median_error_deg)) {
      text += "  (mean MedErr " +
              Fixed(runs[r].report.mean_median_error_deg, 1) +
              (runs[r].report.AllCategoriesPresent() ? "" : "*") + ")";
    }
    cv::putText(image, text, {x + 36, legend_y + 17}, kFont, 0.55, kBlack, 1,
                cv::LINE_AA);
    legend_y += legend_line;
  }
  if (any_partial) {
    const std::string note = "* mean over the categories present only";
    const cv::Size size = TextSize(note, 0.45, 1);
    cv::putText(image, note, {plot_right - size.width, height - 10}, kFont,
                0.45, kBlack, 1, cv::LINE_AA);
  }
  return image;
}

bool EncodeMedianErrorChartPng(const std::vector<NamedReport>& runs,
                               std::vector<unsigned char>* png,
                               std::string* error) {
  const cv::Mat image = DrawMedianErrorChart(runs);
  if (!cv::imencode(".png", image, *png)) {
    *error = "OpenCV could not encode the median-error chart as PNG";
    return false;
  }
  return true;
}

}  // namespace posereg::eval
