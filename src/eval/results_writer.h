// Writes the outputs of `posereg eval` into one directory:
//   results.md    both tables in Markdown (ResultsMarkdown)
//   results.csv   both tables as CSV (ResultsCsv)
//   results.json  tables and per-category counts (ResultsJson)
//   medErr.png    grouped bar chart of MedErr (DrawMedianErrorChart)
//   per_sample.csv  one row per run and ground-truth sample (PerSampleCsv),
//                 when the predictions are given
// (the detection mode writes the first three, from its own tables).
// All of them are first written to temporary files beside their final names and
// renamed only when every one was written, so a failure leaves no
// half-written output (at worst, on a failing rename, an older complete one).
#ifndef POSEREG_SRC_EVAL_RESULTS_WRITER_H_
#define POSEREG_SRC_EVAL_RESULTS_WRITER_H_

#include <string>
#include <vector>

#include "src/eval/tables.h"

namespace posereg::eval {

// File names inside the output directory.
constexpr const char* kResultsMarkdownFile = "results.md";
constexpr const char* kResultsCsvFile = "results.csv";
constexpr const char* kResultsJsonFile = "results.json";
constexpr const char* kMedianErrorChartFile = "medErr.png";
constexpr const char* kPerSampleFile = "per_sample.csv";

// per_sample.csv: header
//   run,sample_id,class,error_deg,pred_azimuth_deg,pred_elevation_deg,
//   pred_theta_deg,true_azimuth_deg,true_elevation_deg,true_theta_deg
// then, for every run in order, one row per ground-truth sample in
// ground-truth order. error_deg is the run's EvalReport sample error
// (GeodesicErrorDegrees, 9 decimals), so the per-category medians of the
// rows are the reports' MedErr; the angles (6 decimals) are
// so3::RotationToViewpoint of the predicted and true rotations (azimuth in
// [0, 360), elevation [-90, 90], theta (-180, 180]). Fields are quoted as
// util::CsvField says. Precondition: predictions[r] are the predictions
// runs[r].report was computed from against `ground_truth` (checked).
std::string PerSampleCsv(
    const std::vector<NamedReport>& runs,
    const std::vector<std::vector<PosePrediction>>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth);

// Creates `directory` (and parents) if needed and writes results.md,
// results.csv, results.json and medErr.png. False with a one-line *error
// naming the path on failure.
bool WriteEvalResults(const std::string& directory,
                      const std::vector<NamedReport>& runs, std::string* error);

// The same and per_sample.csv (PerSampleCsv's precondition), all five
// committed together.
bool WriteEvalResults(
    const std::string& directory, const std::vector<NamedReport>& runs,
    const std::vector<std::vector<PosePrediction>>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth, std::string* error);

// `posereg eval --detections`: results.md, results.csv and results.json of
// the detection tables (tables.h), committed together as above.
bool WriteDetectionEvalResults(const std::string& directory,
                               const std::vector<NamedDetectionReport>& runs,
                               std::string* error);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_RESULTS_WRITER_H_
