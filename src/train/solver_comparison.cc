#include "src/train/solver_comparison.h"

#include <algorithm>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

#include "src/util/csv.h"

namespace posereg::train {
namespace {

std::string FormatOrDash(double value, const char* format, bool present) {
  return present ? util::StrFormat(format, value) : "-";
}

}  // namespace

Curve MeanValidationCurve(const std::vector<IterationRecord>& records) {
  // Per class, its rows in time order.
  std::map<std::string, std::vector<std::pair<double, double>>> by_class;
  for (const IterationRecord& r : records) {
    if (r.val_mederr_deg < 0) continue;
    by_class[r.class_name].push_back({r.wall_seconds, r.val_mederr_deg});
  }
  Curve curve;
  if (by_class.empty()) return curve;
  std::vector<double> times;
  for (auto& [name, rows] : by_class) {
    std::stable_sort(
        rows.begin(), rows.end(),
        [](const auto& a, const auto& b) { return a.first < b.first; });
    for (const auto& row : rows) times.push_back(row.first);
  }
  std::sort(times.begin(), times.end());
  times.erase(std::unique(times.begin(), times.end()), times.end());
  for (double t : times) {
    double sum = 0;
    for (const auto& [name, rows] : by_class) {
      // The latest row at or before t; the first row counts from t = 0.
      double value = rows.front().second;
      for (const auto& row : rows) {
        if (row.first > t) break;
        value = row.second;
      }
      sum += value;
    }
    curve.seconds.push_back(t);
    curve.mederr_deg.push_back(sum / by_class.size());
  }
  return curve;
}

double TimeToReach(const Curve& curve, double target_deg) {
  for (size_t i = 0; i < curve.seconds.size(); ++i) {
    if (curve.mederr_deg[i] <= target_deg) return curve.seconds[i];
  }
  return -1;
}

void FillTimeToBest(std::vector<SolverSummary>* summaries) {
  double best = std::numeric_limits<double>::infinity();
  for (const SolverSummary& s : *summaries) {
    if (s.status == "ok" && s.final_mederr_deg >= 0)
      best = std::min(best, s.final_mederr_deg);
  }
  for (SolverSummary& s : *summaries) {
    s.seconds_to_within_1deg = s.status == "ok" && std::isfinite(best)
                                   ? TimeToReach(s.curve, best + 1.0)
                                   : -1;
  }
}

std::string ComparisonMarkdown(const std::vector<SolverSummary>& summaries) {
  std::ostringstream out;
  out << "| solver | final MedErr (deg) | Acc@pi/6 | start MedErr (deg) | time "
         "to within 1 deg "
         "of best (s, per head) | training time, all heads (s) | gradient "
         "evaluations | peak memory (MB) | status |\n";
  out << "|---|---:|---:|---:|---:|---:|---:|---:|---|\n";
  for (const SolverSummary& s : summaries) {
    const bool ran = s.status == "ok";
    out << "| " << s.name << " | "
        << FormatOrDash(s.final_mederr_deg, "%.2f", ran) << " | "
        << FormatOrDash(s.final_acc_pi6, "%.3f", ran) << " | "
        << FormatOrDash(s.start_mederr_deg, "%.2f",
                        ran && s.start_mederr_deg >= 0)
        << " | "
        << (ran && s.seconds_to_within_1deg >= 0
                ? FormatOrDash(s.seconds_to_within_1deg, "%.2f", true)
                : std::string(ran ? "never" : "-"))
        << " | " << FormatOrDash(s.seconds, "%.2f", ran) << " | "
        << (ran ? std::to_string(s.gradient_evaluations) : "-") << " | "
        << FormatOrDash(s.peak_memory_mb, "%.0f", ran) << " | " << s.status
        << " |\n";
  }
  return out.str();
}

std::string ComparisonCsv(const std::vector<SolverSummary>& summaries) {
  util::CsvTable table({"solver", "status", "final_mederr_deg", "final_acc_pi6",
                        "start_mederr_deg", "seconds_to_within_1deg_of_best",
                        "training_seconds", "gradient_evaluations",
                        "peak_memory_mb"});
  for (const SolverSummary& s : summaries) {
    table.AddRow({s.name, s.status, util::StrFormat("%.6f", s.final_mederr_deg),
                  util::StrFormat("%.6f", s.final_acc_pi6),
                  util::StrFormat("%.6f", s.start_mederr_deg),
                  util::StrFormat("%.4f", s.seconds_to_within_1deg),
                  util::StrFormat("%.4f", s.seconds),
                  std::to_string(s.gradient_evaluations),
                  util::StrFormat("%.1f", s.peak_memory_mb)});
  }
  return table.text();
}

}  // namespace posereg::train
