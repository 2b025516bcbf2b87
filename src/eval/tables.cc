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

void MarkdownTable(const std::vector<NamedReport>& runs, Metric metric,
                   std::ostringstream* out) {
  const int decimals = metric == Metric::kMedErr ? 1 : 2;
  *out << "| run |";
  for (const std::string& name : ShortCategoryNames())
    *out << " " << name << " |";
  *out << " mean |\n|---|";
  for (int c = 0; c <= kNumCategories; ++c) *out << "---:|";
  *out << "\n";
  for (const NamedReport& run : runs) {
    *out << "| " << MarkdownEscape(run.name) << " |";
    for (int c = 0; c <= kNumCategories; ++c) {
      const double value = Cell(run.report, metric, c);
      *out << " " << (std::isnan(value) ? "-" : Format(value, decimals));
      if (c == kNumCategories && !run.report.AllCategoriesPresent())
        *out << "*";
      *out << " |";
    }
    *out << "\n";
  }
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

}  // namespace posereg::eval
