// Pose CSV files for `posereg eval --predictions=... --ground_truth=...`.
//
// Records as RFC 4180 defines them (util::SplitCsvRecord): fields separated
// by commas; a field in double quotes may hold commas, line breaks and
// doubled quotes ("" is one literal quote), header names included. A record
// whose quoted field spans lines is reported at its first line. Blanks
// around every field are trimmed; blank lines are skipped; a UTF-8 byte-order
// mark is dropped.
//
// The first record is the header. Columns, in any order, matched case-
// insensitively after trimming blanks, under these names (aliases):
//   sample id   sample_id, id
//   class       class, class_name, category, category_name, cls
//   viewpoint   azimuth, elevation, theta            (unit: options.units)
//               azimuth_deg, elevation_deg, theta_deg   (degrees)
//               azimuth_rad, elevation_rad, theta_rad   (radians)
//               R = Rz(t) Rx(e - pi/2) Rz(-a), the conventions doc's
//   matrix      r11, r12, r13, r21, ..., r33   (the same world-to-camera R,
//               row-major)
// `az`, `el`, `ct` are deliberately not aliases: the seed paper writes
// R(az, el, ct) = Rz(ct) Rx(el) Rz(az), another parameterisation with other
// errors (../shared/docs/pascal3d_conventions.md), so such a file must say
// which one it follows by its column names.
// The form (viewpoint or matrix) is detected from the header; both forms at
// once, a missing column, or one quantity given twice (azimuth and
// azimuth_deg) are errors. Every other column (a score, a pandas index
// column with an empty name or "Unnamed: 0") is ignored and listed in
// PoseCsvInfo::ignored_columns.
//
// Sample ids. Without options.id_columns the sample id column is required.
// With it (--id_columns=voc_image_id,object_index), a file holding all those
// columns gets the ids
//   field(id_columns[0]) + "_" + field(id_columns[1]) + "_" + ...
// (trimmed texts, verbatim), which is how the project names a VOC object:
// "<voc_image_id>_<one-based object_index>" (data::ObjectSample::sample_id,
// render::PoseListEntry::source_id), so the shared pose list
// voc12val_easy_poses.csv matches a cache's or the project's ground truth;
// a sample id column there is ignored. A file with none of the id columns
// uses its sample id column; with some of them, the missing one is an error.
//
// Units (viewpoint form). The unit is explicit when options.units is given
// or a column name states it (*_deg, *_rad; one unit for the whole file);
// the two must agree. Otherwise degrees are assumed, and a file whose every
// angle lies in [-2 pi, 2 pi] is refused: it looks like radians (a one-row
// file of small angles in degrees passes with units = kDegrees).
//
// Matrices. A printed rotation is an exact R rounded to d decimals,
// M = R + E with |E_ij| <= delta = 0.5 * 10^-d. With r_i, e_j the columns of
// R and E (|r_i| = 1, |e_j| <= sqrt(3) delta):
//   (M^T M - I)_ij = r_i.e_j + e_i.r_j + e_i.e_j,
//   |M^T M - I|_ij <= 2 sqrt(3) delta + 3 delta^2;
// and det M = det(I + F) with F = R^T E, |F_ij| = |r_i.e_j| <= f = sqrt(3)
// delta, det(I + F) = 1 + tr F + (sum of F's principal 2x2 minors) + det F,
//   |det M - 1| <= 3 f + 6 f^2 + 6 f^3.
// For d = 4 (MATLAB's default print, delta = 5e-5) the bounds are 1.733e-4
// and 2.599e-4; kRotationTolerance = 3e-4 lies above both, so every
// 4-decimal print passes (six decimals: 1.7e-6, 2.6e-6), while a matrix 2e-4
// off in scale (1.0002 R: |M^T M - I|_11 = 4.0e-4) fails. Three decimals
// (2.6e-3) are not guaranteed to pass. An accepted M is projected to the
// nearest rotation (so3::ProjectToRotation); to first order that moves it
// from R by the skew part of F, |F|_F / sqrt(2) <= 3 delta / sqrt(2) radians
// (0.006 degrees for d = 4).
//
// Every error is one line "<file>:<line>: field '<name>': <problem>".
#ifndef POSEREG_SRC_EVAL_POSE_CSV_H_
#define POSEREG_SRC_EVAL_POSE_CSV_H_

#include <string>
#include <vector>

#include "src/eval/metrics.h"

namespace posereg::eval {

// Above the bounds for 4-decimal prints derived above (1.733e-4 for
// R^T R - I, 2.599e-4 for det R - 1).
constexpr double kRotationTolerance = 3e-4;

// kViewpoint: the angle columns (in degrees or radians, see Units).
enum class PoseCsvForm { kViewpoint, kRotationMatrix };

enum class AngleUnits { kUnspecified, kDegrees, kRadians };

// "degrees", "radians", or "" for kUnspecified.
const char* AngleUnitsName(AngleUnits units);

struct PoseCsvOptions {
  // --units: the unit of azimuth/elevation/theta columns whose name does
  // not state one. kUnspecified: degrees, with the radians check above.
  AngleUnits units = AngleUnits::kUnspecified;
  // --id_columns: columns joined with '_' into the sample id (see above).
  std::vector<std::string> id_columns;
};

struct PoseCsvInfo {
  PoseCsvForm form = PoseCsvForm::kViewpoint;
  // The unit the angles were read in (viewpoint form; kUnspecified for
  // matrices).
  AngleUnits units = AngleUnits::kUnspecified;
  // Header names of the ignored columns as written ("(unnamed column N)"
  // for an empty name, N one-based).
  std::vector<std::string> ignored_columns;
  // Lines for the user, each starting with the file name, e.g.
  // "P.csv: ignoring columns score, Unnamed: 0".
  std::vector<std::string> notes;
};

// Reads predictions; on failure returns false with *error set and leaves
// *predictions empty. Checks: header, field count, sample ids non-empty and
// unique within the file, class names among the 12 PASCAL3D+ categories,
// finite numbers, units, rotation matrices.
bool ReadPredictionsCsv(const std::string& path, const PoseCsvOptions& options,
                        std::vector<PosePrediction>* predictions,
                        std::string* error, PoseCsvInfo* info = nullptr);

// Same format and checks for the ground truth.
bool ReadGroundTruthCsv(const std::string& path, const PoseCsvOptions& options,
                        std::vector<PoseGroundTruth>* ground_truth,
                        std::string* error, PoseCsvInfo* info = nullptr);

}  // namespace posereg::eval

#endif  // POSEREG_SRC_EVAL_POSE_CSV_H_
