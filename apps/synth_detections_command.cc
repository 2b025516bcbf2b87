// posereg synth-dets: a synthetic detector's boxes file for a split of
// a PASCAL3D+-layout dataset (src/eval/synthetic_detections.h: ground-truth
// boxes with jitter, missed objects, duplicates and scored false
// positives), in the format `posereg predict --detections` reads, with the
// image column relative to the dataset directory:
//   posereg synth-dets --dataset=DIR --split=S --out=DETS.csv
//   posereg predict --detections=DETS.csv --image_dir=DIR ... --out=P.csv
//   posereg eval --detections=P.csv --dataset=DIR --split=S --out=RES
#include <cstdio>
#include <string>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/data/dataset.h"
#include "src/eval/detection_ground_truth.h"
#include "src/eval/detections_csv.h"
#include "src/eval/synthetic_detections.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {
namespace {

struct SynthDetsCommandOptions {
  std::string dataset;
  std::string split;
  std::string out;
  eval::SyntheticDetectorOptions detector;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

void SynthDetsCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "dataset", &dataset);
  flags->Add("split", &split,
             "Split expression whose images get detections, e.g. pascal_val");
  flags->Add("out", &out, "Boxes CSV to write (image,class,score,x1,y1,x2,y2)");
  AddSharedFlag(flags, "seed", &detector.seed);
  flags->Add("miss_rate", &detector.miss_rate,
             "Probability that an object gets no detection");
  flags->Add("box_jitter", &detector.box_jitter,
             "Standard deviation of each box side's shift, as a fraction of "
             "the box's width (x) or height (y)");
  flags->Add("duplicate_rate", &detector.duplicate_rate,
             "Probability that a detected object gets a second, lower-scored "
             "box");
  flags->Add("false_positives_per_image", &detector.false_positives_per_image,
             "Mean (Poisson) number of boxes per image away from every object");
}

std::string SynthDetsCommandOptions::Check() const {
  if (dataset.empty()) return "--dataset is required";
  if (split.empty()) return "--split is required (e.g. pascal_val)";
  if (out.empty()) return "--out is required (the boxes CSV to write)";
  const util::OptionError problem = detector.Check();
  // The flags are named as the fields.
  return problem.ok() ? "" : "--" + problem.Message();
}

int RunSynthDets(int argc, char** argv) {
  SynthDetsCommandOptions cmd;
  if (const int status =
          ParseAndCheckCommandOptions("synth-dets", argc, argv, &cmd))
    return status;
  std::string error;
  data::Dataset dataset;
  if (!data::LoadDataset(cmd.dataset, data::DatasetOptions(), &dataset,
                         &error)) {
    return Fail("synth-dets: --dataset: " + error);
  }
  eval::DetectionSplit split;
  if (!eval::LoadDetectionSplit(dataset, cmd.split, &split, &error)) {
    return Fail("synth-dets: --split: " + error);
  }
  const std::vector<eval::DetectionRow> rows =
      eval::SynthesizeDetections(split, cmd.detector);
  if (!util::WriteFileAtomically(cmd.out, eval::DetectionBoxesCsv(rows),
                                 &error)) {
    return Fail("synth-dets: " + error);
  }
  std::printf(
      "synth-dets: %zu detections for %zu objects in %zu images of "
      "split %s -> %s\n",
      rows.size(), split.ground_truth.size(), split.images.size(),
      cmd.split.c_str(), cmd.out.c_str());
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    62, "synth-dets",
    "A synthetic detector's boxes for a dataset split (jitter, misses, false "
    "positives)",
    "Usage: posereg synth-dets --dataset=DIR --split=S --out=DETS.csv "
    "[--seed=1] [--miss_rate=0.1] [--box_jitter=0.05] [--duplicate_rate=0.05] "
    "[--false_positives_per_image=0.5]\n\n"
    "Every object of the split (difficult ones too) gets, unless missed, its "
    "box with each side moved by N(0, box_jitter * side), clipped to the "
    "image, score U(0.3, 1), and maybe a duplicate of score U(0, 0.6); every "
    "image gets Poisson(false_positives_per_image) boxes of classes of the "
    "split that overlap no object (IoU < 0.3), score U(0, 0.7). The image "
    "column is relative to DIR, so that posereg predict --detections=DETS.csv "
    "--image_dir=DIR predicts their poses (docs/eval.md).",
    RunSynthDets);

}  // namespace posereg::apps
