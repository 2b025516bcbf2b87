// The drawing pieces every posereg chart shares, with OpenCV primitives
// only: the palette, text placement, axis ticks (linear "nice" steps and
// log decades) and their labels. The charts built on them: the MedErr bar
// chart (plot.h) and the line chart (line_chart.h), which draws compare's
// time-to-accuracy curves (log axes) and pretrain's loss and accuracy
// panels (linear axes).
#ifndef POSEREG_SRC_EVAL_CHART_H_
#define POSEREG_SRC_EVAL_CHART_H_

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

namespace posereg::eval::chart {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kWhite(255, 255, 255);

// Tableau-10 colours in BGR, repeated after ten.
cv::Scalar PaletteColour(size_t index);

// printf("%.*f").
std::string Fixed(double value, int decimals);

cv::Size TextSize(const std::string& text, double scale, int thickness);

// Text centred horizontally on x with its baseline at y.
void PutCentred(cv::Mat* image, const std::string& text, int x, int y,
                double scale, int thickness, const cv::Scalar& colour);

// Text turned by 90 degrees (reading upwards) with its left edge at x and
// its middle at centre_y; left out when it does not fit the image.
void PutVertical(cv::Mat* image, const std::string& text, int x, int centre_y,
                 double scale);

// Linear ticks from 0: the smallest "nice" step (1, 2, 2.5 or 5 times a
// power of ten) that splits [0, max_value] into at most max_ticks
// intervals.
double NiceStep(double max_value, int max_ticks);

// 0, step, 2 step, ... up to max_value (with a little slack for rounding).
std::vector<double> TickValues(double max_value, double step);

// Decimals that print every multiple of `step` exactly (0.25 -> 2, 5 -> 0).
int StepDecimals(double step);

// Whole decades [*lo, *hi] (log10) covering [min_value, max_value] > 0,
// at least one decade wide.
void DecadeRange(double min_value, double max_value, int* lo, int* hi);

// 10^exponent as a label: "1000", "0.01", "1e-5".
std::string DecadeLabel(int exponent);

}  // namespace posereg::eval::chart

#endif  // POSEREG_SRC_EVAL_CHART_H_
