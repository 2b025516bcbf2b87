#include "src/eval/metrics.h"

#include <glog/logging.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <sstream>
#include <unordered_map>

#include "src/so3/distance.h"

namespace posereg::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string Where(const SourceLocation& source) {
  if (source.file.empty()) return "";
  std::ostringstream out;
  out << source.file;
  if (source.line > 0) out << ":" << source.line;
  out << ": ";
  return out.str();
}

}  // namespace

double GeodesicErrorDegrees(const so3::Mat3<double>& R1,
                            const so3::Mat3<double>& R2) {
  return so3::RadToDeg(so3::GeodesicDistance(R1, R2));
}

double Median(std::vector<double> values) {
  if (values.empty()) return kNaN;
  const size_t n = values.size();
  const size_t upper = n / 2;
  std::nth_element(values.begin(), values.begin() + upper, values.end());
  const double upper_value = values[upper];
  if (n % 2 == 1) return upper_value;
  // The lower middle value is the largest of the elements before `upper`.
  const double lower_value =
      *std::max_element(values.begin(), values.begin() + upper);
  return 0.5 * (lower_value + upper_value);
}

bool WithinAccuracyThreshold(double error_degrees) {
  return error_degrees <=
         kAccuracyThresholdDegrees + kThresholdToleranceDegrees;
}

double MeanMedianError(const std::vector<std::vector<double>>& errors_deg) {
  double sum = 0;
  int present = 0;
  for (const std::vector<double>& e : errors_deg) {
    if (e.empty()) continue;
    sum += Median(e);
    ++present;
  }
  return present ? sum / present : kNaN;
}

PairedImprovement PairedMedianErrorImprovement(
    const std::vector<std::vector<double>>& before,
    const std::vector<std::vector<double>>& after, int resamples,
    uint64_t seed) {
  CHECK_EQ(before.size(), after.size());
  for (size_t c = 0; c < before.size(); ++c)
    CHECK_EQ(before[c].size(), after[c].size()) << "category " << c;
  PairedImprovement out;
  out.improvement = MeanMedianError(before) - MeanMedianError(after);
  if (resamples < 2) return out;
  std::mt19937_64 rng(seed);
  std::vector<std::vector<double>> draw_before(before.size()),
      draw_after(after.size());
  double sum = 0, sum_sq = 0;
  for (int r = 0; r < resamples; ++r) {
    for (size_t c = 0; c < before.size(); ++c) {
      const size_t n = before[c].size();
      draw_before[c].resize(n);
      draw_after[c].resize(n);
      if (n == 0) continue;
      std::uniform_int_distribution<size_t> pick(0, n - 1);
      for (size_t k = 0; k < n; ++k) {
        const size_t i = pick(rng);
        draw_before[c][k] = before[c][i];
        draw_after[c][k] = after[c][i];
      }
    }
    const double d = MeanMedianError(draw_before) - MeanMedianError(draw_after);
    sum += d;
    sum_sq += d * d;
  }
  const double mean = sum / resamples;
  out.standard_error = std::sqrt(
      std::max(0.0, (sum_sq - resamples * mean * mean) / (resamples - 1)));
  return out;
}

std::vector<std::vector<double>> ErrorsByCategory(const EvalReport& report) {
  std::vector<std::vector<double>> errors(kNumCategories);
  for (const SampleError& sample : report.samples) {
    errors.at(sample.class_id).push_back(sample.error_deg);
  }
  return errors;
}

CategoryMetrics ComputeCategoryMetrics(const std::vector<double>& errors_deg) {
  CategoryMetrics metrics;
  metrics.count = static_cast<int>(errors_deg.size());
  if (errors_deg.empty()) {
    metrics.median_error_deg = kNaN;
    metrics.accuracy = kNaN;
    metrics.accuracy_pi18 = kNaN;
    return metrics;
  }
  metrics.median_error_deg = Median(errors_deg);
  // The fraction of errors within a threshold (degrees), with the shared
  // tolerance for angles computed to rounding exactly at it.
  auto fraction_within = [&](double threshold) {
    const auto within = std::count_if(
        errors_deg.begin(), errors_deg.end(), [threshold](double error) {
          return error <= threshold + kThresholdToleranceDegrees;
        });
    return static_cast<double>(within) / static_cast<double>(errors_deg.size());
  };
  metrics.accuracy = fraction_within(kAccuracyThresholdDegrees);
  metrics.accuracy_pi18 = fraction_within(kFineAccuracyThresholdDegrees);
  return metrics;
}

