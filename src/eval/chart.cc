#include "src/eval/chart.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace posereg::eval::chart {

cv::Scalar PaletteColour(size_t index) {
  static const cv::Scalar kPalette[] = {
      {180, 119, 31},  {14, 127, 255}, {44, 160, 44},   {40, 39, 214},
      {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127},
      {34, 189, 188},  {207, 190, 23}};
  return kPalette[index % (sizeof(kPalette) / sizeof(kPalette[0]))];
}

std::string Fixed(double value, int decimals) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*f", decimals, value);
  return buffer;
}

cv::Size TextSize(const std::string& text, double scale, int thickness) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, thickness, &baseline);
}

void PutCentred(cv::Mat* image, const std::string& text, int x, int y,
                double scale, int thickness, const cv::Scalar& colour) {
  const cv::Size size = TextSize(text, scale, thickness);
  cv::putText(*image, text, cv::Point(x - size.width / 2, y), kFont, scale,
              colour, thickness, cv::LINE_AA);
}

void PutVertical(cv::Mat* image, const std::string& text, int x, int centre_y,
                 double scale) {
  // Drawn horizontally on a white strip, then rotated.
  int baseline = 0;
  const cv::Size size = cv::getTextSize(text, kFont, scale, 1, &baseline);
  cv::Mat strip(size.height + baseline + 4, size.width + 4, CV_8UC3, kWhite);
  cv::putText(strip, text, {2, size.height + 1}, kFont, scale, kBlack, 1,
              cv::LINE_AA);
  cv::Mat rotated;
  cv::rotate(strip, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
  const int y = centre_y - rotated.rows / 2;
  if (x >= 0 && y >= 0 && y + rotated.rows <= image->rows &&
      x + rotated.cols <= image->cols) {
    rotated.copyTo((*image)(cv::Rect(x, y, rotated.cols, rotated.rows)));
  }
}

double NiceStep(double max_value, int max_ticks) {
  const double raw = max_value / max_ticks;
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  for (double factor : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    if (factor * magnitude >= raw) return factor * magnitude;
  }
  return 10.0 * magnitude;
}

std::vector<double> TickValues(double max_value, double step) {
  std::vector<double> ticks;
  // i * step rather than a running sum, so that ticks do not drift.
  for (int i = 0; i * step <= max_value + 1e-9 * std::max(1.0, max_value);
       ++i) {
    ticks.push_back(i * step);
  }
  return ticks;
}

int StepDecimals(double step) {
  for (int d = 0; d < 6; ++d) {
    const double scaled = step * std::pow(10.0, d);
    if (std::fabs(scaled - std::round(scaled)) < 1e-6 * scaled) return d;
  }
  return 6;
}

void DecadeRange(double min_value, double max_value, int* lo, int* hi) {
  *lo = static_cast<int>(std::floor(std::log10(min_value)));
  *hi = static_cast<int>(std::ceil(std::log10(max_value)));
  if (*hi <= *lo) *hi = *lo + 1;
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

}  // namespace posereg::eval::chart
