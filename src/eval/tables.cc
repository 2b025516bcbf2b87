#include "src/eval/tables.h"

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "src/data/pascal3d_types.h"
#include "src/util/csv.h"

namespace posereg::eval {
namespace {

enum class Metric { kMedErr, kAccuracy, kAccuracyPi18 };
constexpr Metric kMetrics[] = {Metric::kMedErr, Metric::kAccuracy,
                               Metric::kAccuracyPi18};

// The metric's name in the CSV and JSON tables.
const char* MetricName(Metric metric) {
  switch (metric) {
    case Metric::kMedErr:
      return "MedErr";
    case Metric::kAccuracy:
      return "Acc@pi/6";
    case Metric::kAccuracyPi18:
      return "Acc@pi/18";
  }
  return "?";
}

std::string Format(double value, int decimals) {
  return util::StrFormat("%.*f", decimals, value);
}

// The value of one table cell: category c (0..11) or the mean (c == 12);
// NaN when the category has no samples.
double Cell(const EvalReport& report, Metric metric, int c) {
  if (c == kNumCategories) {
    switch (metric) {
      case Metric::kMedErr:
        return report.mean_median_error_deg;
      case Metric::kAccuracy:
        return report.mean_accuracy;
      case Metric::kAccuracyPi18:
        return report.mean_accuracy_pi18;
    }
  }
  // (categories has kNumCategories entries: index it only below that.)
  const auto& category = report.categories[c];
  if (!category.has_value()) return std::nan("");
  switch (metric) {
    case Metric::kMedErr:
      return category->median_error_deg;
    case Metric::kAccuracy:
      return category->accuracy;
    case Metric::kAccuracyPi18:
      return category->accuracy_pi18;
  }
  return std::nan("");
}

// Markdown cells may not contain '|'.
std::string MarkdownEscape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '|') out += '\\';
    out += c;
  }
  return out;
}

// One row of a Markdown table: the run, the 12 category cells and the mean
// (NaN shown as "-"), whether the mean is over fewer than the 12 categories
// (shown "*"), and the cells of any extra columns after the mean.
struct MarkdownRow {
  std::string run;
  std::array<double, kNumCategories + 1> values;
  bool partial_mean = false;
  std::vector<std::string> extra;
};

// | run | aero | ... | tv | mean | <extra columns> |, numbers with
// `decimals` decimals after multiplying by `scale`.
void WriteMarkdownTable(const std::vector<MarkdownRow>& rows, int decimals,
                        double scale,
                        const std::vector<std::string>& extra_columns,
                        std::ostringstream* out) {
  *out << "| run |";
  for (const std::string& name : ShortCategoryNames())
    *out << " " << name << " |";
  *out << " mean |";
  for (const std::string& name : extra_columns) *out << " " << name << " |";
  *out << "\n|---|";
  for (size_t c = 0; c <= kNumCategories + extra_columns.size(); ++c)
    *out << "---:|";
  *out << "\n";
  for (const MarkdownRow& row : rows) {
    *out << "| " << MarkdownEscape(row.run) << " |";
    for (int c = 0; c <= kNumCategories; ++c) {
      const double value = row.values[c];
      *out << " "
           << (std::isnan(value) ? "-" : Format(scale * value, decimals));
      if (c == kNumCategories && row.partial_mean) *out << "*";
      *out << " |";
    }
    for (const std::string& cell : row.extra) *out << " " << cell << " |";
    *out << "\n";
  }
}

void MarkdownTable(const std::vector<NamedReport>& runs, Metric metric,
                   std::ostringstream* out) {
  std::vector<MarkdownRow> rows;
  for (const NamedReport& run : runs) {
    MarkdownRow row;
    row.run = run.name;
    for (int c = 0; c <= kNumCategories; ++c) {
      row.values[c] = Cell(run.report, metric, c);
    }
    row.partial_mean = !run.report.AllCategoriesPresent();
    rows.push_back(row);
  }
  WriteMarkdownTable(rows, metric == Metric::kMedErr ? 1 : 2, 1.0, {}, out);
}

