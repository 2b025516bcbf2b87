#include "src/eval/pose_csv.h"

#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <unordered_map>

#include "src/data/pascal3d_types.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "src/util/csv.h"

namespace posereg::eval {
namespace {

constexpr std::array<const char*, 3> kAngleColumns = {"azimuth", "elevation",
                                                      "theta"};
constexpr std::array<const char*, 9> kMatrixColumns = {
    "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"};

// A header name (lower case) and the quantity it stands for.
struct Alias {
  const char* name;
  const char* canonical;
  AngleUnits units;  // stated by the name, angle columns only
};

constexpr AngleUnits kNone = AngleUnits::kUnspecified;
constexpr AngleUnits kDeg = AngleUnits::kDegrees;
constexpr AngleUnits kRad = AngleUnits::kRadians;

// The header comment's table.
constexpr std::array<Alias, 25> kAliases = {{
    {"sample_id", "sample_id", kNone},
    {"id", "sample_id", kNone},
    {"class", "class", kNone},
    {"class_name", "class", kNone},
    {"category", "class", kNone},
    {"category_name", "class", kNone},
    {"cls", "class", kNone},
    {"azimuth", "azimuth", kNone},
    {"azimuth_deg", "azimuth", kDeg},
    {"azimuth_rad", "azimuth", kRad},
    {"elevation", "elevation", kNone},
    {"elevation_deg", "elevation", kDeg},
    {"elevation_rad", "elevation", kRad},
    {"theta", "theta", kNone},
    {"theta_deg", "theta", kDeg},
    {"theta_rad", "theta", kRad},
    {"r11", "r11", kNone},
    {"r12", "r12", kNone},
    {"r13", "r13", kNone},
    {"r21", "r21", kNone},
    {"r22", "r22", kNone},
    {"r23", "r23", kNone},
    {"r31", "r31", kNone},
    {"r32", "r32", kNone},
    {"r33", "r33", kNone},
}};

// Columns that hold a VOC object's image and index, for the hint that
// --id_columns builds the sample id from them.
constexpr std::array<const char*, 4> kIdPartColumns = {
    "voc_image_id", "image_id", "object_index", "object_id"};

std::string Join(const std::vector<std::string>& items, const char* sep) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) {
    if (i > 0) out += sep;
    out += items[i];
  }
  return out;
}

std::string ClassList() {
  std::string list;
  for (const char* name : data::Pascal3dClasses()) {
    if (!list.empty()) list += ", ";
    list += name;
  }
  return list;
}

const Alias* FindAlias(const std::string& lower_name) {
  for (const Alias& alias : kAliases) {
    if (lower_name == alias.name) return &alias;
  }
  return nullptr;
}

// One parsed data row, before it becomes a prediction or a ground truth.
struct PoseRow {
  std::string sample_id;
  int class_id = -1;
  so3::Mat3<double> rotation;
  int line = 0;
};

class PoseCsvReader {
 public:
  PoseCsvReader(const std::string& path, const PoseCsvOptions& options)
      : path_(path), options_(options) {
    for (const std::string& name : options.id_columns) {
      id_names_.push_back(util::ToLower(util::Trim(name)));
    }
  }

