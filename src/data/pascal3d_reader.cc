#include "src/data/pascal3d_reader.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

#include "src/data/mat_file.h"

namespace posereg::data {
namespace {

using mat::ClassName;
using mat::Field;
using mat::Numel;
using mat::ReadMatVariable;
using mat::ReadNumbers;
using mat::ReadText;
using mat::VarPtr;
using mat::Where;

// A single number. Missing or empty: *present = false (not an error).
bool OptionalScalar(matvar_t* s, const char* name, size_t index,
                    const Where& where, double* value, bool* present,
                    std::string* error) {
  *present = false;
  matvar_t* f = Field(s, name, index);
  if (f == nullptr) return true;
  std::vector<double> values;
  std::string why;
  if (!ReadNumbers(f, &values, &why)) {
    *error = where.Of(name) + " " + why;
    return false;
  }
  if (values.empty()) return true;
  if (values.size() != 1) {
    *error = where.Of(name) + " has " + std::to_string(values.size()) +
             " values, expected 1";
    return false;
  }
  *value = values[0];
  *present = true;
  return true;
}

bool OptionalFlag(matvar_t* s, const char* name, size_t index,
                  const Where& where, bool* flag, std::string* error,
                  SkipCounter* notes) {
  double value = 0;
  bool present = false;
  if (!OptionalScalar(s, name, index, where, &value, &present, error)) {
    return false;
  }
  if (!present) {
    if (notes && Field(s, name, index) == nullptr) {
      notes->Add(std::string("defaulted: missing ") + name + " taken as 0",
                 where.Of(name));
    }
    *flag = false;
    return true;
  }
  if (!std::isfinite(value)) {
    *error = where.Of(name) + " is not finite";
    return false;
  }
  *flag = value != 0;
  return true;
}

bool ParseViewpoint(matvar_t* objects, size_t k, const Where& where,
                    std::optional<Viewpoint>* out, std::string* error,
                    SkipCounter* notes) {
  out->reset();
  matvar_t* vp = Field(objects, "viewpoint", k);
  if (vp == nullptr || Numel(vp) == 0) return true;  // no viewpoint
  const Where vp_where{where.file, where.prefix + ".viewpoint"};
  if (vp->class_type != MAT_C_STRUCT) {
    *error = where.Of("viewpoint") + " is a " + ClassName(vp) +
             ", expected a struct";
    return false;
  }
  if (Numel(vp) > 1 && notes) {
    notes->Add("viewpoint struct array: first element used",
               where.Of("viewpoint"));
  }
  Viewpoint v;
  struct Slot {
    const char* name;
    double* value;
    bool present = false;
  };
  Slot slots[] = {{"azimuth", &v.azimuth},
                  {"elevation", &v.elevation},
                  {"theta", &v.theta},
                  {"distance", &v.distance},
                  {"focal", &v.focal},
                  {"viewport", &v.viewport},
                  {"px", &v.px},
                  {"py", &v.py},
                  {"azimuth_coarse", &v.azimuth_coarse},
                  {"elevation_coarse", &v.elevation_coarse}};
  for (Slot& slot : slots) {
    double value = 0;
    if (!OptionalScalar(vp, slot.name, 0, vp_where, &value, &slot.present,
                        error)) {
      return false;
    }
    if (slot.present && std::isnan(value)) {
      if (notes) {
        notes->Add(std::string("viewpoint.") + slot.name + " is NaN: ignored",
                   vp_where.Of(slot.name));
      }
      slot.present = false;
    }
    if (slot.present) *slot.value = value;
  }
  const bool has_azimuth = slots[0].present, has_elevation = slots[1].present;
  const bool has_theta = slots[2].present, has_distance = slots[3].present;
  v.has_fine = has_azimuth && has_elevation && has_distance;
  v.has_coarse = slots[8].present && slots[9].present;
  if (v.has_fine && !has_theta) {
    v.theta = 0;
    if (notes) {
      notes->Add("defaulted: viewpoint without theta taken as 0",
                 vp_where.prefix);
    }
  }
  if (notes) {
    if (!v.has_fine) {
      notes->Add("viewpoint without azimuth/elevation/distance",
                 vp_where.prefix);
    }
    if (!v.has_fine && !v.has_coarse) {
      notes->Add("viewpoint with neither fine nor coarse angles",
                 vp_where.prefix);
    }
  }
  *out = v;
  return true;
}

bool ParseObject(matvar_t* objects, size_t k, const Where& record_where,
                 Object* object, std::string* error, SkipCounter* notes) {
  const Where where{record_where.file, record_where.prefix + ".objects(" +
                                           std::to_string(k + 1) + ")"};
  std::string why;
  matvar_t* cls = Field(objects, "class", k);
  if (cls == nullptr) {
    *error = where.Of("class") + " is missing";
    return false;
  }
  if (!ReadText(cls, &object->class_name, &why)) {
    *error = where.Of("class") + " " + why;
    return false;
  }
  std::vector<double> bbox;
  matvar_t* bbox_var = Field(objects, "bbox", k);
  if (bbox_var == nullptr) {
    *error = where.Of("bbox") + " is missing";
    return false;
  }
  if (!ReadNumbers(bbox_var, &bbox, &why)) {
    *error = where.Of("bbox") + " " + why;
    return false;
  }
  if (bbox.size() != 4) {
    *error = where.Of("bbox") + " has " + std::to_string(bbox.size()) +
             " values, expected 4 [x1 y1 x2 y2]";
    return false;
  }
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(bbox[i])) {
      *error = where.Of("bbox") + " is not finite";
      return false;
    }
    object->bbox[i] = bbox[i];
  }
  if (!OptionalFlag(objects, "truncated", k, where, &object->truncated, error,
                    notes) ||
      !OptionalFlag(objects, "occluded", k, where, &object->occluded, error,
                    notes) ||
      !OptionalFlag(objects, "difficult", k, where, &object->difficult, error,
                    notes)) {
    return false;
  }
  double cad = 0;
  bool has_cad = false;
  if (!OptionalScalar(objects, "cad_index", k, where, &cad, &has_cad, error)) {
    return false;
  }
  object->cad_index = 0;
  if (has_cad) {
    if (!std::isfinite(cad) || cad < 0 || cad != std::floor(cad) || cad > 1e6) {
      *error = where.Of("cad_index") + " is " + std::to_string(cad) +
               ", expected a one-based integer";
      return false;
    }
    object->cad_index = static_cast<int>(cad);
  }
  return ParseViewpoint(objects, k, where, &object->viewpoint, error, notes);
}

