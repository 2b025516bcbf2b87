// DrawPretrainCurves and WritePretrainCurves of pretrainer.h: the training
// curves, drawn by the one line chart (src/eval/line_chart.h).
#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include "src/eval/line_chart.h"
#include "src/train/pretrainer.h"
#include "src/util/atomic_file.h"

namespace posereg::train {

cv::Mat DrawPretrainCurves(const std::vector<PretrainEpochStats>& epochs,
                           const std::vector<PretrainStepLog>& steps,
                           const PretrainOptions& options) {
  using Markers = eval::LineSeries::Markers;
  const cv::Scalar blue(180, 119, 31), red(40, 39, 214), green(44, 160, 44),
      grey(150, 150, 150);
  const int batch_size = options.batch_size;
  const double chance_accuracy = PretrainChanceAccuracy(options);
  double x_max = 1,
         loss_max = std::max(PretrainUniformLoss(options), 0.7) * 1.1;
  eval::LineSeries train_loss{
      "train (window mean)", {}, {}, blue, Markers::kNone};
  eval::LineSeries train_acc = train_loss;
  for (const auto& s : steps) {
    const double images = double(s.step) * batch_size;
    train_loss.Add(images, s.loss);
    train_acc.Add(images, s.accuracy);
    x_max = std::max(x_max, images);
    loss_max = std::max(loss_max, s.loss * 1.05);
  }
  eval::LineSeries val_loss{"held-out", {}, {}, red, Markers::kEvery};
  eval::LineSeries val_acc = val_loss;
  eval::LineSeries val_category{
      "held-out category", {}, {}, green, Markers::kEvery};
  for (const auto& e : epochs) {
    const double images = double(e.steps) * batch_size;
    val_loss.Add(images, e.val_loss);
    val_acc.Add(images, e.val_accuracy);
    val_category.Add(images, e.val_category_accuracy);
    x_max = std::max(x_max, images);
  }
  const eval::LineSeries chance{"chance",
                                {0, x_max},
                                {chance_accuracy, chance_accuracy},
                                grey,
                                Markers::kNone};
  std::vector<eval::LineSeries> accuracy = {train_acc, val_acc};
  if (options.target != PretrainTarget::kCategory)
    accuracy.push_back(val_category);
  accuracy.push_back(chance);

  // Two panels side by side, linear axes from 0.
  eval::LineChartOptions panel;
  panel.x_label = "training images seen";
  panel.x_scale = panel.y_scale = eval::LineChartOptions::Scale::kLinear;
  panel.x_max = x_max;
  panel.steps = false;
  panel.legend_inside = true;
  panel.margin_left = 64, panel.margin_right = 16, panel.margin_top = 40,
  panel.margin_bottom = 50;
  cv::Mat image(440, 1200, CV_8UC3, cv::Scalar(255, 255, 255));
  panel.title = "softmax cross-entropy loss";
  panel.y_max = loss_max;
  eval::DrawLineChartInto(&image, cv::Rect(0, 0, 600, 440),
                          {train_loss, val_loss}, panel);
  panel.title = PretrainAccuracyName(options);
  panel.y_max = 1.0;
  panel.legend_top = 0.36;  // below the rising curves
  eval::DrawLineChartInto(&image, cv::Rect(600, 0, 600, 440), accuracy, panel);
  return image;
}

bool WritePretrainCurves(const std::string& path,
                         const std::vector<PretrainEpochStats>& epochs,
                         const std::vector<PretrainStepLog>& steps,
                         const PretrainOptions& options, std::string* error) {
  std::vector<uchar> png;
  if (!cv::imencode(".png", DrawPretrainCurves(epochs, steps, options), png)) {
    *error = path + ": cannot encode the PNG";
    return false;
  }
  return util::WriteFileAtomically(path, std::string(png.begin(), png.end()),
                                   error);
}

}  // namespace posereg::train
