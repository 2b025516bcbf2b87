// Builders for hand-made MAT files in the data tests: variables of any
// class (to exercise "read by value"), structs and struct arrays with
// chosen fields, cells, and whole PASCAL3D+ records. Ownership of a child
// passes to its parent; WriteMat frees the top-level variables.
#ifndef POSEREG_TESTS_DATA_MAT_TEST_UTIL_H_
#define POSEREG_TESTS_DATA_MAT_TEST_UTIL_H_

#include <matio.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace posereg::data::testing {

template <typename T>
matvar_t* MakeTyped(matio_classes cls, matio_types type,
                    const std::vector<double>& values, size_t rows, size_t cols,
                    int opt = 0) {
  std::vector<T> data(values.begin(), values.end());
  size_t dims[2] = {rows, cols};
  return Mat_VarCreate(nullptr, cls, type, 2, dims,
                       data.empty() ? nullptr : data.data(), opt);
}

// A row vector (or rows x cols, column-major values) of the given class.
inline matvar_t* Numbers(const std::vector<double>& values,
                         matio_classes cls = MAT_C_DOUBLE, size_t rows = 1,
                         size_t cols = 0) {
  if (cols == 0) cols = values.size() / (rows ? rows : 1);
  switch (cls) {
    case MAT_C_SINGLE:
      return MakeTyped<float>(cls, MAT_T_SINGLE, values, rows, cols);
    case MAT_C_INT8:
      return MakeTyped<int8_t>(cls, MAT_T_INT8, values, rows, cols);
    case MAT_C_UINT8:
      return MakeTyped<uint8_t>(cls, MAT_T_UINT8, values, rows, cols);
    case MAT_C_INT16:
      return MakeTyped<int16_t>(cls, MAT_T_INT16, values, rows, cols);
    case MAT_C_UINT16:
      return MakeTyped<uint16_t>(cls, MAT_T_UINT16, values, rows, cols);
    case MAT_C_INT32:
      return MakeTyped<int32_t>(cls, MAT_T_INT32, values, rows, cols);
    case MAT_C_UINT32:
      return MakeTyped<uint32_t>(cls, MAT_T_UINT32, values, rows, cols);
    case MAT_C_INT64:
      return MakeTyped<int64_t>(cls, MAT_T_INT64, values, rows, cols);
    default:
      return MakeTyped<double>(MAT_C_DOUBLE, MAT_T_DOUBLE, values, rows, cols);
  }
}

inline matvar_t* Number(double value, matio_classes cls = MAT_C_DOUBLE) {
  return Numbers({value}, cls, 1, 1);
}

inline matvar_t* Logical(bool value) {
  return MakeTyped<uint8_t>(MAT_C_UINT8, MAT_T_UINT8, {value ? 1.0 : 0.0}, 1, 1,
                            MAT_F_LOGICAL);
}

// 0 x 0 double, MATLAB's [].
inline matvar_t* Empty() {
  size_t dims[2] = {0, 0};
  return Mat_VarCreate(nullptr, MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, nullptr,
                       0);
}

// char stored as 8-bit code units. Note: matio 1.5.23 misreads the field
// that FOLLOWS such a char field in a compressed struct it wrote itself, so
// compressed test files use Text (16-bit, as MATLAB writes char).
inline matvar_t* Text8(const std::string& text) {
  size_t dims[2] = {1, text.size()};
  return Mat_VarCreate(nullptr, MAT_C_CHAR, MAT_T_UINT8, 2, dims,
                       const_cast<char*>(text.data()), 0);
}

// char stored as 16-bit code units (how MATLAB writes char).
inline matvar_t* Text(const std::string& text) {
  std::vector<uint16_t> units(text.begin(), text.end());
  size_t dims[2] = {1, units.size()};
  return Mat_VarCreate(nullptr, MAT_C_CHAR, MAT_T_UINT16, 2, dims, units.data(),
                       0);
}

using Fields = std::vector<std::pair<std::string, matvar_t*>>;

