#include "cost_functions/pose_bins.h"

#include <glog/logging.h>

#include <algorithm>
#include <random>

#include "src/so3/rotation.h"

namespace posereg::cost_functions {
namespace {

// |R - C|_F^2 for rotations.
double ChordalDistanceSquared(const so3::Mat3<double>& a,
                              const so3::Mat3<double>& b) {
  return std::max(0.0, 6.0 - 2.0 * a.cwiseProduct(b).sum());
}

}  // namespace

PoseBinCentres FitPoseBins(const std::vector<so3::Mat3<double>>& rotations,
                           int k, uint64_t seed, int max_iterations) {
  CHECK(!rotations.empty()) << "pose bins need at least one rotation";
  CHECK_GT(k, 0);
  const size_t n = rotations.size();
  std::mt19937_64 generator(seed);
  // k-means++ seeding.
  PoseBinCentres centres;
  centres.reserve(k);
  centres.push_back(
      rotations[std::uniform_int_distribution<size_t>(0, n - 1)(generator)]);
  std::vector<double> nearest(n);
  for (size_t i = 0; i < n; ++i)
    nearest[i] = ChordalDistanceSquared(rotations[i], centres[0]);
  while (static_cast<int>(centres.size()) < k) {
    double total = 0;
    for (double d : nearest) total += d;
    size_t pick = 0;
    if (total > 0) {
      double u = std::uniform_real_distribution<double>(0, total)(generator);
      while (pick + 1 < n && u >= nearest[pick]) u -= nearest[pick++];
    }
    centres.push_back(rotations[pick]);
    for (size_t i = 0; i < n; ++i) {
      nearest[i] = std::min(
          nearest[i], ChordalDistanceSquared(rotations[i], centres.back()));
    }
  }
  // Lloyd iterations.
  std::vector<int> assignment(n, -1);
  for (int iteration = 0; iteration < max_iterations; ++iteration) {
    bool changed = false;
    for (size_t i = 0; i < n; ++i) {
      const int bin = NearestPoseBin(centres, rotations[i]);
      changed |= bin != assignment[i];
      assignment[i] = bin;
    }
    if (!changed) break;
    std::vector<so3::Mat3<double>> sums(k, so3::Mat3<double>::Zero());
    std::vector<int> members(k, 0);
    for (size_t i = 0; i < n; ++i) {
      sums[assignment[i]] += rotations[i];
      ++members[assignment[i]];
    }
    for (int c = 0; c < k; ++c) {
      if (members[c] > 0) centres[c] = so3::ProjectToRotation(sums[c]);
    }
  }
  return centres;
}

void AssignPoseBins(const PoseBinCentres& centres,
                    std::vector<RotationTarget>* targets) {
  for (RotationTarget& target : *targets) AssignPoseBin(centres, &target);
}

}  // namespace posereg::cost_functions