  bool Read(std::vector<PoseRow>* rows, std::string* error, PoseCsvInfo* info) {
    std::ifstream in(path_, std::ios::binary);
    if (!in) return Fail(0, "", "cannot open the file", error);
    std::stringstream text;
    text << in.rdbuf();
    util::CsvRecordReader records(text.str());
    std::vector<std::string> fields;
    bool have_header = false;
    std::unordered_map<std::string, int> first_line_of_id;
    using Status = util::CsvRecordReader::Status;
    for (;;) {
      const Status status = records.Next(&fields);
      const int line = records.line();
      if (status == Status::kEnd) break;
      if (status == Status::kUnterminated) {
        const util::CsvRecordReader::OpenQuote& open = records.open_quote();
        const std::string field =
            !have_header ? "column " + std::to_string(open.field + 1)
            : open.field < static_cast<int>(header_.size())
                ? header_[open.field]
                : "";
        return Fail(open.line, field,
                    "the double quote opening this field is never closed "
                    "(a quoted field ends at the next single '\"'; a quote "
                    "inside it is written '\"\"')",
                    error);
      }
      if (status == Status::kMalformed) {
        return Fail(line, "", "malformed quoted field: " + records.problem(),
                    error);
      }
      if (!have_header) {
        if (!ParseHeader(fields, line, error)) return false;
        have_header = true;
        continue;
      }
      PoseRow row;
      if (!ParseRow(fields, line, &row, error)) return false;
      auto [it, inserted] = first_line_of_id.emplace(row.sample_id, line);
      if (!inserted) {
        return Fail(line, IdFieldName(),
                    "duplicate sample '" + row.sample_id + "' (first on line " +
                        std::to_string(it->second) + ")",
                    error);
      }
      rows->push_back(std::move(row));
    }
    if (!have_header) {
      return Fail(0, "",
                  "empty file: expected a header line 'sample_id,class,"
                  "azimuth,elevation,theta' or 'sample_id,class,r11,...,r33'",
                  error);
    }
    if (form_ == PoseCsvForm::kViewpoint && units_assumed_ && !rows->empty() &&
        max_abs_angle_ <= 2 * so3::kPi) {
      return Fail(header_line_, Join(angle_names_, ","),
                  "every angle of the file's " + std::to_string(rows->size()) +
                      " rows lies in [-2 pi, 2 pi], as radians would, and no "
                      "unit was given (degrees are assumed): pass "
                      "--units=radians if they are radians, or "
                      "--units=degrees if they are degrees",
                  error);
    }
    if (info != nullptr) {
      info->form = form_;
      info->units =
          form_ == PoseCsvForm::kViewpoint ? units_ : AngleUnits::kUnspecified;
      info->ignored_columns = ignored_;
      info->notes.clear();
      if (!ignored_.empty()) {
        info->notes.push_back(path_ + ": ignoring columns " +
                              Join(ignored_, ", "));
      }
    }
    return true;
  }

 private:
  bool Fail(int line, const std::string& field, const std::string& problem,
            std::string* error) const {
    std::ostringstream out;
    out << path_;
    if (line > 0) out << ":" << line;
    out << ": ";
    if (!field.empty()) out << "field '" << field << "': ";
    out << problem;
    *error = out.str();
    return false;
  }

  std::string IdFieldName() const {
    if (id_column_ >= 0) return header_[id_column_];
    std::vector<std::string> names;
    for (int c : id_part_columns_) names.push_back(header_[c]);
    return Join(names, "+");
  }

