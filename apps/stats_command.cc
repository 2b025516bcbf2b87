// posereg stats: the seed paper's dataset tables for any dataset in the
// PASCAL3D+ layout (docs/dataset_layout.md): Table 3 (images per category
// per split) and Table 4 (Cost1, Cost2 between training and test poses;
// definitions in src/data/viewpoint_stats.h).
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/data/dataset.h"
#include "src/data/viewpoint_stats.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {
namespace {

std::vector<std::string> SplitCommas(const std::string& list) {
  std::vector<std::string> items;
  std::stringstream in(list);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (!item.empty()) items.push_back(item);
  }
  return items;
}

struct StatsCommandOptions {
  std::string dataset;
  std::string train_split;
  std::string test_split;
  std::string count_splits;
  double epsilon = 0.1;
  std::string train_filter = "paper";
  std::string test_filter = "vk";
  std::string out_json;
  bool fail_on_bad_file = false;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else StatsRun::FromFlags' error.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

void StatsCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "dataset", &dataset);
  flags->Add("train_split", &train_split,
             "Comma-separated training split expressions for Table 4, each "
             "a '+'-joined union, e.g. pascal_train,pascal_train+imagenet_"
             "train (default: pascal_train+imagenet_train+imagenet_val, "
             "leaving out the parts the dataset lacks)");
  flags->Add("test_split", &test_split,
             "Test split for Table 4 (default: pascal_val)");
  flags->Add("count_splits", &count_splits,
             "Comma-separated splits for Table 3 (default: every "
             "<source>_<set> split of the dataset)");
  flags->Add("epsilon", &epsilon, "Cost2 radius in radians");
  flags->Add("train_filter", &train_filter,
             "Rules for training objects: paper (viewpoint, not truncated, "
             "not occluded), vk (the V&K test rules) or viewpoint (any "
             "object with a viewpoint)");
  flags->Add("test_filter", &test_filter,
             "Rules for test objects: vk (viewpoint, not difficult/"
             "truncated/occluded, angles not all zero), paper or viewpoint");
  flags->Add("out_json", &out_json,
             "Also write the tables as JSON to this file");
  flags->Add("fail_on_bad_file", &fail_on_bad_file,
             "Stop at the first unreadable annotation file instead of "
             "counting and skipping it");
}

// The flags, checked and converted.
struct StatsRun {
  std::string dataset;
  std::string out_json;
  data::StatsOptions stats;
  bool fail_on_bad_file = false;

  // Builds the options from the flags; false with *error on bad values.
  bool FromFlags(const StatsCommandOptions& cmd, std::string* error) {
    dataset = cmd.dataset;
    out_json = cmd.out_json;
    fail_on_bad_file = cmd.fail_on_bad_file;
    if (dataset.empty()) {
      *error = "--dataset is required (see 'posereg stats --help')";
      return false;
    }
    if (!data::SampleFilterByName(cmd.train_filter, &stats.train_filter)) {
      *error = "--train_filter='" + cmd.train_filter +
               "' is not one of paper, vk, viewpoint";
      return false;
    }
    if (!data::SampleFilterByName(cmd.test_filter, &stats.test_filter)) {
      *error = "--test_filter='" + cmd.test_filter +
               "' is not one of paper, vk, viewpoint";
      return false;
    }
    if (!(cmd.epsilon > 0)) {
      *error = "--epsilon=" + std::to_string(cmd.epsilon) +
               " must be a positive number of radians";
      return false;
    }
    stats.epsilon = cmd.epsilon;
    // Explicit splits must exist; the defaults adapt to the dataset.
    stats.lenient_splits = cmd.train_split.empty() && cmd.test_split.empty();
    if (!cmd.train_split.empty()) {
      stats.train_splits = SplitCommas(cmd.train_split);
      if (stats.train_splits.empty()) {
        *error = "--train_split='" + cmd.train_split + "' names no split";
        return false;
      }
    }
    if (!cmd.test_split.empty()) stats.test_split = cmd.test_split;
    stats.count_splits = SplitCommas(cmd.count_splits);
    return true;
  }
};

std::string StatsCommandOptions::Check() const {
  StatsRun unused;
  std::string error;
  unused.FromFlags(*this, &error);
  return error;
}

int RunStats(int argc, char** argv) {
  StatsCommandOptions cmd;
  if (const int status = ParseAndCheckCommandOptions("stats", argc, argv, &cmd))
    return status;
  StatsRun options;
  std::string error;
  options.FromFlags(cmd, &error);  // checked

  data::DatasetOptions dataset_options;
  dataset_options.fail_on_bad_file = options.fail_on_bad_file;
  data::Dataset dataset;
  if (!data::LoadDataset(options.dataset, dataset_options, &dataset, &error)) {
    return Fail(error);
  }
  data::StatsReport report;
  if (!data::ComputeDatasetStats(dataset, options.stats, &report, &error)) {
    return Fail(error);
  }
  if (!options.out_json.empty() &&
      !util::WriteFileAtomically(options.out_json,
                                 data::FormatStatsJson(report), &error)) {
    return Fail(error);
  }
  std::cout << data::FormatStatsMarkdown(report);
  if (!dataset.skipped_files.empty()) {
    std::cout << "\nAnnotation files skipped:\n\n```\n"
              << dataset.skipped_files.Summary() << "```\n";
    for (const auto& example : dataset.skipped_files.examples()) {
      std::cerr << "posereg stats: skipped " << example << "\n";
    }
  }
  return 0;
}

POSEREG_COMMAND(20, "stats", "Dataset tables: images per split, Cost1/Cost2",
                "Usage: posereg stats --dataset=DIR [--train_split=A+B,C] "
                "[--test_split=pascal_val] [--epsilon=0.1] "
                "[--out_json=FILE]\n\n"
                "Prints the seed paper's Table 3 (images per category and "
                "split) and Table 4 (Cost1 = mean distance from a test pose "
                "to the nearest training pose, Cost2 = fraction of test "
                "poses with no training pose within epsilon) as Markdown.",
                RunStats);

}  // namespace
}  // namespace posereg::apps
