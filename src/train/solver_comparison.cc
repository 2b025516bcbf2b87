#include "src/train/solver_comparison.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

namespace posereg::train {
namespace {

std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> fields;
  std::stringstream ss(line);
  std::string field;
  while (std::getline(ss, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

double ParseNumber(const std::string& text, const std::string& where) {
  char* end = nullptr;
  const double value = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0') {
    throw std::runtime_error(where + ": '" + text + "' is not a number");
  }
  return value;
}

std::string FormatOrDash(double value, const char* format, bool present) {
  if (!present) return "-";
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), format, value);
  return buffer;
}

}  // namespace

std::vector<IterationRecord> ReadFitLog(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read fit log " + path);
  std::string line;
  if (!std::getline(in, line) ||
      line !=
          "class,solver,stage,iteration,wall_seconds,train_cost,val_mederr_deg,"
          "gradient_evaluations") {
    throw std::runtime_error(path + ": line 1: not a posereg fit log header");
  }
  std::vector<IterationRecord> records;
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    const std::string where = path + ": line " + std::to_string(number);
    const std::vector<std::string> f = SplitCsvLine(line);
    if (f.size() != 8) {
      throw std::runtime_error(where + ": " + std::to_string(f.size()) +
                               " fields, expected 8");
    }
    IterationRecord r;
    r.class_name = f[0];
    r.solver = f[1];
    r.stage = f[2];
    r.iteration = static_cast<int>(ParseNumber(f[3], where + ": iteration"));
    r.wall_seconds = ParseNumber(f[4], where + ": wall_seconds");
    r.train_cost = ParseNumber(f[5], where + ": train_cost");
    r.val_mederr_deg = ParseNumber(f[6], where + ": val_mederr_deg");
    r.gradient_evaluations = static_cast<int64_t>(
        ParseNumber(f[7], where + ": gradient_evaluations"));
    records.push_back(r);
  }
  return records;
}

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
  std::ostringstream out;
  out << "solver,status,final_mederr_deg,final_acc_pi6,start_mederr_deg,"
         "seconds_to_within_1deg_of_best,training_seconds,gradient_evaluations,"
         "peak_memory_mb\n";
  for (const SolverSummary& s : summaries) {
    char buffer[512];
    std::snprintf(
        buffer, sizeof(buffer), "%s,%s,%.6f,%.6f,%.6f,%.4f,%.4f,%lld,%.1f\n",
        s.name.c_str(), s.status.c_str(), s.final_mederr_deg, s.final_acc_pi6,
        s.start_mederr_deg, s.seconds_to_within_1deg, s.seconds,
        static_cast<long long>(s.gradient_evaluations), s.peak_memory_mb);
    out << buffer;
  }
  return out.str();
}

}  // namespace posereg::train
