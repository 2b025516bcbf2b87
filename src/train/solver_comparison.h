// `posereg compare`: the solvers of `posereg fit` side by side on the same
// features, head and initialisation. Every solver runs as its own `posereg
// fit` process (so that its peak memory is its own, from wait4's rusage);
// this file turns their per-iteration logs into curves and a table.
//
// Curves. A fit logs, per class, rows (wall seconds since that head's start,
// validation MedErr). A solver's curve is the mean over classes of each
// class's latest logged MedErr, as a function of per-head wall time t: at
// every logged time of any class, mean_c MedErr_c(t), where a class's value
// holds from one row to the next and its first row (the initial head,
// t = 0) counts from the start.
#ifndef POSEREG_SRC_TRAIN_SOLVER_COMPARISON_H_
#define POSEREG_SRC_TRAIN_SOLVER_COMPARISON_H_

#include <cstdint>
#include <string>
#include <vector>

#include "src/train/fit_log.h"  // ReadFitLog
#include "src/train/head_fitter.h"

namespace posereg::train {

struct Curve {
  std::vector<double> seconds;
  std::vector<double> mederr_deg;
};

// The mean-over-classes curve described above. Rows without validation
// (val_mederr_deg < 0) are ignored; empty when there are none.
Curve MeanValidationCurve(const std::vector<IterationRecord>& records);

// First time the curve is at or below `target` degrees; -1 if never.
double TimeToReach(const Curve& curve, double target_deg);

// One solver's row of the comparison table.
struct SolverSummary {
  std::string name;              // e.g. "ceres_lbfgs", "ceres_ncg"
  std::string status = "ok";     // or why it did not run / failed
  double final_mederr_deg = -1;  // mean over classes of the saved heads
  double final_acc_pi6 = -1;     // mean over classes
  double start_mederr_deg = -1;  // the curve's first value
  double seconds = 0;            // summed per-head training time (last rows)
  double seconds_to_within_1deg = -1;  // of the best final MedErr; -1 never
  int64_t gradient_evaluations = 0;    // summed over classes
  double peak_memory_mb = 0;           // the fit process's max RSS
  Curve curve;
};

// Fills seconds_to_within_1deg of every summary against the best (lowest)
// final_mederr_deg among the ones that ran.
void FillTimeToBest(std::vector<SolverSummary>* summaries);

// The table as Markdown and as CSV (statuses quoted as RFC 4180 needs).
std::string ComparisonMarkdown(const std::vector<SolverSummary>& summaries);
std::string ComparisonCsv(const std::vector<SolverSummary>& summaries);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_SOLVER_COMPARISON_H_