nlohmann::json JsonNumber(double value) {
  if (std::isnan(value)) return nullptr;
  return value;
}

// {class name: to_json(category) or null} over the 12 categories.
template <typename Category, typename ToJson>
nlohmann::json PerCategoryJson(
    const std::array<std::optional<Category>, kNumCategories>& categories,
    ToJson to_json) {
  nlohmann::json out;
  for (int c = 0; c < kNumCategories; ++c) {
    out[data::Pascal3dClasses()[c]] =
        categories[c] ? to_json(*categories[c]) : nlohmann::json(nullptr);
  }
  return out;
}

// The detection tables, in the order they are printed.
enum class DetectionMetric { kAp, kAvp4, kAvp8, kAvp16, kAvp24, kArp, kMedErr };
constexpr DetectionMetric kDetectionMetrics[] = {
    DetectionMetric::kAp,    DetectionMetric::kAvp4,  DetectionMetric::kAvp8,
    DetectionMetric::kAvp16, DetectionMetric::kAvp24, DetectionMetric::kArp,
    DetectionMetric::kMedErr};

// Index into kAvpBinCounts of an AVP metric, else -1.
int AvpIndex(DetectionMetric metric) {
  switch (metric) {
    case DetectionMetric::kAvp4:
      return 0;
    case DetectionMetric::kAvp8:
      return 1;
    case DetectionMetric::kAvp16:
      return 2;
    case DetectionMetric::kAvp24:
      return 3;
    default:
      return -1;
  }
}

// The metric's name in the CSV and JSON tables.
std::string DetectionMetricName(DetectionMetric metric) {
  if (const int k = AvpIndex(metric); k >= 0) {
    return "AVP" + std::to_string(kAvpBinCounts[k]);
  }
  switch (metric) {
    case DetectionMetric::kAp:
      return "AP";
    case DetectionMetric::kArp:
      return "ARP@pi/6";
    default:
      return "MedErr";
  }
}

// Its key in results.json's per-category objects and run means.
std::string DetectionMetricKey(DetectionMetric metric) {
  if (const int k = AvpIndex(metric); k >= 0) {
    return "avp" + std::to_string(kAvpBinCounts[k]);
  }
  switch (metric) {
    case DetectionMetric::kAp:
      return "ap";
    case DetectionMetric::kArp:
      return "arp_pi6";
    default:
      return "med_err_deg";
  }
}

double CategoryValue(const CategoryDetectionMetrics& m,
                     DetectionMetric metric) {
  if (const int k = AvpIndex(metric); k >= 0) {
    return m.view_average_precision[k];
  }
  switch (metric) {
    case DetectionMetric::kAp:
      return m.average_precision;
    case DetectionMetric::kArp:
      return m.arp;
    default:
      return m.median_error_deg;
  }
}

// Category c (0..11) or the mean (c == 12); NaN when absent.
double DetectionCell(const DetectionReport& report, DetectionMetric metric,
                     int c) {
  if (c == kNumCategories) {
    if (const int k = AvpIndex(metric); k >= 0) {
      return report.mean_view_average_precision[k];
    }
    switch (metric) {
      case DetectionMetric::kAp:
        return report.mean_average_precision;
      case DetectionMetric::kArp:
        return report.mean_arp;
      default:
        return report.mean_median_error_deg;
    }
  }
  const auto& category = report.categories[c];
  return category ? CategoryValue(*category, metric) : std::nan("");
}

// The mean of the metric is over fewer than the 12 categories.
bool PartialMean(const DetectionReport& report, DetectionMetric metric) {
  return metric == DetectionMetric::kMedErr
             ? report.num_categories_with_errors < kNumCategories
             : !report.AllCategoriesPresent();
}