  // The header's columns: known quantities (by alias), id columns, and the
  // rest ignored. Sets the form, the columns to read and the unit.
  bool ParseHeader(const std::vector<std::string>& fields, int line,
                   std::string* error) {
    header_line_ = line;
    header_ = fields;
    num_columns_ = static_cast<int>(fields.size());
    // Lower-case name -> column, for the id columns.
    std::map<std::string, int> column_of_name;
    // Canonical quantity -> column.
    std::map<std::string, int> column_of;
    std::vector<bool> known(fields.size(), false);
    for (size_t i = 0; i < fields.size(); ++i) {
      const std::string name = util::ToLower(fields[i]);
      const int column = static_cast<int>(i);
      if (!name.empty() && !column_of_name.emplace(name, column).second) {
        if (FindAlias(name) != nullptr ||
            std::find(id_names_.begin(), id_names_.end(), name) !=
                id_names_.end()) {
          return Fail(line, fields[i], "column appears twice in the header",
                      error);
        }
      }
      const Alias* alias = FindAlias(name);
      if (alias == nullptr) continue;
      known[i] = true;
      auto [it, inserted] = column_of.emplace(alias->canonical, column);
      if (!inserted) {
        return Fail(line, fields[i],
                    "gives '" + std::string(alias->canonical) +
                        "' again (column " + std::to_string(it->second + 1) +
                        " is '" + fields[it->second] + "')",
                    error);
      }
    }
    auto has = [&](const char* name) { return column_of.count(name) > 0; };
    const bool any_angle =
        std::any_of(kAngleColumns.begin(), kAngleColumns.end(), has);
    const bool any_matrix =
        std::any_of(kMatrixColumns.begin(), kMatrixColumns.end(), has);
    if (any_angle && any_matrix) {
      return Fail(line, "header",
                  "has both viewpoint (azimuth/elevation/theta) and matrix "
                  "(r11..r33) columns; use one form",
                  error);
    }
    if (!any_angle && !any_matrix) {
      std::string hint;
      if (column_of_name.count("az") || column_of_name.count("el")) {
        hint =
            "; az/el/ct are not read as azimuth/elevation/theta (the seed "
            "paper's R(az, el, ct) = Rz(ct) Rx(el) Rz(az) is another "
            "parameterisation): name the columns azimuth,elevation,theta if "
            "they follow R = Rz(theta) Rx(elevation - pi/2) Rz(-azimuth)";
      }
      return Fail(line, "header",
                  "needs columns azimuth,elevation,theta (or azimuth_deg, "
                  "..., azimuth_rad, ...) or r11,...,r33 beside the sample "
                  "id and class" +
                      hint,
                  error);
    }
    form_ = any_angle ? PoseCsvForm::kViewpoint : PoseCsvForm::kRotationMatrix;
    std::vector<const char*> required = {"class"};
    if (any_angle) {
      required.insert(required.end(), kAngleColumns.begin(),
                      kAngleColumns.end());
    } else {
      required.insert(required.end(), kMatrixColumns.begin(),
                      kMatrixColumns.end());
    }
    value_columns_.clear();
    angle_names_.clear();
    for (const char* name : required) {
      auto it = column_of.find(name);
      if (it == column_of.end()) {
        return Fail(line, name, "missing column in the header", error);
      }
      if (std::string(name) == "class") {
        class_column_ = it->second;
      } else {
        value_columns_.push_back({fields[it->second], it->second});
        if (any_angle) angle_names_.push_back(fields[it->second]);
      }
    }
    if (!ParseIdColumns(fields, line, column_of, column_of_name, &known,
                        error)) {
      return false;
    }
    if (any_angle && !ParseUnits(fields, line, column_of, error)) return false;
    ignored_.clear();
    for (size_t i = 0; i < fields.size(); ++i) {
      if (known[i]) continue;
      ignored_.push_back(fields[i].empty()
                             ? "(unnamed column " + std::to_string(i + 1) + ")"
                             : fields[i]);
    }
    return true;
  }

  // The sample id: the sample id column, or options_.id_columns joined (see
  // the header comment). Marks the id columns known; an unused sample id
  // column stays unknown (ignored).
  bool ParseIdColumns(const std::vector<std::string>& fields, int line,
                      const std::map<std::string, int>& column_of,
                      const std::map<std::string, int>& column_of_name,
                      std::vector<bool>* known, std::string* error) {
    id_column_ = -1;
    id_part_columns_.clear();
    std::vector<std::string> missing;
    for (size_t k = 0; k < id_names_.size(); ++k) {
      auto it = column_of_name.find(id_names_[k]);
      if (it == column_of_name.end()) {
        missing.push_back(options_.id_columns[k]);
      } else {
        id_part_columns_.push_back(it->second);
      }
    }
    auto sample_id = column_of.find("sample_id");
    if (!options_.id_columns.empty() && !id_part_columns_.empty()) {
      if (!missing.empty()) {
        return Fail(line, missing.front(),
                    "missing column in the header (--id_columns=" +
                        Join(options_.id_columns, ",") + " names it)",
                    error);
      }
      if (sample_id != column_of.end()) (*known)[sample_id->second] = false;
      for (int c : id_part_columns_) (*known)[c] = true;
      return true;
    }
    id_part_columns_.clear();
    if (sample_id != column_of.end()) {
      id_column_ = sample_id->second;
      return true;
    }
    if (!options_.id_columns.empty()) {
      return Fail(line, "sample_id",
                  "missing column in the header (or 'id'), and none of "
                  "--id_columns=" +
                      Join(options_.id_columns, ",") + " is there either",
                  error);
    }
    std::vector<std::string> parts;
    for (const std::string& name : fields) {
      if (std::find(kIdPartColumns.begin(), kIdPartColumns.end(),
                    util::ToLower(name)) != kIdPartColumns.end()) {
        parts.push_back(name);
      }
    }
    if (parts.empty()) {
      return Fail(line, "sample_id",
                  "missing column in the header (or 'id'; --id_columns=a,b "
                  "builds the id from other columns, joined with '_')",
                  error);
    }
    return Fail(line, "sample_id",
                "missing column in the header (or 'id'); build the id from " +
                    Join(parts, " and ") +
                    " with --id_columns=" + Join(parts, ",") +
                    " (joined with '_', as the project names VOC objects)",
                error);
  }

