#include "src/train/fit_log.h"

#include <cstdlib>
#include <fstream>
#include <stdexcept>

#include "src/util/csv.h"

namespace posereg::train {
namespace {

double ParseNumber(const std::string& text, const std::string& where) {
  char* end = nullptr;
  const double value = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0') {
    throw std::runtime_error(where + ": '" + text + "' is not a number");
  }
  return value;
}

}  // namespace

const std::vector<std::string>& FitLogColumns() {
  static const std::vector<std::string> kColumns = {
      "class",        "solver",     "stage",          "iteration",
      "wall_seconds", "train_cost", "val_mederr_deg", "gradient_evaluations"};
  return kColumns;
}

std::vector<std::string> FitLogFields(const IterationRecord& r) {
  return {r.class_name,
          r.solver,
          r.stage,
          std::to_string(r.iteration),
          util::StrFormat("%.4f", r.wall_seconds),
          util::StrFormat("%.9g", r.train_cost),
          util::StrFormat("%.6f", r.val_mederr_deg),
          std::to_string(r.gradient_evaluations)};
}

std::vector<IterationRecord> ReadFitLog(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read fit log " + path);
  std::string line, error;
  std::vector<std::string> f;
  if (!std::getline(in, line) || !util::SplitCsvRecord(line, &f, &error) ||
      f != FitLogColumns()) {
    throw std::runtime_error(path + ": line 1: not a posereg fit log header");
  }
  const size_t columns = FitLogColumns().size();
  std::vector<IterationRecord> records;
  for (int number = 2; std::getline(in, line); ++number) {
    if (line.empty()) continue;
    const std::string where = path + ": line " + std::to_string(number);
    if (!util::SplitCsvRecord(line, &f, &error))
      throw std::runtime_error(where + ": " + error);
    if (f.size() != columns) {
      throw std::runtime_error(where + ": " + std::to_string(f.size()) +
                               " fields, expected " + std::to_string(columns));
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

}  // namespace posereg::train
