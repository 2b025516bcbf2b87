// Pose bins of a bin + delta head (RotationParam::kBinDelta24; Mahendran,
// Ali, Vidal 2018): k-means of a category's training rotations.
#ifndef POSEREG_COST_FUNCTIONS_POSE_BINS_H_
#define POSEREG_COST_FUNCTIONS_POSE_BINS_H_

#include <cstdint>
#include <vector>

#include "cost_functions/pose_losses.h"

namespace posereg::cost_functions {

// K centres by k-means on SO(3) under the chordal distance
// |R - C|_F^2 = 6 - 2 tr(C^T R) (which orders pairs as the geodesic angle
// does): each rotation goes to its nearest centre (NearestPoseBin), and a
// centre becomes its members' chordal L2 mean, the rotation nearest to their
// sum (so3::ProjectToRotation). Seeded by k-means++ (each next centre drawn
// with probability proportional to the chordal distance to the nearest
// centre so far) from `seed`; stops when no assignment changes or after
// max_iterations. A centre that loses every member keeps its place.
// Deterministic for (rotations, k, seed). Needs at least one rotation;
// with fewer distinct rotations than k, some centres repeat.
PoseBinCentres FitPoseBins(const std::vector<so3::Mat3<double>>& rotations,
                           int k, uint64_t seed, int max_iterations = 100);

// AssignPoseBin on every target.
void AssignPoseBins(const PoseBinCentres& centres,
                    std::vector<RotationTarget>* targets);

}  // namespace posereg::cost_functions

#endif  // POSEREG_COST_FUNCTIONS_POSE_BINS_H_
