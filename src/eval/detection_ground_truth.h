// The ground truth of `posereg eval --detections` (and the images and
// objects the synthetic detector draws from): every object of a split of a
// PASCAL3D+-layout dataset, read as `posereg cache` and `posereg stats`
// read them (data::ListSamples: objects of the record's annotated class, or
// of any of the 12 for combined records), with no object filtered out:
// difficult objects are kept and flagged (the metrics remove them), and so
// are truncated and occluded ones (the detection protocol keeps them).
// Viewpoints are data::ResolveViewpoint's (fine angles, else the coarse
// azimuth and elevation with theta 0); an object without usable angles has
// has_viewpoint = false.
#ifndef POSEREG_SRC_EVAL_DETECTION_GROUND_TRUTH_H_
#define POSEREG_SRC_EVAL_DETECTION_GROUND_TRUTH_H_

#include <map>
#include <string>
#include <vector>

#include "src/data/dataset.h"
#include "src/eval/detection_metrics.h"

namespace posereg::eval {

struct DetectionImage {
  // Relative to the dataset's image root (DIR for the PASCAL3D+ layout:
  // Images/<cls>_<source>/<filename>; the bare filename for combined
  // records), i.e. what `posereg predict --image_dir=DIR` resolves.
  std::string relative_path;
  int width = 0;  // record.imgsize
  int height = 0;
};

struct DetectionSplit {
  std::string split;
  // In record then object order.
  std::vector<DetectionGroundTruth> ground_truth;
  // Every image of the split by image id (records without objects of the
  // 12 classes included), the first record's when several records (class
  // directories) annotate one image.
  std::map<std::string, DetectionImage> images;
  int num_difficult = 0;
  int num_without_viewpoint = 0;
};

// False with *error for an unknown split (data::ResolveSplit's message).
bool LoadDetectionSplit(const data::Dataset& dataset, const std::string& split,
                        DetectionSplit* out, std::string* error);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_DETECTION_GROUND_TRUTH_H_