std::string DetectionHeading(DetectionMetric metric) {
  if (const int k = AvpIndex(metric); k >= 0) {
    const int n = kAvpBinCounts[k];
    return "### AVP_" + std::to_string(n) +
           " (%, a true positive counts when its azimuth falls in the "
           "ground truth's bin of " +
           std::to_string(n) + ")";
  }
  switch (metric) {
    case DetectionMetric::kAp:
      return "### AP (detection, VOC all-point average precision, %, higher "
             "is better)";
    case DetectionMetric::kArp:
      return "### ARP_pi/6 (%, a true positive counts when its geodesic "
             "error is < 30 degrees)";
    default:
      return "### MedErr with detected boxes (degrees, lower is better; "
             "no det.: ground-truth boxes that no detection overlaps, not in "
             "the median)";
  }
}

// A count per category, or "-" for an absent category.
template <typename Count>
std::string CountCell(const std::optional<CategoryDetectionMetrics>& category,
                      Count count) {
  return category ? std::to_string(count(*category)) : "-";
}

}  // namespace

const std::vector<std::string>& ShortCategoryNames() {
  static const std::vector<std::string> kNames = {
      "aero",  "bike",  "boat",  "bottle", "bus",   "car",
      "chair", "table", "mbike", "sofa",   "train", "tv"};
  return kNames;
}

std::string ResultsMarkdown(const std::vector<NamedReport>& runs) {
  std::ostringstream out;
  out << "### MedErr (degrees, lower is better)\n\n";
  MarkdownTable(runs, Metric::kMedErr, &out);
  out << "\n### Acc@pi/6 (fraction with error <= 30 degrees, higher is "
         "better)\n\n";
  MarkdownTable(runs, Metric::kAccuracy, &out);
  out << "\n### Acc@pi/18 (fraction with error <= 10 degrees, higher is "
         "better)\n\n";
  MarkdownTable(runs, Metric::kAccuracyPi18, &out);
  bool any_partial = false;
  for (const NamedReport& run : runs) {
    any_partial = any_partial || !run.report.AllCategoriesPresent();
  }
  if (any_partial) {
    out << "\n\\* mean over the categories present only (not all 12 have "
           "samples), not comparable with the paper's mean.\n";
  }
  bool any_distribution = false;
  for (const NamedReport& run : runs)
    any_distribution = any_distribution || run.distribution.has_value();
  if (any_distribution) {
    out << "\n### Predicted distributions (matrix Fisher heads; means over "
           "the categories)\n\n"
           "| run | log-likelihood (nats vs uniform) |";
    for (double mass : kCredibleMasses)
      out << " inside " << Format(100 * mass, 0) << "% region |";
    out << " spread (deg) |\n|---|---:|";
    for (size_t m = 0; m < kCredibleMasses.size(); ++m) out << "---:|";
    out << "---:|\n";
    for (const NamedReport& run : runs) {
      if (!run.distribution) continue;
      const DistributionReport& d = *run.distribution;
      out << "| " << MarkdownEscape(run.name) << " | "
          << Format(d.mean_log_likelihood, 2) << " |";
      for (double f : d.mean_fraction_inside)
        out << " " << Format(f, 3) << " |";
      out << " " << Format(d.mean_spread_deg, 1) << " |\n";
    }
    out << "\nA calibrated distribution has each credible region's mass of "
           "the truths inside it (fewer: over-confident); the spread is the "
           "median angle between the distribution's draws and its mode.\n";
  }
  return out.str();
}