  // The unit of the angle columns: stated by their names, options_.units,
  // or assumed degrees.
  bool ParseUnits(const std::vector<std::string>& fields, int line,
                  const std::map<std::string, int>& column_of,
                  std::string* error) {
    std::optional<std::pair<AngleUnits, int>> stated;  // unit, column
    for (const char* name : kAngleColumns) {
      const int c = column_of.at(name);
      const AngleUnits units = FindAlias(util::ToLower(fields[c]))->units;
      if (units == AngleUnits::kUnspecified) continue;
      if (stated && stated->first != units) {
        return Fail(line, fields[c],
                    std::string("the column name says ") +
                        AngleUnitsName(units) + " but '" +
                        fields[stated->second] + "' says " +
                        AngleUnitsName(stated->first) + "; one unit per file",
                    error);
      }
      if (!stated) stated = {units, c};
    }
    units_assumed_ = false;
    if (stated) {
      if (options_.units != AngleUnits::kUnspecified &&
          options_.units != stated->first) {
        return Fail(line, fields[stated->second],
                    std::string("--units=") + AngleUnitsName(options_.units) +
                        " was given but the column name says " +
                        AngleUnitsName(stated->first),
                    error);
      }
      units_ = stated->first;
    } else if (options_.units != AngleUnits::kUnspecified) {
      units_ = options_.units;
    } else {
      units_ = AngleUnits::kDegrees;
      units_assumed_ = true;
    }
    return true;
  }

  bool ParseNumber(const std::string& text, const std::string& field, int line,
                   double* value, std::string* error) const {
    if (text.empty()) return Fail(line, field, "empty value", error);
    errno = 0;
    char* end = nullptr;
    const double parsed = std::strtod(text.c_str(), &end);
    if (end != text.c_str() + text.size()) {
      return Fail(line, field, "'" + text + "' is not a number", error);
    }
    if (!std::isfinite(parsed)) {
      return Fail(line, field, "value '" + text + "' is not finite", error);
    }
    *value = parsed;
    return true;
  }

