// posereg stats: the seed paper's dataset tables for any dataset in the
// PASCAL3D+ layout (docs/dataset_layout.md): Table 3 (images per category
// per split) and Table 4 (Cost1, Cost2 between training and test poses;
// definitions in src/data/viewpoint_stats.h).
#include <gflags/gflags.h>

#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "src/data/dataset.h"
#include "src/data/viewpoint_stats.h"
#include "src/util/atomic_file.h"

DEFINE_string(dataset, "",
              "Dataset directory: PASCAL3D+ layout (Annotations/, "
              "Image_sets/, ...) or a directory holding voc12val_records.mat");
DEFINE_string(train_split, "",
              "Comma-separated training split expressions for Table 4, each "
              "a '+'-joined union, e.g. pascal_train,pascal_train+imagenet_"
              "train (default: pascal_train+imagenet_train+imagenet_val, "
              "leaving out the parts the dataset lacks)");
DEFINE_string(test_split, "", "Test split for Table 4 (default: pascal_val)");
DEFINE_string(count_splits, "",
              "Comma-separated splits for Table 3 (default: every "
              "<source>_<set> split of the dataset)");
DEFINE_double(epsilon, 0.1, "Cost2 radius in radians");
DEFINE_string(train_filter, "paper",
              "Rules for training objects: paper (viewpoint, not truncated, "
              "not occluded), vk (the V&K test rules) or viewpoint (any "
              "object with a viewpoint)");
DEFINE_string(test_filter, "vk",
              "Rules for test objects: vk (viewpoint, not difficult/"
              "truncated/occluded, angles not all zero), paper or viewpoint");
DEFINE_string(out_json, "", "Also write the tables as JSON to this file");
DEFINE_bool(fail_on_bad_file, false,
            "Stop at the first unreadable annotation file instead of "
            "counting and skipping it");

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
  std::string out_json;
  data::StatsOptions stats;
  bool fail_on_bad_file = false;

  // Builds the options from the flags; false with *error on bad values.
  bool FromFlags(std::string* error) {
    dataset = FLAGS_dataset;
    out_json = FLAGS_out_json;
    fail_on_bad_file = FLAGS_fail_on_bad_file;
    if (dataset.empty()) {
      *error = "--dataset is required (see 'posereg stats --help')";
      return false;
    }
    if (!data::SampleFilterByName(FLAGS_train_filter, &stats.train_filter)) {
      *error = "--train_filter='" + FLAGS_train_filter +
               "' is not one of paper, vk, viewpoint";
      return false;
    }
    if (!data::SampleFilterByName(FLAGS_test_filter, &stats.test_filter)) {
      *error = "--test_filter='" + FLAGS_test_filter +
               "' is not one of paper, vk, viewpoint";
      return false;
    }
    if (!(FLAGS_epsilon > 0)) {
      *error = "--epsilon=" + std::to_string(FLAGS_epsilon) +
               " must be a positive number of radians";
      return false;
    }
    stats.epsilon = FLAGS_epsilon;
    // Explicit splits must exist; the defaults adapt to the dataset.
    stats.lenient_splits =
        FLAGS_train_split.empty() && FLAGS_test_split.empty();
    if (!FLAGS_train_split.empty()) {
      stats.train_splits = SplitCommas(FLAGS_train_split);
      if (stats.train_splits.empty()) {
        *error = "--train_split='" + FLAGS_train_split + "' names no split";
        return false;
      }
    }
    if (!FLAGS_test_split.empty()) stats.test_split = FLAGS_test_split;
    stats.count_splits = SplitCommas(FLAGS_count_splits);
    return true;
  }
};

int RunStats(int argc, char** argv) {
  ParseCommandFlags("stats", &argc, &argv);
  StatsCommandOptions options;
  std::string error;
  if (!options.FromFlags(&error)) return Fail(error);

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