std::string ResultsCsv(const std::vector<NamedReport>& runs) {
  std::vector<std::string> columns = {"metric", "run"};
  for (const char* name : data::Pascal3dClasses()) columns.push_back(name);
  columns.push_back("mean");
  util::CsvTable table(columns);
  for (Metric metric : kMetrics) {
    for (const NamedReport& run : runs) {
      std::vector<std::string> fields = {MetricName(metric), run.name};
      for (int c = 0; c <= kNumCategories; ++c) {
        const double value = Cell(run.report, metric, c);
        fields.push_back(std::isnan(value) ? "" : Format(value, 6));
      }
      table.AddRow(fields);
    }
  }
  // Distribution runs: one row per distribution metric.
  for (const NamedReport& run : runs) {
    if (!run.distribution) continue;
    const DistributionReport& d = *run.distribution;
    auto add = [&](const std::string& metric, auto category_value,
                   double mean) {
      std::vector<std::string> fields = {metric, run.name};
      for (int c = 0; c < kNumCategories; ++c) {
        fields.push_back(
            d.categories[c] ? Format(category_value(*d.categories[c]), 6) : "");
      }
      fields.push_back(Format(mean, 6));
      table.AddRow(fields);
    };
    add(
        "LogLikelihood",
        [](const CategoryDistribution& c) { return c.mean_log_likelihood; },
        d.mean_log_likelihood);
    for (size_t m = 0; m < kCredibleMasses.size(); ++m) {
      add(
          "Inside" + Format(100 * kCredibleMasses[m], 0),
          [m](const CategoryDistribution& c) { return c.fraction_inside[m]; },
          d.mean_fraction_inside[m]);
    }
    add(
        "SpreadDeg",
        [](const CategoryDistribution& c) { return c.median_spread_deg; },
        d.mean_spread_deg);
  }
  return table.text();
}

std::string ResultsJson(const std::vector<NamedReport>& runs) {
  nlohmann::json root;
  nlohmann::json categories = nlohmann::json::array();
  for (const char* name : data::Pascal3dClasses()) categories.push_back(name);
  root["categories"] = categories;
  nlohmann::json columns = categories;
  columns.push_back("mean");

  nlohmann::json json_runs = nlohmann::json::array();
  nlohmann::json tables;
  for (Metric metric : kMetrics) {
    nlohmann::json table;
    table["columns"] = columns;
    table["rows"] = nlohmann::json::array();
    for (const NamedReport& run : runs) {
      nlohmann::json values = nlohmann::json::array();
      for (int c = 0; c <= kNumCategories; ++c) {
        values.push_back(JsonNumber(Cell(run.report, metric, c)));
      }
      table["rows"].push_back({{"run", run.name}, {"values", values}});
    }
    tables[MetricName(metric)] = table;
  }
  for (const NamedReport& run : runs) {
    nlohmann::json entry;
    entry["name"] = run.name;
    entry["num_samples"] = run.report.samples.size();
    entry["num_categories_present"] = run.report.num_categories_present;
    entry["all_categories_present"] = run.report.AllCategoriesPresent();
    entry["mean_med_err_deg"] = JsonNumber(run.report.mean_median_error_deg);
    entry["mean_acc_pi6"] = JsonNumber(run.report.mean_accuracy);
    entry["mean_acc_pi18"] = JsonNumber(run.report.mean_accuracy_pi18);
    entry["per_category"] = PerCategoryJson(
        run.report.categories, [](const CategoryMetrics& category) {
          return nlohmann::json{{"count", category.count},
                                {"med_err_deg", category.median_error_deg},
                                {"acc_pi6", category.accuracy},
                                {"acc_pi18", category.accuracy_pi18}};
        });
    if (run.distribution) {
      const DistributionReport& d = *run.distribution;
      nlohmann::json masses = nlohmann::json::array();
      for (double mass : kCredibleMasses) masses.push_back(mass);
      nlohmann::json distribution = {
          {"kind", "matrix_fisher"},
          {"draws_per_object", d.draws},
          {"credible_masses", masses},
          {"mean_log_likelihood", d.mean_log_likelihood},
          {"mean_fraction_inside", d.mean_fraction_inside},
          {"mean_spread_deg", d.mean_spread_deg}};
      distribution["per_category"] = PerCategoryJson(
          d.categories, [](const CategoryDistribution& category) {
            return nlohmann::json{
                {"count", category.count},
                {"mean_log_likelihood", category.mean_log_likelihood},
                {"fraction_inside", category.fraction_inside},
                {"median_spread_deg", category.median_spread_deg}};
          });
      entry["distribution"] = distribution;
    }
    json_runs.push_back(entry);
  }
  root["runs"] = json_runs;
  root["tables"] = tables;
  return root.dump(2) + "\n";
}

