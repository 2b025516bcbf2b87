// posereg eval: viewpoint metrics (MedErr, Acc@pi/6) per category, tables in
// the paper's layout and a bar chart.
//
// Modes. Each mode turns its inputs into, per run, a vector<PosePrediction>
// and the vector<PoseGroundTruth> of the test samples, and then shares
// everything after that: eval::EvaluatePredictions, the tables and the chart
// (EvaluateRuns and WriteAndPrint below).
//   --predictions=P1.csv[,P2.csv...] --ground_truth=GT.csv   (RunEval)
//   --heads=H1.h5[,H2.h5...] --cache=TEST.h5 [--tta=flip]    (RunEvalHeads)
//   --detections=D1.csv[,D2.csv...] --dataset=DIR --split=S (RunEvalDetections)
// The head mode makes one Run per head file: each cached sample predicted
// by its class's head, the ground truth from the cache's rotations and
// sample ids (src/train/cache_predictions.h); with --tta=flip each sample's
// prediction is fused with its mirror image's (src/train/flip_tta.h) and
// only the un-flipped samples are evaluated; without it a flip-augmented
// cache's mirror images are left out. --heads selects the head mode
// and refuses --predictions, --ground_truth, --units and --id_columns.
// Both modes also write per_sample.csv (eval::PerSampleCsv) beside the
// tables.
// The detection mode is the joint detection and pose evaluation instead
// (src/eval/detection_metrics.h): each posed-detections CSV of `posereg
// predict --detections` is a run, the ground truth every object of the
// split (src/eval/detection_ground_truth.h); it reports AP, AVP_N,
// ARP_pi/6 and the detected-box MedErr and writes results.md, results.csv
// and results.json (eval::WriteDetectionEvalResults). It refuses the other
// modes' flags.
#include <iostream>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/data/dataset.h"
#include "src/data/pascal3d_types.h"
#include "src/eval/detection_ground_truth.h"
#include "src/eval/detection_metrics.h"
#include "src/eval/detections_csv.h"
#include "src/eval/metrics.h"
#include "src/eval/pose_csv.h"
#include "src/eval/results_writer.h"
#include "src/eval/tables.h"
#include "src/features/feature_cache.h"
#include "src/train/cache_predictions.h"
#include "src/train/flip_tta.h"
#include "src/train/head_fitter.h"

