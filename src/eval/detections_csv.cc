#include "src/eval/detections_csv.h"

#include <glog/logging.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>

#include "src/data/pascal3d_types.h"
#include "src/util/csv.h"

namespace posereg::eval {
namespace {

constexpr const char* kBoxColumns[] = {"image", "class", "score", "x1",
                                       "y1",    "x2",    "y2"};
constexpr const char* kAngleColumns[] = {"azimuth", "elevation", "theta"};
constexpr const char* kMatrixColumns[] = {"r11", "r12", "r13", "r21", "r22",
                                          "r23", "r31", "r32", "r33"};

std::string ClassList() {
  std::string list;
  for (const char* name : data::Pascal3dClasses()) {
    list += (list.empty() ? "" : ", ") + std::string(name);
  }
  return list;
}

class DetectionsReader {
 public:
  DetectionsReader(const std::string& path, DetectionCsvKind kind)
      : path_(path), kind_(kind) {}

  bool Read(std::vector<DetectionRow>* rows, std::string* error,
            DetectionCsvInfo* info) {
    std::ifstream in(path_, std::ios::binary);
    if (!in) return Fail(0, "", "cannot open the file", error);
    std::stringstream buffer;
    buffer << in.rdbuf();
    util::CsvRecordReader records(buffer.str());
    std::vector<std::string> fields;
    bool have_header = false;
    using Status = util::CsvRecordReader::Status;
    for (;;) {
      const Status status = records.Next(&fields);
      const int line = records.line();
      if (status == Status::kEnd) break;
      if (status == Status::kUnterminated) {
        return Fail(line, "",
                    "a double quote opened on this line is never closed (a "
                    "quoted field ends at the next single '\"'; a quote "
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
      DetectionRow row;
      if (!ParseRow(fields, line, &row, error)) return false;
      rows->push_back(std::move(row));
    }
    if (!have_header) {
      return Fail(0, "",
                  std::string("empty file: expected a header line '") +
                      (kind_ == DetectionCsvKind::kBoxes
                           ? "image,class,score,x1,y1,x2,y2"
                           : "image,class,score,x1,y1,x2,y2,azimuth,"
                             "elevation,theta") +
                      "'",
                  error);
    }
    if (info != nullptr) info->ignored_columns = ignored_;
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

  bool ParseHeader(const std::vector<std::string>& fields, int line,
                   std::string* error) {
    header_ = fields;
    std::vector<const char*> wanted(std::begin(kBoxColumns),
                                    std::end(kBoxColumns));
    if (kind_ == DetectionCsvKind::kPosed) {
      wanted.insert(wanted.end(), std::begin(kAngleColumns),
                    std::end(kAngleColumns));
    }
    std::map<std::string, int> column_of;
    for (size_t i = 0; i < fields.size(); ++i) {
      const std::string name = util::ToLower(fields[i]);
      const bool known = std::any_of(wanted.begin(), wanted.end(),
                                     [&](const char* w) { return name == w; });
      if (!known) {
        const bool matrix =
            kind_ == DetectionCsvKind::kPosed &&
            std::any_of(std::begin(kMatrixColumns), std::end(kMatrixColumns),
                        [&](const char* w) { return name == w; });
        if (!matrix) ignored_.push_back(fields[i]);
        continue;
      }
      if (!column_of.emplace(name, static_cast<int>(i)).second) {
        return Fail(line, fields[i],
                    "column given twice (columns " +
                        std::to_string(column_of[name] + 1) + " and " +
                        std::to_string(i + 1) + ")",
                    error);
      }
    }
    for (const char* w : wanted) {
      auto it = column_of.find(w);
      if (it == column_of.end()) {
        std::string names;
        for (const char* n : wanted)
          names += (names.empty() ? "" : ",") + std::string(n);
        return Fail(line, w,
                    "missing column (the header must name " + names + ")",
                    error);
      }
      columns_.push_back(it->second);
    }
    return true;
  }

  bool ParseNumber(const std::vector<std::string>& fields, int column, int line,
                   double* value, std::string* error) const {
    const std::string& text = fields[column];
    const std::string& field = header_[column];
    if (text.empty()) return Fail(line, field, "empty value", error);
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

  bool ParseRow(const std::vector<std::string>& fields, int line,
                DetectionRow* row, std::string* error) const {
    if (fields.size() != header_.size()) {
      return Fail(line, "",
                  "expected " + std::to_string(header_.size()) +
                      " comma-separated fields as in the header, found " +
                      std::to_string(fields.size()),
                  error);
    }
    row->source = {path_, line};
    // columns_ follows kBoxColumns, then kAngleColumns.
    row->image = fields[columns_[0]];
    if (row->image.empty()) {
      return Fail(line, header_[columns_[0]], "empty image name", error);
    }
    Detection& d = row->detection;
    d.image_id = ImageIdOf(row->image);
    const std::string& cls = fields[columns_[1]];
    d.class_id = data::Pascal3dClassId(cls);
    if (d.class_id < 0) {
      return Fail(line, header_[columns_[1]],
                  "unknown class '" + cls +
                      "' (PASCAL3D+ classes: " + ClassList() + ")",
                  error);
    }
    double* numbers[] = {&d.score,         &d.box.x1,   &d.box.y1,
                         &d.box.x2,        &d.box.y2,   &d.azimuth_deg,
                         &d.elevation_deg, &d.theta_deg};
    for (size_t k = 2; k < columns_.size(); ++k) {
      if (!ParseNumber(fields, columns_[k], line, numbers[k - 2], error)) {
        return false;
      }
    }
    if (d.box.x2 < d.box.x1) {
      return Fail(line, header_[columns_[5]],
                  "box " + Show(d.box) + " has x2 < x1", error);
    }
    if (d.box.y2 < d.box.y1) {
      return Fail(line, header_[columns_[6]],
                  "box " + Show(d.box) + " has y2 < y1", error);
    }
    return true;
  }

  static std::string Show(const Box& b) {
    return util::StrFormat("%g,%g,%g,%g", b.x1, b.y1, b.x2, b.y2);
  }

  std::string path_;
  DetectionCsvKind kind_;
  std::vector<std::string> header_;
  std::vector<int> columns_;  // wanted column -> index into the record
  std::vector<std::string> ignored_;
};

// The shortest of %.15g, %.16g, %.17g that reads back as `value`: exact,
// and 0.95 stays "0.95".
std::string ExactNumber(double value) {
  for (int digits = 15; digits < 17; ++digits) {
    const std::string text = util::StrFormat("%.*g", digits, value);
    if (std::strtod(text.c_str(), nullptr) == value) return text;
  }
  return util::StrFormat("%.17g", value);
}

// image, class, score, x1, y1, x2, y2 of a row.
std::vector<std::string> BoxFields(const DetectionRow& row) {
  const Detection& d = row.detection;
  return {row.image,
          data::Pascal3dClasses()[d.class_id],
          ExactNumber(d.score),
          ExactNumber(d.box.x1),
          ExactNumber(d.box.y1),
          ExactNumber(d.box.x2),
          ExactNumber(d.box.y2)};
}

}  // namespace

std::string ImageIdOf(const std::string& image) {
  const size_t slash = image.find_last_of("/\\");
  std::string name =
      slash == std::string::npos ? image : image.substr(slash + 1);
  const size_t dot = name.find_last_of('.');
  if (dot != std::string::npos && dot > 0) name = name.substr(0, dot);
  return name;
}

bool ReadDetectionsCsv(const std::string& path, DetectionCsvKind kind,
                       std::vector<DetectionRow>* rows, std::string* error,
                       DetectionCsvInfo* info) {
  rows->clear();
  DetectionsReader reader(path, kind);
  if (!reader.Read(rows, error, info)) {
    rows->clear();
    return false;
  }
  return true;
}

std::string DetectionBoxesCsv(const std::vector<DetectionRow>& rows) {
  util::CsvTable table(
      std::vector<std::string>(std::begin(kBoxColumns), std::end(kBoxColumns)));
  for (const DetectionRow& row : rows) table.AddRow(BoxFields(row));
  return table.text();
}

std::string PosedDetectionsCsv(
    const std::vector<DetectionRow>& rows,
    const std::vector<so3::Mat3<double>>& rotations) {
  CHECK_EQ(rows.size(), rotations.size());
  std::vector<std::string> columns(std::begin(kBoxColumns),
                                   std::end(kBoxColumns));
  columns.insert(columns.end(), std::begin(kAngleColumns),
                 std::end(kAngleColumns));
  columns.insert(columns.end(), std::begin(kMatrixColumns),
                 std::end(kMatrixColumns));
  util::CsvTable table(columns);
  for (size_t i = 0; i < rows.size(); ++i) {
    const Detection& d = rows[i].detection;
    std::vector<std::string> fields = BoxFields(rows[i]);
    for (double angle : {d.azimuth_deg, d.elevation_deg, d.theta_deg}) {
      fields.push_back(util::StrFormat("%.9f", angle));
    }
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        fields.push_back(util::StrFormat("%.12f", rotations[i](r, c)));
      }
    }
    table.AddRow(fields);
  }
  return table.text();
}

}  // namespace posereg::eval
