// A PASCAL3D+-layout dataset in memory (docs/dataset_layout.md): every
// record of Annotations/<cls>_<source>/, the image-set splits, and the
// object-level sample list that later stages (feature caching, stats,
// evaluation) consume.
//
// Split names are "<source>_<set>", e.g. pascal_train, pascal_val,
// imagenet_train, imagenet_val; "<source>" alone is every record of that
// source and "all" is every record. A split expression joins names with
// '+', e.g. "pascal_train+imagenet_train".
#ifndef POSEREG_SRC_DATA_DATASET_H_
#define POSEREG_SRC_DATA_DATASET_H_

#include <Eigen/Core>
#include <array>
#include <map>
#include <string>
#include <vector>

#include "src/data/pascal3d_reader.h"
#include "src/data/pascal3d_types.h"

namespace posereg::data {

struct Dataset {
  std::string root;
  std::vector<Record> records;
  // Class id of the Annotations/<cls>_<source> directory each record came
  // from (its objects of that class are the annotated ones), or -1 for
  // records of a combined file, where objects of all 12 classes count.
  std::vector<int> record_class;
  // Split name -> indices into `records`, ascending.
  std::map<std::string, std::vector<int>> splits;
  // Where each split's membership came from (file paths), for reports.
  std::map<std::string, std::string> split_sources;
  // Images/<cls>_<source>/<filename> is resolved against this directory;
  // empty for combined files (image paths are then the bare filenames).
  std::string images_root;
  // Annotation files that were skipped (unreadable, corrupt, bad fields),
  // and defaults the reader applied.
  SkipCounter skipped_files;
  SkipCounter reader_notes;
};

struct DatasetOptions {
  std::vector<std::string> classes;  // empty: the 12 classes
  std::vector<std::string> sources;  // empty: every <cls>_<source> found
  // A bad annotation file is counted in Dataset::skipped_files (false) or
  // fails the load (true).
  bool fail_on_bad_file = false;
  // Reads at most this many records per annotation directory (0: all), in
  // file-name order; for quick runs.
  size_t max_records_per_dir = 0;
};

// Loads `root`:
// - with an Annotations/ directory: the PASCAL3D+ layout;
// - otherwise, if root/voc12val_records.mat exists: the combined VOC2012 val
//   records as split pascal_val (record_class -1); when
//   root/voc12val_easy_poses.csv exists too, its poses become the objects'
//   viewpoints (see AttachEasyPoses).
// Returns false with a one-line *error naming the path on failure.
bool LoadDataset(const std::string& root, const DatasetOptions& options,
                 Dataset* dataset, std::string* error);

// A dataset from records already in memory (e.g. ReadRecordsFile), all of
// them in split `split_name`; record_class = -1.
Dataset DatasetFromRecords(std::vector<Record> records,
                           const std::string& split_name);

// Sets the viewpoint of each (image id, one-based object index) of `rows`
// (EasyPoseViewpoint). Fails, naming the row, when the image or the object
// does not exist or the class differs.
bool AttachEasyPoses(const std::vector<EasyPoseRow>& rows, Dataset* dataset,
                     std::string* error);

// Record indices of a split expression ("a+b", union, ascending). Fails
// naming the unknown split and listing the available ones.
bool ResolveSplit(const Dataset& dataset, const std::string& expression,
                  std::vector<int>* record_indices, std::string* error);

// Names of the splits that exist, including the implicit "<source>" and
// "all".
std::vector<std::string> AvailableSplits(const Dataset& dataset);

// ----------------------------------------------------------- viewpoints

enum class ViewSource { kNone, kFine, kCoarse };

// Angles to use for an annotated viewpoint, in degrees.
struct ResolvedView {
  ViewSource source = ViewSource::kNone;
  double azimuth = 0;
  double elevation = 0;
  double theta = 0;
};

// The conventions' fallback: the fine angles when present and distance != 0;
// otherwise the coarse angles with theta = 0 when present; otherwise none.
ResolvedView ResolveViewpoint(const Viewpoint& viewpoint);

// R = Rz(t) Rx(e - pi/2) Rz(-a) of angles in degrees.
Eigen::Matrix3d ViewRotation(const ResolvedView& view);

// --------------------------------------------------------------- samples

struct SampleFilter {
  // Union of these split expressions; empty: every record.
  std::vector<std::string> splits;
  std::vector<int> class_ids;  // empty: all 12 classes
  bool require_viewpoint = true;
  // Coarse-only (distance == 0) or partial viewpoints: use the coarse angles
  // with theta = 0 (true) or skip the object (false, counted).
  bool allow_coarse_fallback = true;
  bool exclude_difficult = false;
  bool exclude_truncated = false;
  bool exclude_occluded = false;
  // V&K: drop objects whose stored azimuth, elevation and theta are all 0
  // (which also drops coarse-only annotations, where they are placeholders).
  bool exclude_all_zero_angles = false;
};

// The Viewpoints & Keypoints test protocol: VOC2012 val (pascal_val) objects
// of the class with a viewpoint, not difficult, not truncated, not
// occluded, angles not all zero. 2108 objects on PASCAL3D+ 1.1.
SampleFilter VkTestFilter();

// The seed paper's training set: pascal_train + imagenet_train +
// imagenet_val objects with a viewpoint (coarse fallback allowed), no
// occluded or truncated ones (difficult ones are kept). A dataset need not
// have all three splits: see drop_missing_splits below.
SampleFilter PaperTrainFilter();

// The filter a command-line name selects: "viewpoint" (every object with a
// viewpoint, the SampleFilter defaults), "paper" (PaperTrainFilter) or "vk"
// (VkTestFilter, splits included); false for any other name.
bool SampleFilterByName(const std::string& name, SampleFilter* filter);

// One annotated object, flat: what the feature-caching tool consumes.
struct ObjectSample {
  std::string image_path;  // Images/<cls>_<source>/<filename> (see above)
  std::string image_id;
  int record_index = -1;                      // into Dataset::records
  int object_index = -1;                      // zero-based into Record::objects
  int class_id = -1;                          // into Pascal3dClasses()
  std::array<double, 4> bbox = {0, 0, 0, 0};  // one-based inclusive pixels
  Viewpoint viewpoint;                        // as annotated
  ResolvedView view;                          // the angles used (degrees)
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  // ViewRotation
  int cad_index = 0;
  bool truncated = false;
  bool occluded = false;
  bool difficult = false;
  std::string source;     // "pascal", "imagenet", ...
  std::string sample_id;  // "<image_id>_<one-based object index>"
};

// Objects of the records in the filter's splits whose class is the
// record's annotated class (or any of the 12 for combined records) and
// that pass the filter, in record then object order. Objects dropped by a
// filter rule are counted in *skipped (may be null) under the rule's name.
// Fails (false, *error) only for an unknown split name; with
// drop_missing_splits, unknown splits are left out instead and counted.
bool ListSamples(const Dataset& dataset, const SampleFilter& filter,
                 std::vector<ObjectSample>* samples, std::string* error,
                 SkipCounter* skipped = nullptr,
                 bool drop_missing_splits = false);

// Convenience form with drop_missing_splits = true: splits the dataset
// lacks are left out (counted as "split not in the dataset").
std::vector<ObjectSample> ListSamples(const Dataset& dataset,
                                      const SampleFilter& filter,
                                      SkipCounter* skipped = nullptr);

}  // namespace posereg::data

#endif  // POSEREG_SRC_DATA_DATASET_H_
