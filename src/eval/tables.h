// Result tables in the paper's layout: one row per run (method), one column
// per PASCAL3D+ category (in data::Pascal3dClasses() order) plus "mean"; one
// table for MedErr (degrees) and one for Acc@pi/6. A category without samples
// in a run is shown as "-" (Markdown), an empty cell (CSV) or null (JSON);
// "mean" is then the mean over the categories present and is marked (Markdown
// "*" with a note, JSON "all_categories_present": false).
#ifndef POSEREG_SRC_EVAL_TABLES_H_
#define POSEREG_SRC_EVAL_TABLES_H_

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "src/eval/distribution_metrics.h"
#include "src/eval/metrics.h"

namespace posereg::eval {

struct NamedReport {
  NamedReport() = default;
  NamedReport(std::string run_name, EvalReport run_report,
              std::optional<DistributionReport> run_distribution = {})
      : name(std::move(run_name)),
        report(std::move(run_report)),
        distribution(std::move(run_distribution)) {}

  std::string name;  // row label, e.g. "fc6 + Ceres L-BFGS"
  EvalReport report;
  // Runs whose predictions are distributions (matrix Fisher heads).
  std::optional<DistributionReport> distribution;
};

// Short column names used in the paper's tables (aero, bike, ..., tv).
const std::vector<std::string>& ShortCategoryNames();

// Both tables as Markdown (MedErr with one decimal, Acc@pi/6 with two).
std::string ResultsMarkdown(const std::vector<NamedReport>& runs);

// One CSV holding both tables: header
//   metric,run,aeroplane,...,tvmonitor,mean
// then the MedErr rows (metric "MedErr") and the Acc@pi/6 rows (metric
// "Acc@pi/6"), values with 6 decimals.
std::string ResultsCsv(const std::vector<NamedReport>& runs);

// JSON: {"categories": [...12 names...], "runs": [{"name", "num_samples",
// "num_categories_present", "all_categories_present", "mean_med_err_deg",
// "mean_acc_pi6", "per_category": {cls: {"count", "med_err_deg",
// "acc_pi6"} or null}}], "tables": {"MedErr": {"columns": [...13...],
// "rows": [{"run", "values": [...13, null where absent...]}]},
// "Acc@pi/6": {...}}}.
std::string ResultsJson(const std::vector<NamedReport>& runs);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_TABLES_H_
