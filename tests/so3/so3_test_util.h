// Helpers shared by the tests of src/so3: random rotations, angle
// comparisons and the CSV fixtures written by tools/make_so3_fixtures.py.
#ifndef POSEREG_TESTS_SO3_SO3_TEST_UTIL_H_
#define POSEREG_TESTS_SO3_SO3_TEST_UTIL_H_

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "src/so3/rotation.h"

namespace posereg::so3::testing {

using Mat3d = Mat3<double>;
using Vec3d = Vec3<double>;
using Vec4d = Vec4<double>;

// Uniform on the sphere.
inline Vec3d RandomUnitVector(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Vec3d v(normal(rng), normal(rng), normal(rng));
  return v.normalized();
}

// Uniform (Haar) on the unit quaternions, any sign.
inline Vec4d RandomUnitQuaternion(std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Vec4d q(normal(rng), normal(rng), normal(rng), normal(rng));
  return q.normalized();
}

// Haar-random rotation, built with Eigen's quaternion (independent of the
// code under test).
inline Mat3d RandomRotation(std::mt19937_64& rng) {
  const Vec4d q = RandomUnitQuaternion(rng);
  return Eigen::Quaterniond(q(0), q(1), q(2), q(3)).toRotationMatrix();
}

// Angle of R1^T R2 computed by Eigen's AngleAxis (independent of so3).
inline double EigenAngleBetween(const Mat3d& R1, const Mat3d& R2) {
  return Eigen::AngleAxisd(Mat3d(R1.transpose() * R2)).angle();
}

// |x - y| modulo 2 pi, in [0, pi].
inline double AngleDifference(double x, double y) {
  const double d = std::fmod(std::abs(x - y), 2 * kPi);
  return std::min(d, 2 * kPi - d);
}

// Two axis-angle vectors with angles in [0, pi] describe the same rotation:
// equal, or both at angle pi with opposite signs.
inline double AxisAngleMismatch(const Vec3d& a, const Vec3d& b) {
  const double direct = (a - b).norm();
  if (a.norm() > kPi - 1e-6 && b.norm() > kPi - 1e-6) {
    return std::min(direct, (a + b).norm());
  }
  return direct;
}

// Quaternions agree up to sign.
inline double QuaternionMismatch(const Vec4d& a, const Vec4d& b) {
  return std::min((a - b).norm(), (a + b).norm());
}

inline std::string So3FixturePath(const std::string& name) {
  return std::string(POSEREG_SOURCE_DIR) + "/tests/fixtures/so3/" + name;
}

// A CSV fixture: header names and numeric rows (NaN allowed as "nan").
struct CsvTable {
  std::vector<std::string> header;
  std::vector<std::vector<double>> rows;

  int Column(const std::string& name) const {
    for (size_t i = 0; i < header.size(); ++i) {
      if (header[i] == name) return static_cast<int>(i);
    }
    ADD_FAILURE() << "no column " << name;
    return 0;
  }
};

// Reads tests/fixtures/so3/<name>; fails the test (and returns no rows) on a
// missing file or a malformed line.
inline CsvTable ReadSo3Fixture(const std::string& name) {
  CsvTable table;
  const std::string path = So3FixturePath(name);
  std::ifstream in(path);
  if (!in) {
    ADD_FAILURE() << "cannot open " << path
                  << " (regenerate with tools/make_so3_fixtures.py)";
    return table;
  }
  std::string line;
  std::getline(in, line);
  std::stringstream header(line);
  for (std::string cell; std::getline(header, cell, ',');) {
    table.header.push_back(cell);
  }
  int line_number = 1;
  while (std::getline(in, line)) {
    ++line_number;
    if (line.empty()) continue;
    std::vector<double> row;
    std::stringstream cells(line);
    for (std::string cell; std::getline(cells, cell, ',');) {
      char* end = nullptr;
      row.push_back(std::strtod(cell.c_str(), &end));
      if (end == cell.c_str() || *end != '\0') {
        ADD_FAILURE() << path << ":" << line_number << ": bad number '" << cell
                      << "'";
        return CsvTable{};
      }
    }
    if (row.size() != table.header.size()) {
      ADD_FAILURE() << path << ":" << line_number << ": " << row.size()
                    << " cells, header has " << table.header.size();
      return CsvTable{};
    }
    table.rows.push_back(std::move(row));
  }
  return table;
}

// Row-major 3x3 matrix from 9 consecutive cells starting at `first`.
inline Mat3d MatrixAt(const std::vector<double>& row, int first) {
  Mat3d m;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m(i, j) = row[first + 3 * i + j];
  }
  return m;
}

inline Vec3d Vec3At(const std::vector<double>& row, int first) {
  return Vec3d(row[first], row[first + 1], row[first + 2]);
}

inline Vec4d Vec4At(const std::vector<double>& row, int first) {
  return Vec4d(row[first], row[first + 1], row[first + 2], row[first + 3]);
}

}  // namespace posereg::so3::testing

#endif  // POSEREG_TESTS_SO3_SO3_TEST_UTIL_H_