std::optional<std::string> CheckPredictionsMatch(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth) {
  auto valid_class = [](int id) { return id >= 0 && id < kNumCategories; };
  std::unordered_map<std::string, size_t> gt_index;
  for (size_t i = 0; i < ground_truth.size(); ++i) {
    const PoseGroundTruth& gt = ground_truth[i];
    if (!valid_class(gt.class_id)) {
      return Where(gt.source) + "field 'class': sample '" + gt.sample_id +
             "' has invalid class id " + std::to_string(gt.class_id);
    }
    auto [it, inserted] = gt_index.emplace(gt.sample_id, i);
    if (!inserted) {
      return Where(gt.source) + "field 'sample_id': duplicate sample '" +
             gt.sample_id + "' (first at " +
             Where(ground_truth[it->second].source) + "index " +
             std::to_string(it->second) + ")";
    }
  }
  std::unordered_map<std::string, size_t> prediction_index;
  for (size_t i = 0; i < predictions.size(); ++i) {
    const PosePrediction& p = predictions[i];
    if (!valid_class(p.class_id)) {
      return Where(p.source) + "field 'class': sample '" + p.sample_id +
             "' has invalid class id " + std::to_string(p.class_id);
    }
    auto [it, inserted] = prediction_index.emplace(p.sample_id, i);
    if (!inserted) {
      return Where(p.source) + "field 'sample_id': duplicate sample '" +
             p.sample_id + "' (first at " +
             Where(predictions[it->second].source) + "index " +
             std::to_string(it->second) + ")";
    }
    auto gt = gt_index.find(p.sample_id);
    if (gt == gt_index.end()) {
      return Where(p.source) + "field 'sample_id': prediction for sample '" +
             p.sample_id + "' which is not in the ground truth";
    }
    const PoseGroundTruth& truth = ground_truth[gt->second];
    if (truth.class_id != p.class_id) {
      return Where(p.source) + "field 'class': sample '" + p.sample_id +
             "' has class id " + std::to_string(p.class_id) +
             " but the ground truth (" + Where(truth.source) + "index " +
             std::to_string(gt->second) + ") has class id " +
             std::to_string(truth.class_id);
    }
  }
  for (const PoseGroundTruth& gt : ground_truth) {
    if (prediction_index.count(gt.sample_id) == 0) {
      return Where(gt.source) + "field 'sample_id': ground-truth sample '" +
             gt.sample_id + "' has no prediction";
    }
  }
  return std::nullopt;
}

std::vector<const PosePrediction*> PredictionsInGroundTruthOrder(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth) {
  const std::optional<std::string> problem =
      CheckPredictionsMatch(predictions, ground_truth);
  CHECK(!problem.has_value()) << *problem;
  std::unordered_map<std::string, const PosePrediction*> by_id;
  by_id.reserve(predictions.size());
  for (const PosePrediction& p : predictions) by_id[p.sample_id] = &p;
  std::vector<const PosePrediction*> ordered;
  ordered.reserve(ground_truth.size());
  for (const PoseGroundTruth& gt : ground_truth)
    ordered.push_back(by_id.at(gt.sample_id));
  return ordered;
}

EvalReport EvaluatePredictions(
    const std::vector<PosePrediction>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth) {
  const std::vector<const PosePrediction*> matched =
      PredictionsInGroundTruthOrder(predictions, ground_truth);
  EvalReport report;
  report.samples.reserve(ground_truth.size());
  std::array<std::vector<double>, kNumCategories> errors;
  for (size_t i = 0; i < ground_truth.size(); ++i) {
    const PoseGroundTruth& gt = ground_truth[i];
    const PosePrediction& p = *matched[i];
    SampleError sample;
    sample.sample_id = gt.sample_id;
    sample.class_id = gt.class_id;
    sample.error_deg = GeodesicErrorDegrees(gt.rotation, p.rotation);
    errors[gt.class_id].push_back(sample.error_deg);
    report.samples.push_back(std::move(sample));
  }

  double sum_median = 0, sum_accuracy = 0, sum_fine = 0;
  for (int c = 0; c < kNumCategories; ++c) {
    if (errors[c].empty()) continue;
    report.categories[c] = ComputeCategoryMetrics(errors[c]);
    sum_median += report.categories[c]->median_error_deg;
    sum_accuracy += report.categories[c]->accuracy;
    sum_fine += report.categories[c]->accuracy_pi18;
    ++report.num_categories_present;
  }
  if (report.num_categories_present == 0) {
    report.mean_median_error_deg = kNaN;
    report.mean_accuracy = kNaN;
    report.mean_accuracy_pi18 = kNaN;
  } else {
    report.mean_median_error_deg = sum_median / report.num_categories_present;
    report.mean_accuracy = sum_accuracy / report.num_categories_present;
    report.mean_accuracy_pi18 = sum_fine / report.num_categories_present;
  }
  return report;
}

}  // namespace posereg::eval
