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

#include "src/eval/detection_metrics.h"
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

// ------------------------------------------- detections (eval --detections)

struct NamedDetectionReport {
  std::string name;  // row label
  DetectionReport report;
};

// The detection tables in the paper's layout (rows = runs, columns = the 12
// categories and the mean): AP, AVP_4, AVP_8, AVP_16, AVP_24, ARP_pi/6 (in
// percent, one decimal), the detected-box MedErr (degrees, one decimal;
// extra column "no det.": the run's ground-truth boxes that no detection
// overlaps), then a table of counts per category (ground truth, detections,
// no det., and their totals). "*" marks a mean over fewer than 12
// categories (for MedErr: categories with a detected-box error).
std::string ResultsMarkdown(const std::vector<NamedDetectionReport>& runs);

// Header metric,run,aeroplane,...,tvmonitor,mean; metric rows AP, AVP4,
// AVP8, AVP16, AVP24, ARP@pi/6 (fractions), MedErr (degrees), 6 decimals,
// empty for an absent category; then count rows NumGroundTruth,
// NumDetections, NoDetection (integers, the mean cell empty).
std::string ResultsCsv(const std::vector<NamedDetectionReport>& runs);

// {"mode": "detections", "categories": [...], "runs": [{"name",
// "num_ground_truth", "num_detections", "num_no_detection",
// "num_unevaluated_detections", "num_categories_present",
// "num_categories_with_errors", "all_categories_present", "mean_ap",
// "mean_avp4", "mean_avp8", "mean_avp16", "mean_avp24", "mean_arp_pi6",
// "mean_med_err_deg", "per_category": {cls: {"num_ground_truth",
// "num_difficult", "num_without_viewpoint", "num_detections",
// "num_true_positives", "num_errors", "num_no_detection", "ap", "avp4",
// ..., "arp_pi6", "med_err_deg"} or null}}], "tables": {"AP": {"columns",
// "rows"}, "AVP4", ..., "ARP@pi/6", "MedErr"}}; fractions, NaN as null.
std::string ResultsJson(const std::vector<NamedDetectionReport>& runs);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_TABLES_H_
