#include "src/data/viewpoint_stats.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "src/so3/distance.h"
#include "src/so3/rotation.h"

namespace posereg::data {
namespace {

constexpr char kNoTrainingPose[] = "no training pose";

std::string FormatNumber(double value, int digits) {
  if (std::isnan(value)) return "n/a";
  if (std::isinf(value)) return "inf";
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*f", digits, value);
  return buffer;
}

// A Table 4 Cost1 cell. ComputePoseCoverage stores +inf when a category has
// test poses but no training pose: there is no nearest training pose, so
// the table says so instead of printing a distance (the mean over
// categories, inf as soon as one category has none, likewise).
std::string FormatCost1(double cost1) {
  return std::isinf(cost1) ? kNoTrainingPose : FormatNumber(cost1, 4);
}

nlohmann::json JsonNumber(double value) {
  if (!std::isfinite(value)) return nullptr;
  return value;
}

// Splits a '+' expression and keeps the parts the dataset has.
std::string KeepAvailable(const Dataset& dataset, const std::string& expression,
                          std::vector<std::string>* dropped) {
  std::stringstream parts(expression);
  std::string part, kept;
  while (std::getline(parts, part, '+')) {
    if (part.empty()) continue;
    if (dataset.splits.count(part)) {
      kept += (kept.empty() ? "" : "+") + part;
    } else {
      dropped->push_back(part);
    }
  }
  return kept;
}

}  // namespace

PoseCoverage ComputePoseCoverage(const std::vector<Eigen::Matrix3d>& train,
                                 const std::vector<Eigen::Matrix3d>& test,
                                 double epsilon) {
  PoseCoverage result;
  result.num_train = static_cast<int>(train.size());
  result.num_test = static_cast<int>(test.size());
  result.epsilon = epsilon;
  if (test.empty()) return result;
  if (train.empty()) {
    result.cost1 = std::numeric_limits<double>::infinity();
    result.cost2 = 1;
    result.density = 0;
    return result;
  }
  std::vector<Eigen::Vector4d> train_q(train.size());
  for (size_t j = 0; j < train.size(); ++j) {
    train_q[j] = so3::RotationToQuaternion<double>(train[j]).normalized();
  }
  // d(R_i, R_j) <= epsilon  <=>  |<q_i, q_j>| >= cos(epsilon / 2).
  const double within_dot = std::cos(epsilon / 2);
  double sum_min = 0, sum_density = 0;
  int uncovered = 0;
  for (const Eigen::Matrix3d& R : test) {
    const Eigen::Vector4d q = so3::RotationToQuaternion<double>(R).normalized();
    double best_dot = -1;
    size_t best = 0;
    int within = 0;
    for (size_t j = 0; j < train_q.size(); ++j) {
      const double dot = std::abs(q.dot(train_q[j]));
      if (dot > best_dot) {
        best_dot = dot;
        best = j;
      }
      if (dot >= within_dot) ++within;
    }
    const double min_distance = so3::GeodesicDistance(R, train[best]);
    sum_min += min_distance;
    if (within == 0) ++uncovered;
    sum_density += static_cast<double>(within) / train_q.size();
  }
  const double n = static_cast<double>(test.size());
  result.cost1 = sum_min / n;
  result.cost2 = uncovered / n;
  result.density = sum_density / n;
  return result;
}

CategoryCounts CountPerCategory(const std::vector<ObjectSample>& samples) {
  CategoryCounts counts;
  std::array<std::set<std::string>, 12> images;
  for (const ObjectSample& s : samples) {
    if (s.class_id < 0 || s.class_id >= 12) continue;
    ++counts.objects[s.class_id];
    images[s.class_id].insert(s.source + "/" + s.image_id);
  }
  for (int c = 0; c < 12; ++c) {
    counts.images[c] = static_cast<int>(images[c].size());
  }
  return counts;
}

bool ComputeDatasetStats(const Dataset& dataset, const StatsOptions& options,
                         StatsReport* report, std::string* error) {
  *report = StatsReport();
  report->dataset_root = dataset.root;
  report->epsilon = options.epsilon;
  if (!(options.epsilon > 0) || !std::isfinite(options.epsilon)) {
    *error = "epsilon must be a positive number of radians, got " +
             std::to_string(options.epsilon);
    return false;
  }

  // Table 3.
  report->count_splits = options.count_splits;
  if (report->count_splits.empty()) {
    for (const auto& entry : dataset.splits) {
      if (entry.first.find('_') != std::string::npos) {
        report->count_splits.push_back(entry.first);
      }
    }
  }
  for (const std::string& split : report->count_splits) {
    SampleFilter filter = split == options.test_split ? options.test_filter
                                                      : options.train_filter;
    filter.splits = {split};
    std::vector<ObjectSample> samples;
    if (!ListSamples(dataset, filter, &samples, error)) return false;
    report->counts.push_back(CountPerCategory(samples));
  }

  // Test samples.
  std::string test_split = options.test_split;
  if (options.lenient_splits) {
    std::vector<std::string> dropped;
    test_split = KeepAvailable(dataset, options.test_split, &dropped);
    for (const auto& d : dropped) {
      report->notes.push_back("test split '" + d + "' is not in the dataset");
    }
  }
  report->test_split = test_split;
  if (test_split.empty()) {
    report->notes.push_back("no test split: Table 4 not computed");
    return true;
  }
  SampleFilter test_filter = options.test_filter;
  test_filter.splits = {test_split};
  std::vector<ObjectSample> test_samples;
  if (!ListSamples(dataset, test_filter, &test_samples, error,
                   &report->test_skipped)) {
    return false;
  }
  std::array<std::vector<Eigen::Matrix3d>, 12> test_rotations;
  for (const ObjectSample& s : test_samples) {
    test_rotations[s.class_id].push_back(s.rotation);
  }

  // Table 4.
  for (const std::string& expression : options.train_splits) {
    std::string train_split = expression;
    if (options.lenient_splits) {
      std::vector<std::string> dropped;
      train_split = KeepAvailable(dataset, expression, &dropped);
      for (const auto& d : dropped) {
        report->notes.push_back("training split '" + d +
                                "' is not in the dataset: left out of '" +
                                expression + "'");
      }
      if (train_split.empty()) continue;
    }
    SampleFilter train_filter = options.train_filter;
    train_filter.splits = {train_split};
    std::vector<ObjectSample> train_samples;
    if (!ListSamples(dataset, train_filter, &train_samples, error,
                     &report->train_skipped)) {
      return false;
    }
    if (train_samples.empty()) {
      report->notes.push_back("training split '" + train_split +
                              "' has no objects after the training rules: "
                              "Table 4 has no training pose to compare with");
    }
    std::array<std::vector<Eigen::Matrix3d>, 12> train_rotations;
    for (const ObjectSample& s : train_samples) {
      train_rotations[s.class_id].push_back(s.rotation);
    }
    std::array<PoseCoverage, 12> per_class;
    PoseCoverage mean;
    mean.epsilon = options.epsilon;
    double sum1 = 0, sum2 = 0, sum_density = 0;
    int categories = 0;
    for (int c = 0; c < 12; ++c) {
      per_class[c] = ComputePoseCoverage(train_rotations[c], test_rotations[c],
                                         options.epsilon);
      mean.num_train += per_class[c].num_train;
      mean.num_test += per_class[c].num_test;
      if (per_class[c].num_test > 0) {
        sum1 += per_class[c].cost1;
        sum2 += per_class[c].cost2;
        sum_density += per_class[c].density;
        ++categories;
      }
    }
    if (categories > 0) {
      mean.cost1 = sum1 / categories;
      mean.cost2 = sum2 / categories;
      mean.density = sum_density / categories;
    }
    report->train_splits.push_back(train_split);
    report->coverage.push_back(per_class);
    report->mean_coverage.push_back(mean);
  }
  if (report->train_splits.empty()) {
    report->notes.push_back("no training split: Table 4 not computed");
  }
  return true;
}

std::string FormatStatsMarkdown(const StatsReport& report) {
  std::ostringstream out;
  const auto& classes = Pascal3dClasses();
  out << "# Dataset statistics: " << report.dataset_root << "\n\n";
  if (!report.count_splits.empty()) {
    out << "## Table 3: images (objects) per category and split\n\n"
        << "Test split counted with the V&K test rules, the others with the "
           "training rules.\n\n| category |";
    for (const auto& split : report.count_splits) out << " " << split << " |";
    out << "\n|---|";
    for (size_t i = 0; i < report.count_splits.size(); ++i) out << "---:|";
    out << "\n";
    std::vector<int> image_totals(report.count_splits.size(), 0);
    std::vector<int> object_totals(report.count_splits.size(), 0);
    for (int c = 0; c < 12; ++c) {
      out << "| " << classes[c] << " |";
      for (size_t s = 0; s < report.count_splits.size(); ++s) {
        out << " " << report.counts[s].images[c] << " ("
            << report.counts[s].objects[c] << ") |";
        image_totals[s] += report.counts[s].images[c];
        object_totals[s] += report.counts[s].objects[c];
      }
      out << "\n";
    }
    out << "| **total** |";
    for (size_t s = 0; s < report.count_splits.size(); ++s) {
      out << " " << image_totals[s] << " (" << object_totals[s] << ") |";
    }
    out << "\n\n";
  }
  if (!report.train_splits.empty()) {
    out << "## Table 4: Cost1 (radians) and Cost2 (epsilon = "
        << FormatNumber(report.epsilon, 3) << ") against test split "
        << report.test_split << "\n\n"
        << "Cost1 = mean over test poses of the distance to the nearest "
           "training pose; Cost2 = fraction of test poses with no training "
           "pose within epsilon (reconstructed definitions, see "
           "docs/dataset_layout.md).\n\n| category | test |";
    for (const auto& split : report.train_splits) {
      out << " train " << split << " | Cost1 | Cost2 |";
    }
    out << "\n|---|---:|";
    bool any_without_training_pose = false;
    for (size_t i = 0; i < report.train_splits.size(); ++i) {
      out << "---:|---:|---:|";
    }
    out << "\n";
    for (int c = 0; c < 12; ++c) {
      out << "| " << classes[c] << " | " << report.coverage[0][c].num_test
          << " |";
      for (size_t t = 0; t < report.train_splits.size(); ++t) {
        const PoseCoverage& p = report.coverage[t][c];
        out << " " << p.num_train << " | " << FormatCost1(p.cost1) << " | "
            << FormatNumber(p.cost2, 4) << " |";
        any_without_training_pose |= std::isinf(p.cost1);
      }
      out << "\n";
    }
    out << "| **mean** | " << report.mean_coverage[0].num_test << " |";
    for (size_t t = 0; t < report.train_splits.size(); ++t) {
      const PoseCoverage& p = report.mean_coverage[t];
      out << " " << p.num_train << " | " << FormatCost1(p.cost1) << " | "
          << FormatNumber(p.cost2, 4) << " |";
    }
    out << "\n\n";
    if (any_without_training_pose) {
      out << "Cost1 \"" << kNoTrainingPose
          << "\": the training split has no pose of the category, so no "
             "test pose has a nearest one (and the mean over categories is "
             "undefined); Cost2 is 1 there.\n\n";
    }
  }
  for (const auto& note : report.notes) out << "Note: " << note << "\n";
  if (!report.test_skipped.empty()) {
    out << "\nTest objects left out, by rule:\n\n```\n"
        << report.test_skipped.Summary() << "```\n";
  }
  if (!report.train_skipped.empty()) {
    out << "\nTraining objects left out, by rule (all training splits):\n\n"
           "```\n"
        << report.train_skipped.Summary() << "```\n";
  }
  return out.str();
}

std::string FormatStatsJson(const StatsReport& report) {
  nlohmann::json j;
  const auto& classes = Pascal3dClasses();
  j["dataset"] = report.dataset_root;
  j["epsilon"] = report.epsilon;
  j["cost_definition"] =
      "reconstructed: cost1 = mean_test min_train geodesic distance "
      "(radians); cost2 = fraction of test poses with no training pose "
      "within epsilon; density = mean_test fraction of training poses "
      "within epsilon";
  nlohmann::json table3 = nlohmann::json::object();
  for (size_t s = 0; s < report.count_splits.size(); ++s) {
    nlohmann::json split = nlohmann::json::object();
    for (int c = 0; c < 12; ++c) {
      split[classes[c]] = {{"images", report.counts[s].images[c]},
                           {"objects", report.counts[s].objects[c]}};
    }
    table3[report.count_splits[s]] = split;
  }
  j["table3"] = table3;
  j["test_split"] = report.test_split;
  nlohmann::json table4 = nlohmann::json::array();
  for (size_t t = 0; t < report.train_splits.size(); ++t) {
    nlohmann::json entry;
    entry["train_split"] = report.train_splits[t];
    nlohmann::json per_class = nlohmann::json::object();
    auto coverage_json = [](const PoseCoverage& p) {
      return nlohmann::json{{"num_train", p.num_train},
                            {"num_test", p.num_test},
                            {"cost1", JsonNumber(p.cost1)},
                            {"cost2", JsonNumber(p.cost2)},
                            {"density", JsonNumber(p.density)}};
    };
    for (int c = 0; c < 12; ++c) {
      per_class[classes[c]] = coverage_json(report.coverage[t][c]);
    }
    entry["categories"] = per_class;
    entry["mean"] = coverage_json(report.mean_coverage[t]);
    table4.push_back(entry);
  }
  j["table4"] = table4;
  j["notes"] = report.notes;
  j["test_skipped"] = report.test_skipped.counts();
  j["train_skipped"] = report.train_skipped.counts();
  return j.dump(2) + "\n";
}

}  // namespace posereg::data