std::string Stem(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  std::string name = slash == std::string::npos ? path : path.substr(slash + 1);
  const size_t dot = name.find_last_of('.');
  return dot == std::string::npos ? name : name.substr(0, dot);
}

// Parses element `index` of the struct (array) `rec` into *record.
bool ParseRecord(matvar_t* rec, size_t index, const Where& where,
                 Record* record, std::string* error, SkipCounter* notes) {
  if (rec == nullptr || rec->class_type != MAT_C_STRUCT ||
      index >= Numel(rec)) {
    *error = where.file + ": " + where.prefix + " is " +
             (rec ? std::string("a ") + ClassName(rec) : "missing") +
             ", expected a struct";
    return false;
  }
  *record = Record();
  std::string why;
  matvar_t* filename = Field(rec, "filename", index);
  if (filename == nullptr) {
    *error = where.Of("filename") + " is missing";
    return false;
  }
  if (!ReadText(filename, &record->filename, &why)) {
    *error = where.Of("filename") + " " + why;
    return false;
  }
  if (record->filename.empty()) {
    *error = where.Of("filename") + " is empty";
    return false;
  }
  std::vector<double> size;
  matvar_t* imgsize = Field(rec, "imgsize", index);
  if (imgsize == nullptr) {
    *error = where.Of("imgsize") + " is missing";
    return false;
  }
  if (!ReadNumbers(imgsize, &size, &why)) {
    *error = where.Of("imgsize") + " " + why;
    return false;
  }
  if (size.size() != 2 && size.size() != 3) {
    *error = where.Of("imgsize") + " has " + std::to_string(size.size()) +
             " values, expected [width height depth]";
    return false;
  }
  for (double s : size) {
    if (!std::isfinite(s) || s < 0 || s > 1e6) {
      *error = where.Of("imgsize") + " has the value " + std::to_string(s);
      return false;
    }
  }
  record->width = static_cast<int>(size[0]);
  record->height = static_cast<int>(size[1]);
  record->depth = size.size() == 3 ? static_cast<int>(size[2]) : 3;

  matvar_t* objects = Field(rec, "objects", index);
  if (objects == nullptr) {
    *error = where.Of("objects") + " is missing";
    return false;
  }
  const size_t n = Numel(objects);
  if (n == 0) return true;  // [] or a 0 x 0 struct: no objects
  if (objects->class_type != MAT_C_STRUCT) {
    *error = where.Of("objects") + " is a " + ClassName(objects) +
             ", expected a struct array";
    return false;
  }
  record->objects.resize(n);
  for (size_t k = 0; k < n; ++k) {
    if (!ParseObject(objects, k, where, &record->objects[k], error, notes)) {
      return false;
    }
  }
  return true;
}

std::string TrimCr(std::string line) {
  while (!line.empty() && (line.back() == '\r' || line.back() == '\n')) {
    line.pop_back();
  }
  return line;
}

bool ParseDouble(const std::string& text, double* value) {
  if (text.empty()) return false;
  char* end = nullptr;
  *value = std::strtod(text.c_str(), &end);
  return end != text.c_str() && *end == '\0' && std::isfinite(*value);
}

}  // namespace

// ------------------------------------------------------------------ records

bool ReadRecordFile(const std::string& path, Record* record, std::string* error,
                    SkipCounter* notes) {
  VarPtr var;
  if (!ReadMatVariable(path, "record", &var, error)) return false;
  if (var->class_type != MAT_C_STRUCT || Numel(var.get()) == 0) {
    *error = path + ": record is a " + std::string(ClassName(var.get())) +
             ", expected a struct";
    return false;
  }
  if (!ParseRecord(var.get(), 0, Where{path, "record"}, record, error, notes)) {
    return false;
  }
  record->annotation_path = path;
  record->image_id = Stem(path);
  return true;
}