// 1 x N struct array; every element must list the same field names (a
// field missing from an element is left empty).
inline matvar_t* StructArray(const char* name,
                             const std::vector<Fields>& elements,
                             size_t rows = 1) {
  std::vector<std::string> names;
  for (const Fields& element : elements) {
    for (const auto& field : element) {
      bool seen = false;
      for (const auto& n : names) seen = seen || n == field.first;
      if (!seen) names.push_back(field.first);
    }
  }
  std::vector<const char*> c_names;
  for (const auto& n : names) c_names.push_back(n.c_str());
  size_t dims[2] = {rows, rows == 0 ? 0 : elements.size()};
  matvar_t* s = Mat_VarCreateStruct(name, 2, dims, c_names.data(),
                                    static_cast<unsigned>(c_names.size()));
  for (size_t k = 0; k < elements.size(); ++k) {
    for (const auto& field : elements[k]) {
      Mat_VarSetStructFieldByName(s, field.first.c_str(), k, field.second);
    }
  }
  return s;
}

inline matvar_t* Struct(const char* name, const Fields& fields) {
  return StructArray(name, {fields});
}

// 0 x 0 struct with the given fields.
inline matvar_t* EmptyStruct(const std::vector<std::string>& field_names) {
  std::vector<const char*> c_names;
  for (const auto& n : field_names) c_names.push_back(n.c_str());
  size_t dims[2] = {0, 0};
  return Mat_VarCreateStruct(nullptr, 2, dims, c_names.data(),
                             static_cast<unsigned>(c_names.size()));
}

inline matvar_t* Cell(const char* name, const std::vector<matvar_t*>& items) {
  size_t dims[2] = {1, items.size()};
  matvar_t* cell =
      Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dims, nullptr, 0);
  for (size_t i = 0; i < items.size(); ++i) {
    Mat_VarSetCell(cell, static_cast<int>(i), items[i]);
  }
  return cell;
}

// Writes the variables (freed afterwards); true on success.
inline bool WriteMat(const std::string& path,
                     const std::vector<matvar_t*>& variables,
                     bool compress = false) {
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, MAT_FT_MAT5);
  if (mat == nullptr) return false;
  bool ok = true;
  for (matvar_t* v : variables) {
    ok = ok && Mat_VarWrite(
                   mat, v,
                   compress ? MAT_COMPRESSION_ZLIB : MAT_COMPRESSION_NONE) == 0;
    Mat_VarFree(v);
  }
  Mat_Close(mat);
  return ok;
}

// A viewpoint struct of doubles with the given fields.
inline matvar_t* ViewpointStruct(const std::map<std::string, double>& values) {
  Fields fields;
  for (const auto& [name, value] : values) {
    fields.push_back({name, Number(value)});
  }
  return Struct(nullptr, fields);
}

// The usual fields of one object, all doubles; callers replace entries to
// exercise quirks.
inline Fields StandardObject(const std::string& cls,
                             std::vector<double> bbox = {10, 20, 110, 220},
                             double azimuth = 30, double elevation = 10,
                             double theta = 5, double distance = 4) {
  return {{"class", Text(cls)},
          {"bbox", Numbers(bbox)},
          {"truncated", Number(0)},
          {"occluded", Number(0)},
          {"difficult", Number(0)},
          {"cad_index", Number(1)},
          {"viewpoint", ViewpointStruct({{"azimuth", azimuth},
                                         {"elevation", elevation},
                                         {"theta", theta},
                                         {"distance", distance},
                                         {"focal", 1},
                                         {"viewport", 3000},
                                         {"px", 250},
                                         {"py", 187},
                                         {"azimuth_coarse", azimuth},
                                         {"elevation_coarse", elevation}})}};
}

// Replaces (or adds) a field of a Fields list; the old value is freed.
inline void SetField(Fields* fields, const std::string& name, matvar_t* value) {
  for (auto& field : *fields) {
    if (field.first == name) {
      Mat_VarFree(field.second);
      field.second = value;
      return;
    }
  }
  fields->push_back({name, value});
}

inline void RemoveField(Fields* fields, const std::string& name) {
  for (auto it = fields->begin(); it != fields->end(); ++it) {
    if (it->first == name) {
      Mat_VarFree(it->second);
      fields->erase(it);
      return;
    }
  }
}

// struct `record` (or the given name) with filename, imgsize, objects.
inline matvar_t* RecordStruct(const std::string& filename,
                              const std::vector<Fields>& objects,
                              const char* name = "record") {
  return Struct(
      name,
      {{"filename", Text(filename)},
       {"imgsize", Numbers({500, 375, 3})},
       {"objects", objects.empty() ? Empty() : StructArray(nullptr, objects)}});
}

inline void WriteText(const std::string& path, const std::string& text) {
  std::filesystem::create_directories(
      std::filesystem::path(path).parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

inline std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

}  // namespace posereg::data::testing

#endif  // POSEREG_TESTS_DATA_MAT_TEST_UTIL_H_