namespace posereg::apps {
namespace {

// --out: the output directory for results.md, results.csv, results.json,
// medErr.png and per_sample.csv (created if needed).
struct EvalCommandOptions {
  std::string out;
  std::string heads;
  std::string cache;
  std::string predictions;
  std::string ground_truth;
  std::string names;
  bool flip_tta = false;  // --tta=flip
  // --units=degrees|radians for the CSVs' azimuth/elevation/theta columns.
  eval::AngleUnits units = eval::AngleUnits::kUnspecified;
  std::string id_columns;  // --id_columns=a,b
  std::string detections;  // --detections=D1.csv[,D2.csv]
  std::string dataset;
  std::string split;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag: the
  // --heads mode's checks, or EvalOptions::Check of the --predictions mode.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

void EvalCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "out", &out);
  AddSharedFlag(flags, "heads", &heads);
  AddSharedFlag(flags, "cache", &cache);
  flags->Add("predictions", &predictions,
             "Comma-separated prediction CSVs, one per run (columns "
             "sample_id,class and azimuth,elevation,theta or r11..r33; see "
             "docs/eval.md for the aliases)");
  flags->Add("ground_truth", &ground_truth,
             "Ground-truth CSV in the same format as the predictions");
  flags->Add("names", &names,
             "Comma-separated run names for the table rows (default: the "
             "prediction file names without directory and extension)");
  flags->AddCustom(
      "units",
      {"string",
       [this](const std::string& text, std::string* error) {
         if (text == "degrees") {
           units = eval::AngleUnits::kDegrees;
         } else if (text == "radians") {
           units = eval::AngleUnits::kRadians;
         } else {
           *error = "unknown value '" + text + "' (degrees, radians)";
           return false;
         }
         return true;
       },
       [this] { return std::string(eval::AngleUnitsName(units)); }},
      "Unit of the CSVs' azimuth,elevation,theta columns, predictions and "
      "ground truth: degrees or radians. Columns named azimuth_deg, ... or "
      "azimuth_rad, ... state their own (it must agree). Unset: degrees, "
      "but a file whose every angle lies in [-2 pi, 2 pi] is refused");
  flags->Add("id_columns", &id_columns,
             "Comma-separated columns joined with '_' into the sample id of "
             "the CSVs that hold them (their sample_id column, if any, is "
             "then ignored), e.g. voc_image_id,object_index for the PASCAL3D+ "
             "pose list: '2008_000021' and '1' give '2008_000021_1', the "
             "project's id of that VOC object");
  flags->Add("detections", &detections,
             "Comma-separated posed-detection CSVs of posereg predict "
             "--detections, one per run (image,class,score,x1,y1,x2,y2,"
             "azimuth,elevation,theta in degrees): detection mode, with "
             "--dataset and --split (AP, AVP_4/8/16/24, ARP_pi/6, "
             "detected-box MedErr)");
  AddSharedFlag(flags, "dataset", &dataset);
  flags->Add("split", &split,
             "--detections: split expression of the ground truth, e.g. "
             "pascal_val");
  AddTtaFlag(flags, &flip_tta,
             "Test-time augmentation with --heads: none, or flip (fuse each "
             "sample's prediction with its mirror image's, mapped back "
             "through R(-az, el, -theta), by rotation averaging; needs a "
             "cache made with --augment=flip; evaluates the un-flipped "
             "samples)");
}

std::vector<std::string> SplitList(const std::string& list) {
  std::vector<std::string> items;
  if (list.empty()) return items;
  size_t start = 0;
  while (true) {
    const size_t comma = list.find(',', start);
    items.push_back(list.substr(start, comma - start));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return items;
}

std::string FileStem(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  std::string name = slash == std::string::npos ? path : path.substr(slash + 1);
  const size_t dot = name.find_last_of('.');
  if (dot != std::string::npos && dot > 0) name = name.substr(0, dot);
  return name;
}

// The runs' names: --names, else each input file's stem.
std::vector<std::string> RunNames(const std::vector<std::string>& paths,
                                  const std::string& names_flag) {
  if (!names_flag.empty()) return SplitList(names_flag);
  std::vector<std::string> names;
  for (const std::string& path : paths) names.push_back(FileStem(path));
  return names;
}

// One name per input file (`what`: "prediction", "heads", "detection"),
// none empty, no two alike; "" when they are.
std::string CheckRunNames(const std::vector<std::string>& names,
                          size_t num_paths, const std::string& names_flag,
                          const char* what) {
  if (names.size() != num_paths) {
    return "--names='" + names_flag + "' has " + std::to_string(names.size()) +
           " names for " + std::to_string(num_paths) + " " + what + " files";
  }
  std::set<std::string> seen;
  for (const std::string& name : names) {
    if (name.empty()) return "--names='" + names_flag + "': empty run name";
    if (!seen.insert(name).second) {
      return "run name '" + name +
             "' appears twice (give distinct names with --names=a,b,...)";
    }
  }
  return "";
}

struct EvalOptions {
  std::vector<std::string> prediction_paths;
  std::string ground_truth_path;
  std::vector<std::string> names;  // one per prediction file
  std::string output_directory;
  eval::PoseCsvOptions csv;  // for every CSV read
  EvalCommandOptions flags;  // as given, for the messages

  static EvalOptions FromFlags(const EvalCommandOptions& cmd) {
    EvalOptions options;
    options.flags = cmd;
    options.prediction_paths = SplitList(cmd.predictions);
    options.ground_truth_path = cmd.ground_truth;
    options.names = RunNames(options.prediction_paths, cmd.names);
    options.output_directory = cmd.out;
    options.csv.units = cmd.units;
    options.csv.id_columns = SplitList(cmd.id_columns);
    return options;
  }

  // The first problem with the options, as one line, or nullopt.
  std::optional<std::string> Check() const {
    if (prediction_paths.empty()) {
      return "--predictions is required (comma-separated prediction CSVs)";
    }
    for (const std::string& path : prediction_paths) {
      if (path.empty()) {
        return "--predictions='" + flags.predictions +
               "': empty file name in the list";
      }
    }
    if (ground_truth_path.empty()) return "--ground_truth is required";
    if (output_directory.empty()) return "--out is required (output directory)";
    std::set<std::string> id_columns;
    for (const std::string& column : csv.id_columns) {
      if (column.empty()) {
        return "--id_columns='" + flags.id_columns +
               "': empty column name in the list";
      }
      if (!id_columns.insert(column).second) {
        return "--id_columns='" + flags.id_columns + "': column '" + column +
               "' appears twice";
      }
    }
    const std::string problem = CheckRunNames(names, prediction_paths.size(),
                                              flags.names, "prediction");
    if (!problem.empty()) return problem;
    return std::nullopt;
  }
};

// One run: a name and its predictions for the shared ground truth.
struct Run {
  std::string name;
  std::vector<eval::PosePrediction> predictions;
};

// Checks every run against the ground truth and evaluates it. Returns false
// with *error naming the first mismatch.
bool EvaluateRuns(const std::vector<Run>& runs,
                  const std::vector<eval::PoseGroundTruth>& ground_truth,
                  std::vector<eval::NamedReport>* reports, std::string* error) {
  for (const Run& run : runs) {
    if (auto problem =
            eval::CheckPredictionsMatch(run.predictions, ground_truth)) {
      *error = *problem;
      return false;
    }
  }
  for (const Run& run : runs) {
    reports->push_back(
        {run.name, eval::EvaluatePredictions(run.predictions, ground_truth),
         eval::EvaluatePredictedDistributions(run.predictions, ground_truth)});
  }
  return true;
}

// Writes the five outputs (the runs' predictions go to per_sample.csv) and
// prints the tables.
int WriteAndPrint(const std::vector<eval::NamedReport>& reports,
                  std::vector<Run> runs,
                  const std::vector<eval::PoseGroundTruth>& ground_truth,
                  const std::string& output_directory) {
  std::vector<std::vector<eval::PosePrediction>> predictions;
  for (Run& run : runs) predictions.push_back(std::move(run.predictions));
  std::string error;
  if (!eval::WriteEvalResults(output_directory, reports, predictions,
                              ground_truth, &error)) {
    return Fail(error);
  }
  std::cout << eval::ResultsMarkdown(reports);
  std::cout << "\nWrote " << output_directory << "/{"
            << eval::kResultsMarkdownFile << "," << eval::kResultsCsvFile << ","
            << eval::kResultsJsonFile << "," << eval::kMedianErrorChartFile
            << "," << eval::kPerSampleFile << "}" << std::endl;
  return 0;
}

// The detection mode's checks: its own flags, and none of the other modes'.
std::string CheckDetectionMode(const EvalCommandOptions& o) {
  if (!o.heads.empty() || !o.predictions.empty() || !o.ground_truth.empty() ||
      !o.cache.empty()) {
    return "--detections is a mode of its own: give either --detections "
           "with --dataset and --split, --heads with --cache, or "
           "--predictions with --ground_truth";
  }
  if (o.units != eval::AngleUnits::kUnspecified || !o.id_columns.empty() ||
      o.flip_tta) {
    return "--units, --id_columns and --tta do not apply to --detections "
           "(its angles are degrees; predict applies --tta)";
  }
  if (o.dataset.empty()) {
    return "--detections needs --dataset (the ground truth's PASCAL3D+ "
           "directory)";
  }
  if (o.split.empty()) {
    return "--detections needs --split (e.g. pascal_val)";
  }
  if (o.out.empty()) return "--out is required (output directory)";
  const std::vector<std::string> paths = SplitList(o.detections);
  for (const std::string& path : paths) {
    if (path.empty()) {
      return "--detections='" + o.detections + "': empty file name in the list";
    }
  }
  return CheckRunNames(RunNames(paths, o.names), paths.size(), o.names,
                       "detection");
}

std::string EvalCommandOptions::Check() const {
  if (!detections.empty()) return CheckDetectionMode(*this);
  if (!dataset.empty() || !split.empty()) {
    return "--dataset and --split belong to --detections";
  }
  if (heads.empty()) return EvalOptions::FromFlags(*this).Check().value_or("");
  const std::vector<std::string> head_paths = SplitList(heads);
  if (cache.empty()) return "--heads needs --cache (the test feature cache)";
  if (out.empty()) return "--out is required (output directory)";
  if (!predictions.empty() || !ground_truth.empty()) {
    return "give either --heads with --cache, or --predictions with "
           "--ground_truth";
  }
  if (units != eval::AngleUnits::kUnspecified || !id_columns.empty()) {
    return "--units and --id_columns apply to --predictions and "
           "--ground_truth CSVs, not to --heads";
  }
  return CheckRunNames(RunNames(head_paths, names), head_paths.size(), names,
                       "heads");
}

// `posereg eval --heads=H1.h5[,H2.h5] --cache=TEST.h5`: every head file is a
// run; each cache sample is predicted by its class's head.
int RunEvalHeads(const EvalCommandOptions& cmd) {
  const std::vector<std::string> head_paths = SplitList(cmd.heads);
  const std::vector<std::string> names = RunNames(head_paths, cmd.names);
  try {
    const features::FeatureCache cache = features::ReadFeatureCache(cmd.cache);
    // A flip-augmented cache's mirrored rows are augmentation of its
    // objects, not more test objects: they are fused into their direct
    // rows' predictions (--tta=flip) or left out.
    const std::vector<train::MirrorPair> pairs = train::FindMirrorPairs(cache);
    if (cmd.flip_tta) {
      if (pairs.empty()) {
        return Fail(
            "eval: --tta=flip: " + cmd.cache +
            " has no mirror pairs (a sample '<id>' with a sample '<id>" +
            train::kMirrorSuffix +
            "' of the same object); make the cache with "
            "posereg cache --augment=flip");
      }
    }
    std::vector<eval::PoseGroundTruth> ground_truth =
        train::CacheGroundTruth(cache, cmd.cache);
    std::vector<Run> runs;
    for (size_t h = 0; h < head_paths.size(); ++h) {
      const train::HeadSet heads = train::LoadHeads(head_paths[h]);
      Run run;
      run.name = names[h];
      run.predictions =
          train::PredictCacheWithHeads(heads, head_paths[h], cache, cmd.cache);
      if (!pairs.empty()) {
        run.predictions =
            cmd.flip_tta ? train::FuseMirrorPredictions(run.predictions, pairs)
                         : train::UnmirroredRows(run.predictions, pairs);
      }
      runs.push_back(std::move(run));
    }
    if (!pairs.empty()) {
      const int64_t unpaired =
          cache.num_samples - 2 * static_cast<int64_t>(pairs.size());
      if (cmd.flip_tta) {
        ground_truth = train::DirectRows(ground_truth, pairs);
        std::cout << "tta=flip: " << pairs.size()
                  << " samples fused with their mirror images (" << unpaired
                  << " samples without a mirror pair not evaluated)\n";
      } else {
        ground_truth = train::UnmirroredRows(ground_truth, pairs);
        std::cout << "the cache is flip-augmented: its " << pairs.size()
                  << " mirror images are not evaluated as objects of their "
                     "own (--tta=flip fuses them with the direct samples)\n";
      }
    }
    std::vector<eval::NamedReport> reports;
    std::string error;
    if (!EvaluateRuns(runs, ground_truth, &reports, &error)) return Fail(error);
    return WriteAndPrint(reports, std::move(runs), ground_truth, cmd.out);
  } catch (const std::exception& e) {
    return Fail(std::string("eval: ") + e.what());
  }
}

// `posereg eval --detections=D1.csv[,D2.csv] --dataset=DIR --split=S`:
// every detections file is a run against the split's objects.
int RunEvalDetections(const EvalCommandOptions& cmd) {
  const std::vector<std::string> paths = SplitList(cmd.detections);
  const std::vector<std::string> names = RunNames(paths, cmd.names);
  std::string error;
  data::Dataset dataset;
  if (!data::LoadDataset(cmd.dataset, data::DatasetOptions(), &dataset,
                         &error)) {
    return Fail("eval: --dataset: " + error);
  }
  eval::DetectionSplit split;
  if (!eval::LoadDetectionSplit(dataset, cmd.split, &split, &error)) {
    return Fail("eval: --split: " + error);
  }
  // Every file is read and checked before anything is printed: bad input
  // gets one line.
  std::vector<eval::NamedDetectionReport> reports;
  std::vector<std::string> notes;
  for (size_t i = 0; i < paths.size(); ++i) {
    std::vector<eval::DetectionRow> rows;
    eval::DetectionCsvInfo info;
    if (!eval::ReadDetectionsCsv(paths[i], eval::DetectionCsvKind::kPosed,
                                 &rows, &error, &info)) {
      return Fail("eval: " + error);
    }
    std::vector<eval::Detection> detections;
    for (const eval::DetectionRow& row : rows) {
      if (!split.images.count(row.detection.image_id)) {
        return Fail("eval: " + row.source.file + ":" +
                    std::to_string(row.source.line) + ": field 'image': '" +
                    row.image + "' (image id '" + row.detection.image_id +
                    "') is not an image of split " + cmd.split + " of " +
                    cmd.dataset);
      }
      detections.push_back(row.detection);
    }
    if (!info.ignored_columns.empty()) {
      std::string list;
      for (const std::string& c : info.ignored_columns) {
        list += (list.empty() ? "" : ", ") + (c.empty() ? "(unnamed)" : c);
      }
      notes.push_back(paths[i] + ": ignoring columns " + list);
    }
    reports.push_back(
        {names[i], eval::EvaluateDetectionRun(detections, split.ground_truth)});
  }
  for (const std::string& note : notes) std::cout << note << "\n";
  std::cout << "ground truth: " << split.ground_truth.size() << " objects in "
            << split.images.size() << " images of split " << cmd.split << " ("
            << split.num_difficult << " difficult, left out of the metrics; "
            << split.num_without_viewpoint
            << " without a viewpoint: detectable, never a correct view)\n\n";
  if (!eval::WriteDetectionEvalResults(cmd.out, reports, &error)) {
    return Fail("eval: " + error);
  }
  std::cout << eval::ResultsMarkdown(reports);
  std::cout << "\nWrote " << cmd.out << "/{" << eval::kResultsMarkdownFile
            << "," << eval::kResultsCsvFile << "," << eval::kResultsJsonFile
            << "}" << std::endl;
  return 0;
}

int RunEval(int argc, char** argv) {
  EvalCommandOptions cmd;
  if (const int status = ParseAndCheckCommandOptions("eval", argc, argv, &cmd))
    return status;
  if (!cmd.detections.empty()) return RunEvalDetections(cmd);
  if (!cmd.heads.empty()) return RunEvalHeads(cmd);
  const EvalOptions options = EvalOptions::FromFlags(cmd);

  // The readers' notes (ignored columns) are printed once every file was
  // read and matched: bad input still gets one line.
  std::vector<std::string> notes;
  std::string error;
  std::vector<eval::PoseGroundTruth> ground_truth;
  eval::PoseCsvInfo info;
  if (!eval::ReadGroundTruthCsv(options.ground_truth_path, options.csv,
                                &ground_truth, &error, &info)) {
    return Fail(error);
  }
  notes.insert(notes.end(), info.notes.begin(), info.notes.end());
  if (ground_truth.empty()) {
    return Fail(options.ground_truth_path + ": no samples after the header");
  }
  std::vector<Run> runs;
  for (size_t i = 0; i < options.prediction_paths.size(); ++i) {
    Run run;
    run.name = options.names[i];
    if (!eval::ReadPredictionsCsv(options.prediction_paths[i], options.csv,
                                  &run.predictions, &error, &info)) {
      return Fail(error);
    }
    notes.insert(notes.end(), info.notes.begin(), info.notes.end());
    runs.push_back(std::move(run));
  }
  std::vector<eval::NamedReport> reports;
  if (!EvaluateRuns(runs, ground_truth, &reports, &error)) return Fail(error);
  for (const std::string& note : notes) std::cout << note << "\n";
  return WriteAndPrint(reports, std::move(runs), ground_truth,
                       options.output_directory);
}

POSEREG_COMMAND(
    60, "eval", "MedErr and Acc@pi/6 per category, paper tables and a chart",
    "posereg eval --predictions=PRED.csv[,PRED2.csv...] --ground_truth=GT.csv "
    "[--units=degrees|radians] [--id_columns=a,b] [--names=a,b] --out=DIR\n"
    "posereg eval --heads=HEADS.h5[,HEADS2.h5...] --cache=TEST.h5 "
    "[--tta=flip] [--names=a,b] --out=DIR\n"
    "posereg eval --detections=PRED.csv[,PRED2.csv...] --dataset=DIR "
    "--split=pascal_val [--names=a,b] --out=DIR\n\n"
    "CSV (RFC 4180, quoted fields allowed) columns: sample_id (or id),\n"
    "class (or class_name, category), then azimuth,elevation,theta (unit:\n"
    "--units; azimuth_deg,... or azimuth_rad,... state it) or r11,...,r33\n"
    "(row-major R = Rz(theta) Rx(elevation - pi/2) Rz(-azimuth), 4 printed\n"
    "decimals suffice); the form is read from the header, other columns are\n"
    "ignored (a note lists them). --id_columns=voc_image_id,object_index\n"
    "joins columns with '_' into the sample id (the project's VOC object\n"
    "ids), e.g. for the PASCAL3D+ pose list. Every ground-truth sample needs\n"
    "exactly one prediction of the same class. Error = |Log(R_gt^T R_pred)|\n"
    "in degrees; MedErr = median per category, Acc@pi/6 = fraction <= 30\n"
    "deg; 'mean' = mean over the categories present (the paper's number when\n"
    "all 12 are). Writes DIR/results.md, results.csv, results.json,\n"
    "medErr.png, per_sample.csv (every sample's error and angles) and\n"
    "prints the Markdown tables.\n"
    "--detections: joint detection and pose (docs/eval.md): per image,\n"
    "detections in file order match their best-IoU ground truth (IoU >=\n"
    "0.5, +1 widths, not yet matched; difficult objects removed); AP, AVP_N\n"
    "(azimuth in the right one of N bins) and ARP_pi/6 (geodesic error < 30\n"
    "deg) by VOC all-point interpolation; MedErr of each non-difficult box's\n"
    "largest-IoU detection (boxes no detection overlaps counted apart).\n"
    "Writes DIR/results.md, results.csv, results.json.",
    RunEval);

}  // namespace
}  // namespace posereg::apps