  bool ParseRow(const std::vector<std::string>& fields, int line, PoseRow* row,
                std::string* error) {
    if (static_cast<int>(fields.size()) != num_columns_) {
      return Fail(line, "",
                  "expected " + std::to_string(num_columns_) +
                      " comma-separated fields as in the header, "
                      "found " +
                      std::to_string(fields.size()),
                  error);
    }
    row->line = line;
    if (id_column_ >= 0) {
      row->sample_id = fields[id_column_];
      if (row->sample_id.empty()) {
        return Fail(line, header_[id_column_], "empty sample id", error);
      }
    } else {
      row->sample_id.clear();
      for (size_t k = 0; k < id_part_columns_.size(); ++k) {
        const int c = id_part_columns_[k];
        if (fields[c].empty()) {
          return Fail(line, header_[c], "empty value (part of the sample id)",
                      error);
        }
        if (k > 0) row->sample_id += "_";
        row->sample_id += fields[c];
      }
    }
    const std::string& class_name = fields[class_column_];
    row->class_id = data::Pascal3dClassId(class_name);
    if (row->class_id < 0) {
      return Fail(line, header_[class_column_],
                  "unknown class '" + class_name + "' (expected one of " +
                      ClassList() + ")",
                  error);
    }
    std::array<double, 9> values{};
    for (size_t i = 0; i < value_columns_.size(); ++i) {
      if (!ParseNumber(fields[value_columns_[i].second],
                       value_columns_[i].first, line, &values[i], error)) {
        return false;
      }
    }
    if (form_ == PoseCsvForm::kViewpoint) {
      for (int i = 0; i < 3; ++i) {
        max_abs_angle_ = std::max(max_abs_angle_, std::abs(values[i]));
      }
      if (units_ != AngleUnits::kRadians) {
        for (int i = 0; i < 3; ++i) values[i] = so3::DegToRad(values[i]);
      }
      row->rotation = so3::ViewpointToRotation(values[0], values[1], values[2]);
      return true;
    }
    so3::Mat3<double> m;
    for (int i = 0; i < 9; ++i) m(i / 3, i % 3) = values[i];
    if (!so3::IsRotation(m, kRotationTolerance)) {
      const double orthogonality =
          (m.transpose() * m - so3::Mat3<double>::Identity())
              .cwiseAbs()
              .maxCoeff();
      std::ostringstream problem;
      problem << "not a rotation matrix: max |R^T R - I| = " << orthogonality
              << ", det R = " << m.determinant() << " (tolerance "
              << kRotationTolerance << ")";
      return Fail(line, "r11..r33", problem.str(), error);
    }
    row->rotation = so3::ProjectToRotation(m);
    return true;
  }

  std::string path_;
  PoseCsvOptions options_;
  std::vector<std::string> id_names_;  // options_.id_columns, lower case
  PoseCsvForm form_ = PoseCsvForm::kViewpoint;
  std::vector<std::string> header_;  // as written, trimmed
  int header_line_ = 0;
  int num_columns_ = 0;
  int id_column_ = -1;                // the sample id column, or
  std::vector<int> id_part_columns_;  // the --id_columns
  int class_column_ = 0;
  std::vector<std::pair<std::string, int>> value_columns_;  // name, column
  std::vector<std::string> angle_names_;
  std::vector<std::string> ignored_;
  AngleUnits units_ = AngleUnits::kDegrees;
  bool units_assumed_ = false;
  double max_abs_angle_ = 0;  // over the file, in the file's unit
};

template <typename Pose>
bool ReadPoses(const std::string& path, const PoseCsvOptions& options,
               std::vector<Pose>* poses, std::string* error,
               PoseCsvInfo* info) {
  poses->clear();
  std::vector<PoseRow> rows;
  PoseCsvReader reader(path, options);
  if (!reader.Read(&rows, error, info)) return false;
  poses->reserve(rows.size());
  for (PoseRow& row : rows) {
    Pose pose;
    pose.sample_id = std::move(row.sample_id);
    pose.class_id = row.class_id;
    pose.rotation = row.rotation;
    pose.source.file = path;
    pose.source.line = row.line;
    poses->push_back(std::move(pose));
  }
  return true;
}

}  // namespace

const char* AngleUnitsName(AngleUnits units) {
  switch (units) {
    case AngleUnits::kDegrees:
      return "degrees";
    case AngleUnits::kRadians:
      return "radians";
    case AngleUnits::kUnspecified:
      break;
  }
  return "";
}

bool ReadPredictionsCsv(const std::string& path, const PoseCsvOptions& options,
                        std::vector<PosePrediction>* predictions,
                        std::string* error, PoseCsvInfo* info) {
  return ReadPoses(path, options, predictions, error, info);
}

bool ReadGroundTruthCsv(const std::string& path, const PoseCsvOptions& options,
                        std::vector<PoseGroundTruth>* ground_truth,
                        std::string* error, PoseCsvInfo* info) {
  return ReadPoses(path, options, ground_truth, error, info);
}

}  // namespace posereg::eval
