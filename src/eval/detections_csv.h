// Detection files: the detector's boxes that `posereg predict --detections`
// reads, and the posed detections it writes and `posereg eval --detections`
// reads (docs/predict.md, docs/eval.md).
//
//   boxes:  image,class,score,x1,y1,x2,y2
//   posed:  image,class,score,x1,y1,x2,y2,azimuth,elevation,theta,
//           r11,r12,r13,r21,r22,r23,r31,r32,r33
//
// A header is required; columns are found by name (case-insensitive,
// blanks trimmed) in any order, and other columns are ignored (listed in
// DetectionCsvInfo). Records are RFC 4180 (util::CsvRecordReader; a quoted
// field may hold commas, "" and line breaks, a record is reported at its
// first line). Boxes are PASCAL [x1 y1 x2 y2], one-based inclusive pixels
// (non-integer allowed, x2 >= x1, y2 >= y1); angles are degrees
// (R = Rz(theta) Rx(elevation - 90) Rz(-azimuth)); the score is any finite
// number, higher meaning more confident. A posed file is read by its
// angles: r11..r33, written for the user, are not read.
//
// `image` names the image file (predict: relative to --image_dir); eval
// identifies the image by ImageIdOf(image), the file name without
// directory and extension, which is the PASCAL3D+ record's image id.
//
// Every error is one line "<file>:<line>: field '<name>': <problem>".
#ifndef POSEREG_SRC_EVAL_DETECTIONS_CSV_H_
#define POSEREG_SRC_EVAL_DETECTIONS_CSV_H_

#include <string>
#include <vector>

#include "src/eval/detection_metrics.h"
#include "src/eval/metrics.h"
#include "src/so3/rotation.h"

namespace posereg::eval {

enum class DetectionCsvKind { kBoxes, kPosed };

struct DetectionRow {
  std::string image;  // the field as written
  // image_id = ImageIdOf(image), class, score, box; the angles for kPosed
  // (0 for kBoxes).
  Detection detection;
  SourceLocation source;
};

struct DetectionCsvInfo {
  std::vector<std::string> ignored_columns;  // header names as written
};

// "Images/car_pascal/2008_000021.jpg" -> "2008_000021"; a name without an
// extension is its own id.
std::string ImageIdOf(const std::string& image);

// Reads a boxes or posed file; false with *error (and *rows empty) on the
// first problem: no header, a required column missing or given twice, a
// field count other than the header's, an empty image, a class that is not
// one of the 12 PASCAL3D+ classes, a value that is not a finite number, a
// box with x2 < x1 or y2 < y1.
bool ReadDetectionsCsv(const std::string& path, DetectionCsvKind kind,
                       std::vector<DetectionRow>* rows, std::string* error,
                       DetectionCsvInfo* info = nullptr);

// The posed file of `rows` (their angles) and `rotations` (one each, the
// rotations the angles are so3::RotationToViewpoint of): score and box in
// the fewest digits (15 to 17) that read back exactly, so score ties stay
// ties; angles with 9 decimals, matrix entries with 12.
std::string PosedDetectionsCsv(const std::vector<DetectionRow>& rows,
                               const std::vector<so3::Mat3<double>>& rotations);

// The boxes file of `rows` (image, class, score, box as above).
std::string DetectionBoxesCsv(const std::vector<DetectionRow>& rows);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_DETECTIONS_CSV_H_