std::string ResultsMarkdown(const std::vector<NamedDetectionReport>& runs) {
  std::ostringstream out;
  bool first = true;
  for (DetectionMetric metric : kDetectionMetrics) {
    out << (first ? "" : "\n") << DetectionHeading(metric) << "\n\n";
    first = false;
    const bool med_err = metric == DetectionMetric::kMedErr;
    std::vector<MarkdownRow> rows;
    for (const NamedDetectionReport& run : runs) {
      MarkdownRow row;
      row.run = run.name;
      for (int c = 0; c <= kNumCategories; ++c) {
        row.values[c] = DetectionCell(run.report, metric, c);
      }
      row.partial_mean = PartialMean(run.report, metric);
      if (med_err) row.extra = {std::to_string(run.report.num_no_detection)};
      rows.push_back(row);
    }
    WriteMarkdownTable(rows, 1, med_err ? 1.0 : 100.0,
                       med_err ? std::vector<std::string>{"no det."}
                               : std::vector<std::string>{},
                       &out);
  }
  // Counts: one row per run and kind, the total last.
  out << "\n### Counts (ground truth: non-difficult objects; no det.: "
         "ground-truth boxes that no detection overlaps)\n\n| run | |";
  for (const std::string& name : ShortCategoryNames())
    out << " " << name << " |";
  out << " total |\n|---|---|";
  for (int c = 0; c <= kNumCategories; ++c) out << "---:|";
  out << "\n";
  using Count = int (*)(const CategoryDetectionMetrics&);
  const std::pair<const char*, Count> kCounts[] = {
      {"ground truth",
       [](const CategoryDetectionMetrics& m) { return m.num_ground_truth; }},
      {"detections",
       [](const CategoryDetectionMetrics& m) { return m.num_detections; }},
      {"no det.",
       [](const CategoryDetectionMetrics& m) { return m.num_no_detection; }}};
  for (const NamedDetectionReport& run : runs) {
    for (const auto& [label, count] : kCounts) {
      out << "| " << MarkdownEscape(run.name) << " | " << label << " |";
      int total = 0;
      for (int c = 0; c < kNumCategories; ++c) {
        const auto& category = run.report.categories[c];
        out << " " << CountCell(category, count) << " |";
        if (category) total += count(*category);
      }
      out << " " << total << " |\n";
    }
  }
  bool any_partial = false;
  bool unevaluated = false;
  for (const NamedDetectionReport& run : runs) {
    for (DetectionMetric metric : kDetectionMetrics) {
      any_partial = any_partial || PartialMean(run.report, metric);
    }
    unevaluated = unevaluated || run.report.num_unevaluated_detections > 0;
  }
  if (any_partial) {
    out << "\n\\* mean over the categories present only (not all 12 have "
           "ground truth, or for MedErr a detected-box error), not "
           "comparable with the paper's mean.\n";
  }
  if (unevaluated) {
    for (const NamedDetectionReport& run : runs) {
      if (run.report.num_unevaluated_detections == 0) continue;
      out << "\n"
          << MarkdownEscape(run.name) << ": "
          << run.report.num_unevaluated_detections
          << " detections of classes without ground truth in the split are "
             "not evaluated.\n";
    }
  }
  return out.str();
}

