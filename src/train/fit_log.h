// The per-iteration log of `posereg fit` (FitOptions::log_csv): one CSV
// record per logged iteration of every head, with the columns of
// FitLogColumns(). Written a record at a time (a resumed fit continues the
// file), read back by `posereg compare`, which also writes every variant's
// rows into one iterations.csv behind a `variant` column.
#ifndef POSEREG_SRC_TRAIN_FIT_LOG_H_
#define POSEREG_SRC_TRAIN_FIT_LOG_H_

#include <string>
#include <vector>

#include "src/train/head_fitter.h"

namespace posereg::train {

// class, solver, stage, iteration, wall_seconds, train_cost,
// val_mederr_deg, gradient_evaluations.
const std::vector<std::string>& FitLogColumns();

// The record's fields in that order and in the log's number formats
// (seconds to 0.1 ms, the cost to 9 significant digits, MedErr to 1e-6).
std::vector<std::string> FitLogFields(const IterationRecord& record);

// Reads a log. Throws std::runtime_error naming the file and line on a
// header other than FitLogColumns() or a malformed row.
std::vector<IterationRecord> ReadFitLog(const std::string& path);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_FIT_LOG_H_
