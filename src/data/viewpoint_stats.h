// Dataset statistics of the seed paper's viewpoint-distribution analysis:
// Table 3 (images per category per split) and Table 4 (Cost1, Cost2 between
// a training and a test split).
//
// Cost1 and Cost2 (definition RECONSTRUCTED; the paper's exact formulas
// were not available when this was written, see docs/dataset_layout.md):
// for one category, with training rotations {R_j} and test rotations {R_i},
// and d the geodesic distance |Log(R_i^T R_j)| in radians,
//
//   Cost1 = (1 / N_test) sum_i min_j d(R_i, R_j)
//           how far, on average, the nearest training pose is;
//   Cost2 = (1 / N_test) #{ i : min_j d(R_i, R_j) > epsilon }
//           the fraction of test poses with no training pose within
//           epsilon (epsilon = 0.1 rad by default).
//
// Also reported, as a second reading of "Cost2" (mean over test samples of
// a fraction), is
//   Density = (1 / N_test) sum_i (1 / N_train) #{ j : d(R_i, R_j) <= epsilon }
//           the mean fraction of training poses within epsilon of a test
//           pose.
// Cost1 = Cost2 = 0 when every test pose has a training pose (within
// epsilon for Cost2); larger means the test poses are less covered.
#ifndef POSEREG_SRC_DATA_VIEWPOINT_STATS_H_
#define POSEREG_SRC_DATA_VIEWPOINT_STATS_H_

#include <Eigen/Core>
#include <array>
#include <limits>
#include <string>
#include <vector>

#include "src/data/dataset.h"

namespace posereg::data {

struct PoseCoverage {
  int num_train = 0;
  int num_test = 0;
  double epsilon = 0.1;
  // NaN when there are no test samples; with test but no training
  // samples: cost1 = +inf, cost2 = 1, density = 0 (the Markdown table
  // says "no training pose" for that Cost1, the JSON has null).
  double cost1 = std::numeric_limits<double>::quiet_NaN();  // radians
  double cost2 = std::numeric_limits<double>::quiet_NaN();  // fraction
  double density = std::numeric_limits<double>::quiet_NaN();
};

// The costs above for two sets of rotation matrices (brute force over all
// pairs via unit quaternions: d = 2 acos |<q_i, q_j>|, with the minimum
// re-evaluated by the accurate Log form).
PoseCoverage ComputePoseCoverage(const std::vector<Eigen::Matrix3d>& train,
                                 const std::vector<Eigen::Matrix3d>& test,
                                 double epsilon);

struct CategoryCounts {
  std::array<int, 12> images{};   // distinct images with >= 1 sample
  std::array<int, 12> objects{};  // samples
};

CategoryCounts CountPerCategory(const std::vector<ObjectSample>& samples);

struct StatsOptions {
  // Table 3 columns; empty: every "<source>_<set>" split of the dataset.
  std::vector<std::string> count_splits;
  // Table 4: one column group per training split expression.
  std::vector<std::string> train_splits = {
      "pascal_train+imagenet_train+imagenet_val"};
  std::string test_split = "pascal_val";
  // Rules applied to training and test samples (their `splits` are
  // replaced by the split in question). Table 3 counts the test split with
  // test_filter and every other split with train_filter.
  SampleFilter train_filter = PaperTrainFilter();
  SampleFilter test_filter = VkTestFilter();
  double epsilon = 0.1;
  // Parts of split expressions that the dataset lacks are dropped (and
  // noted) instead of being an error; an expression with no part left is
  // dropped from Table 4.
  bool lenient_splits = false;
};

struct StatsReport {
  std::string dataset_root;
  double epsilon = 0.1;
  std::vector<std::string> count_splits;
  std::vector<CategoryCounts> counts;  // parallel to count_splits
  std::string test_split;
  std::vector<std::string> train_splits;  // as used (after lenient drops)
  // coverage[t][c]: training split t, category c.
  std::vector<std::array<PoseCoverage, 12>> coverage;
  // Mean of cost1 / cost2 / density over categories with test samples.
  std::vector<PoseCoverage> mean_coverage;
  std::vector<std::string> notes;
  SkipCounter train_skipped;  // filter exclusions, all training splits
  SkipCounter test_skipped;
};

bool ComputeDatasetStats(const Dataset& dataset, const StatsOptions& options,
                         StatsReport* report, std::string* error);

// Markdown: "Table 3" (images, and objects, per category and split) and
// "Table 4" (Cost1 in radians and Cost2 per category and training split).
std::string FormatStatsMarkdown(const StatsReport& report);

// The same numbers as JSON text (NaN and inf written as null).
std::string FormatStatsJson(const StatsReport& report);

}  // namespace posereg::data

#endif  // POSEREG_SRC_DATA_VIEWPOINT_STATS_H_