std::string ResultsCsv(const std::vector<NamedDetectionReport>& runs) {
  std::vector<std::string> columns = {"metric", "run"};
  for (const char* name : data::Pascal3dClasses()) columns.push_back(name);
  columns.push_back("mean");
  util::CsvTable table(columns);
  for (DetectionMetric metric : kDetectionMetrics) {
    for (const NamedDetectionReport& run : runs) {
      std::vector<std::string> fields = {DetectionMetricName(metric), run.name};
      for (int c = 0; c <= kNumCategories; ++c) {
        const double value = DetectionCell(run.report, metric, c);
        fields.push_back(std::isnan(value) ? "" : Format(value, 6));
      }
      table.AddRow(fields);
    }
  }
  // Counts: integers per category, the mean column empty.
  using Count = int (*)(const CategoryDetectionMetrics&);
  const std::pair<const char*, Count> kCounts[] = {
      {"NumGroundTruth",
       [](const CategoryDetectionMetrics& m) { return m.num_ground_truth; }},
      {"NumDetections",
       [](const CategoryDetectionMetrics& m) { return m.num_detections; }},
      {"NoDetection",
       [](const CategoryDetectionMetrics& m) { return m.num_no_detection; }}};
  for (const auto& [name, count] : kCounts) {
    for (const NamedDetectionReport& run : runs) {
      std::vector<std::string> fields = {name, run.name};
      for (int c = 0; c < kNumCategories; ++c) {
        const auto& category = run.report.categories[c];
        fields.push_back(category ? std::to_string(count(*category)) : "");
      }
      fields.push_back("");
      table.AddRow(fields);
    }
  }
  return table.text();
}

std::string ResultsJson(const std::vector<NamedDetectionReport>& runs) {
  nlohmann::json root;
  root["mode"] = "detections";
  nlohmann::json categories = nlohmann::json::array();
  for (const char* name : data::Pascal3dClasses()) categories.push_back(name);
  root["categories"] = categories;
  nlohmann::json columns = categories;
  columns.push_back("mean");

  nlohmann::json tables;
  for (DetectionMetric metric : kDetectionMetrics) {
    nlohmann::json table;
    table["columns"] = columns;
    table["rows"] = nlohmann::json::array();
    for (const NamedDetectionReport& run : runs) {
      nlohmann::json values = nlohmann::json::array();
      for (int c = 0; c <= kNumCategories; ++c) {
        values.push_back(JsonNumber(DetectionCell(run.report, metric, c)));
      }
      table["rows"].push_back({{"run", run.name}, {"values", values}});
    }
    tables[DetectionMetricName(metric)] = table;
  }
  nlohmann::json json_runs = nlohmann::json::array();
  for (const NamedDetectionReport& run : runs) {
    const DetectionReport& r = run.report;
    nlohmann::json entry;
    entry["name"] = run.name;
    entry["num_ground_truth"] = r.num_ground_truth;
    entry["num_detections"] = r.num_detections;
    entry["num_no_detection"] = r.num_no_detection;
    entry["num_unevaluated_detections"] = r.num_unevaluated_detections;
    entry["num_categories_present"] = r.num_categories_present;
    entry["num_categories_with_errors"] = r.num_categories_with_errors;
    entry["all_categories_present"] = r.AllCategoriesPresent();
    for (DetectionMetric metric : kDetectionMetrics) {
      entry["mean_" + DetectionMetricKey(metric)] =
          JsonNumber(DetectionCell(r, metric, kNumCategories));
    }
    entry["per_category"] =
        PerCategoryJson(r.categories, [](const CategoryDetectionMetrics& m) {
          nlohmann::json j = {
              {"num_ground_truth", m.num_ground_truth},
              {"num_difficult", m.num_difficult},
              {"num_without_viewpoint", m.num_without_viewpoint},
              {"num_detections", m.num_detections},
              {"num_true_positives", m.num_true_positives},
              {"num_errors", m.num_errors},
              {"num_no_detection", m.num_no_detection}};
          for (DetectionMetric metric : kDetectionMetrics) {
            j[DetectionMetricKey(metric)] =
                JsonNumber(CategoryValue(m, metric));
          }
          return j;
        });
    json_runs.push_back(entry);
  }
  root["runs"] = json_runs;
  root["tables"] = tables;
  return root.dump(2) + "\n";
}

}  // namespace posereg::eval