bool ReadRecordsFile(const std::string& path, const std::string& variable,
                     std::vector<Record>* records, std::string* error,
                     SkipCounter* notes) {
  records->clear();
  VarPtr var;
  if (!ReadMatVariable(path, variable, &var, error)) return false;
  const size_t n = Numel(var.get());
  if (var->class_type == MAT_C_CELL) {
    records->resize(n);
    for (size_t i = 0; i < n; ++i) {
      const Where where{path, variable + "{" + std::to_string(i + 1) + "}"};
      matvar_t* cell = Mat_VarGetCell(var.get(), static_cast<int>(i));
      if (cell == nullptr) {
        *error = path + ": " + where.prefix + " is missing (file truncated?)";
        return false;
      }
      if (!ParseRecord(cell, 0, where, &(*records)[i], error, notes)) {
        return false;
      }
    }
  } else if (var->class_type == MAT_C_STRUCT) {
    records->resize(n);
    for (size_t i = 0; i < n; ++i) {
      const Where where{path, variable + "(" + std::to_string(i + 1) + ")"};
      if (!ParseRecord(var.get(), i, where, &(*records)[i], error, notes)) {
        return false;
      }
    }
  } else {
    *error = path + ": " + variable + " is a " + ClassName(var.get()) +
             ", expected a cell or struct array of records";
    return false;
  }
  for (Record& record : *records) {
    record.annotation_path = path;
    record.image_id = Stem(record.filename);
  }
  return true;
}

// -------------------------------------------------------------- text files

bool ReadImageSet(const std::string& path, std::vector<std::string>* ids,
                  std::string* error) {
  ids->clear();
  std::ifstream in(path);
  if (!in) {
    *error = path + ": cannot open (" + std::strerror(errno) + ")";
    return false;
  }
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream tokens(line);
    std::string id;
    if (tokens >> id) ids->push_back(id);
  }
  return true;
}

bool ReadEasyPosesCsv(const std::string& path, std::vector<EasyPoseRow>* rows,
                      std::string* error) {
  static const char kHeader[] =
      "class,voc_image_id,object_index,azimuth_deg,elevation_deg,theta_deg";
  rows->clear();
  std::ifstream in(path);
  if (!in) {
    *error = path + ": cannot open (" + std::strerror(errno) + ")";
    return false;
  }
  std::string line;
  if (!std::getline(in, line) || TrimCr(line) != kHeader) {
    *error = path + ":1: header is '" + TrimCr(line) + "', expected '" +
             kHeader + "'";
    return false;
  }
  for (int number = 2; std::getline(in, line); ++number) {
    line = TrimCr(line);
    if (line.empty()) continue;
    std::vector<std::string> fields;
    std::istringstream s(line);
    std::string field;
    while (std::getline(s, field, ',')) fields.push_back(field);
    const std::string where = path + ":" + std::to_string(number) + ": ";
    if (fields.size() != 6) {
      *error = where + "has " + std::to_string(fields.size()) +
               " fields, expected 6";
      return false;
    }
    EasyPoseRow row;
    row.class_name = fields[0];
    row.image_id = fields[1];
    double index = 0;
    if (Pascal3dClassId(row.class_name) < 0) {
      *error = where + "unknown class '" + row.class_name + "'";
      return false;
    }
    if (!ParseDouble(fields[2], &index) || index < 1 ||
        index != std::floor(index) || index > 1e6) {
      *error =
          where + "object_index '" + fields[2] + "' is not a one-based integer";
      return false;
    }
    row.object_index = static_cast<int>(index);
    const char* names[] = {"azimuth_deg", "elevation_deg", "theta_deg"};
    double* values[] = {&row.azimuth, &row.elevation, &row.theta};
    for (int i = 0; i < 3; ++i) {
      if (!ParseDouble(fields[3 + i], values[i])) {
        *error = where + names[i] + " '" + fields[3 + i] + "' is not a number";
        return false;
      }
    }
    rows->push_back(row);
  }
  return true;
}

Viewpoint EasyPoseViewpoint(const EasyPoseRow& row) {
  // Wraps to [0, 360) first, then to (-180, 180] where asked.
  auto wrap360 = [](double a) {
    double r = std::fmod(a, 360.0);
    return r < 0 ? r + 360.0 : r;
  };
  auto wrap180 = [&](double a) {
    const double r = wrap360(a);
    return r > 180.0 ? r - 360.0 : r;
  };
  Viewpoint v;
  v.azimuth = wrap360(row.azimuth);
  v.elevation = wrap180(row.elevation);
  v.theta = wrap180(row.theta);
  v.distance = std::numeric_limits<double>::quiet_NaN();
  v.has_fine = true;
  v.has_coarse = false;
  return v;
}

}  // namespace posereg::data
