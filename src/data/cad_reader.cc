#include "src/data/cad_reader.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <utility>

#include "src/data/mat_file.h"

namespace posereg::data {

using mat::ClassName;
using mat::Field;
using mat::Numel;
using mat::ParseMatrix;
using mat::ReadMatVariable;
using mat::VarPtr;
using mat::Where;

bool ReadCadMat(const std::string& path, const std::string& class_name,
                std::vector<CadModel>* models, std::string* error) {
  models->clear();
  VarPtr var;
  if (!ReadMatVariable(path, class_name, &var, error)) return false;
  if (var->class_type != MAT_C_STRUCT) {
    *error = path + ": " + class_name + " is a " + ClassName(var.get()) +
             ", expected a struct array";
    return false;
  }
  const size_t n = Numel(var.get());
  models->resize(n);
  for (size_t k = 0; k < n; ++k) {
    const Where where{path, class_name + "(" + std::to_string(k + 1) + ")"};
    std::vector<double> vertices, faces;
    size_t num_vertices = 0, num_faces = 0;
    if (!ParseMatrix(Field(var.get(), "vertices", k), where, "vertices", 3,
                     &vertices, &num_vertices, error) ||
        !ParseMatrix(Field(var.get(), "faces", k), where, "faces", 3, &faces,
                     &num_faces, error)) {
      return false;
    }
    CadModel& model = (*models)[k];
    model.vertices.resize(3, static_cast<Eigen::Index>(num_vertices));
    model.faces.resize(3, static_cast<Eigen::Index>(num_faces));
    // Column-major N x 3 in the file: element (i, c) at i + c N.
    for (size_t i = 0; i < num_vertices; ++i) {
      for (size_t c = 0; c < 3; ++c) {
        model.vertices(c, i) = vertices[i + c * num_vertices];
      }
    }
    for (size_t i = 0; i < num_faces; ++i) {
      for (size_t c = 0; c < 3; ++c) {
        const double index = faces[i + c * num_faces];
        if (index != std::floor(index) || index < 1 ||
            index > static_cast<double>(num_vertices)) {
          *error = where.Of("faces") + "(" + std::to_string(i + 1) + "," +
                   std::to_string(c + 1) + ") is " + std::to_string(index) +
                   ", expected a one-based vertex index in [1, " +
                   std::to_string(num_vertices) + "]";
          return false;
        }
        model.faces(c, i) = static_cast<int>(index) - 1;
      }
    }
  }
  return true;
}

bool ReadCadOff(const std::string& path, CadModel* model, std::string* error) {
  std::ifstream in(path);
  if (!in) {
    *error = path + ": cannot open (" + std::strerror(errno) + ")";
    return false;
  }
  // Non-empty lines with comments removed, with their line numbers.
  std::vector<std::pair<int, std::string>> lines;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    line.erase(line.find_last_not_of("\r\n") + 1);  // CRLF files
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    lines.emplace_back(number, line);
  }
  if (lines.empty()) {
    *error = path + ": empty file, expected an OFF header";
    return false;
  }
  std::string header = lines[0].second;
  header.erase(0, header.find_first_not_of(" \t"));
  if (header.rfind("OFF", 0) != 0) {
    *error = path + ":" + std::to_string(lines[0].first) +
             ": expected the header 'OFF'";
    return false;
  }
  size_t next = 1;
  std::string counts = header.substr(3);
  if (counts.find_first_not_of(" \t") == std::string::npos) {
    if (lines.size() < 2) {
      *error = path + ": missing the vertex and face counts";
      return false;
    }
    counts = lines[1].second;
    next = 2;
  }
  long long num_vertices = -1, num_faces = -1;
  {
    std::istringstream c(counts);
    if (!(c >> num_vertices >> num_faces) || num_vertices < 0 ||
        num_faces < 0 || num_vertices > 100000000 || num_faces > 100000000) {
      *error = path + ": bad counts line '" + counts + "'";
      return false;
    }
  }
  if (lines.size() < next + num_vertices + num_faces) {
    *error = path + ": truncated: expected " + std::to_string(num_vertices) +
             " vertices and " + std::to_string(num_faces) + " faces";
    return false;
  }
  model->vertices.resize(3, num_vertices);
  for (long long i = 0; i < num_vertices; ++i, ++next) {
    std::istringstream v(lines[next].second);
    double x, y, z;
    if (!(v >> x >> y >> z) || !std::isfinite(x) || !std::isfinite(y) ||
        !std::isfinite(z)) {
      *error =
          path + ":" + std::to_string(lines[next].first) + ": bad vertex line";
      return false;
    }
    model->vertices.col(i) << x, y, z;
  }
  std::vector<Eigen::Vector3i> triangles;
  for (long long f = 0; f < num_faces; ++f, ++next) {
    std::istringstream s(lines[next].second);
    long long count = 0;
    if (!(s >> count) || count < 3 || count > 1000000) {
      *error = path + ":" + std::to_string(lines[next].first) +
               ": bad face line (expected a vertex count >= 3)";
      return false;
    }
    std::vector<int> polygon(static_cast<size_t>(count));
    for (auto& index : polygon) {
      long long value = -1;
      if (!(s >> value) || value < 0 || value >= num_vertices) {
        *error = path + ":" + std::to_string(lines[next].first) +
                 ": face index out of range [0, " +
                 std::to_string(num_vertices) + ")";
        return false;
      }
      index = static_cast<int>(value);
    }
    // Fan triangulation of a convex polygon.
    for (size_t j = 1; j + 1 < polygon.size(); ++j) {
      triangles.emplace_back(polygon[0], polygon[j], polygon[j + 1]);
    }
  }
  model->faces.resize(3, static_cast<Eigen::Index>(triangles.size()));
  for (size_t i = 0; i < triangles.size(); ++i) {
    model->faces.col(static_cast<Eigen::Index>(i)) = triangles[i];
  }
  return true;
}

}  // namespace posereg::data
