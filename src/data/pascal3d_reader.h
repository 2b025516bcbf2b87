// Reads PASCAL3D+ 1.1 annotations (../shared/docs/pascal3d_conventions.md)
// through mat_file.h: per-image records
// (`Annotations/<cls>_<source>/<id>.mat`, struct `record`), combined record
// files (a cell or struct array of records, e.g. voc12val_records.mat),
// image-set lists and the voc12val_easy_poses.csv pose table. CAD models
// (`CAD/<cls>.mat`, `CAD/<cls>/NN.off`): cad_reader.h.
//
// Reading rules (the quirks of the real files):
// - Numbers are read by value whatever their stored class: double, single,
//   (u)int8..64, logical, or char holding digits ("1", " 0.5").
// - Fields the reader does not know are ignored (real files carry many:
//   `database`, `anchors`, `sub_label`, ...).
// - Required fields: record.filename (char), record.imgsize (2 or 3
//   numbers), record.objects (struct array, or an empty array for none),
//   objects(k).class (char), objects(k).bbox (4 numbers). A missing or
//   malformed required field makes the whole file an error that names the
//   file and the field; the object list is never shortened, because object
//   indices (one-based, VOC order) are part of the sample identity.
// - Optional fields and their defaults: truncated / occluded / difficult
//   (false; empty also counts as false), cad_index (0 = none), viewpoint
//   (absent or empty: no viewpoint). Inside a viewpoint every field is
//   optional; which ones were present is recorded in Viewpoint::has_fine /
//   has_coarse so that ResolveViewpoint (dataset.h) can fall back to the
//   coarse view. Defaults that were applied are counted in the optional
//   SkipCounter (reason "defaulted: ...").
// - A file that is not a MAT file, is truncated or corrupt, or lacks the
//   variable, is an error (never a crash): matio's critical messages during
//   the read are captured and reported.
#ifndef POSEREG_SRC_DATA_PASCAL3D_READER_H_
#define POSEREG_SRC_DATA_PASCAL3D_READER_H_

#include <string>
#include <vector>

// The readers of a PASCAL3D+ tree as one header: the CAD readers and
// SkipCounter have their own files.
#include "src/data/cad_reader.h"
#include "src/data/pascal3d_types.h"
#include "src/data/skip_counter.h"

namespace posereg::data {

// Reads the struct `record` of one annotation file. On success fills
// *record (annotation_path = path, image_id = file stem; `source` is left
// for the caller) and returns true; on failure returns false with a one-line
// *error naming the file and field. `notes` (may be null) counts defaults.
bool ReadRecordFile(const std::string& path, Record* record, std::string* error,
                    SkipCounter* notes = nullptr);

// Reads every record of a combined file: `variable` is a cell array of
// record structs or a struct array of records. Records that cannot be read
// are an error (file, element and field named); image_id is the filename
// stem of each record.
bool ReadRecordsFile(const std::string& path, const std::string& variable,
                     std::vector<Record>* records, std::string* error,
                     SkipCounter* notes = nullptr);

// An image-set list: the first whitespace-separated token of each non-empty
// line (so VOC's "<id>  1" class lists work too).
bool ReadImageSet(const std::string& path, std::vector<std::string>* ids,
                  std::string* error);

// One row of voc12val_easy_poses.csv. Angles as stored: whole degrees taken
// mod 360 (so 359 means -1).
struct EasyPoseRow {
  std::string class_name;
  std::string image_id;
  int object_index = 0;  // one-based into the record's objects
  double azimuth = 0;
  double elevation = 0;
  double theta = 0;
};

// The header must be exactly
// "class,voc_image_id,object_index,azimuth_deg,elevation_deg,theta_deg".
bool ReadEasyPosesCsv(const std::string& path, std::vector<EasyPoseRow>* rows,
                      std::string* error);

// The viewpoint a CSV row stands for: azimuth in [0, 360), elevation and
// theta wrapped to (-180, 180]; distance is unknown (NaN), has_fine = true.
Viewpoint EasyPoseViewpoint(const EasyPoseRow& row);

}  // namespace posereg::data

#endif  // POSEREG_SRC_DATA_PASCAL3D_READER_H_
