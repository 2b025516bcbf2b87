// Robust weighted rotation averaging on SO(3) with Ceres:
//
//   R* = argmin_R  sum_i w_i rho(d(R_i, R)^2),   d(R_i, R) = |Log(R_i^T R)|,
//
// with rho the identity (the geodesic L2 / Karcher mean) or a robust loss
// (Huber, Cauchy, SoftLOne) whose scale s is in radians: residuals well below
// s count quadratically, larger ones are down-weighted. Each term is the Log
// residual of cost_functions/geodesic_residual.h; the unknown is a unit
// quaternion on ceres::QuaternionManifold or an axis-angle vector on
// AxisAngleManifold.
//
// The cost is not convex (and with outliers has local minima), so the start
// matters: by default it is the candidate with the smallest weighted median
// geodesic distance to the inputs among the chordal mean (the projection of
// sum_i w_i R_i to SO(3)) and up to kMaxInitCandidates of the inputs. The
// median ignores up to half of the weight, so a start near the inliers'
// centre survives 30% (and more) uniformly random outliers. When the inputs
// are spread widely (median distance near 90 degrees, as a category's
// viewpoints can be) the robust cost is nearly flat and the median no longer
// tells the candidates apart: one refinement can stop at a stationary point
// far from the minimum (issue 15: a category's mean started at the chordal
// mean, 177 deg, and stayed there, 3.0 above the cost of a minimum 87 deg
// away). With num_starts > 1 the cost is refined from that many candidates
// (screened on a subsample) and the lower final cost kept.
//
// Uses: category mean rotation (pose head bias initialisation), fusion of
// test-time flip predictions.
#ifndef POSEREG_COST_FUNCTIONS_ROTATION_AVERAGING_H_
#define POSEREG_COST_FUNCTIONS_ROTATION_AVERAGING_H_

#include <optional>
#include <string>
#include <vector>

#include "cost_functions/pose_losses.h"
#include "src/so3/rotation.h"

namespace posereg::cost_functions {

enum class RobustLoss { kNone, kHuber, kCauchy, kSoftLOne };

// Parses "none" | "huber" | "cauchy" | "softlone" (for command-line flags).
bool ParseRobustLoss(const std::string& name, RobustLoss* loss);
const char* RobustLossName(RobustLoss loss);

struct RotationAveragingOptions {
  // Parameter block of the unknown rotation.
  RotationParam parameterization = RotationParam::kQuaternion;
  RobustLoss loss = RobustLoss::kNone;
  // Scale s of the robust loss, radians (ceres::HuberLoss(s) etc.).
  double loss_scale = 0.1;
  int max_iterations = 100;
  // Starts tried: the best num_starts candidates by weighted median distance
  // (at most 1 + kMaxInitCandidates). Each is screened on a subsample (see
  // kScreeningInputs); the screened winner is refined on all inputs and
  // kept when its cost is below that of the first (best-median) start's
  // refinement, so more starts never end at a higher cost. Ignored with an
  // initial_rotation.
  int num_starts = 1;
  // Start from this rotation instead of the robust initialisation.
  std::optional<so3::Mat3<double>> initial_rotation;
  // Input matrices must satisfy so3::IsRotation(R, rotation_tolerance).
  double rotation_tolerance = 1e-4;

  // Validates the options; on failure writes one line naming the field and
  // value to *error.
  bool Check(std::string* error) const;
};

struct RotationAveragingResult {
  bool success = false;  // false: bad input or solver failure; see message
  std::string message;   // error, or the Ceres one-line summary
  so3::Mat3<double> rotation = so3::Mat3<double>::Identity();
  so3::Mat3<double> initial_rotation = so3::Mat3<double>::Identity();
  double initial_cost = 0.0;  // Ceres cost 1/2 sum_i w_i rho(d_i^2)
  double final_cost = 0.0;
  int iterations = 0;
  bool converged = false;  // Ceres reported CONVERGENCE
};

// Maximum number of inputs tried as starting points (evenly strided).
constexpr int kMaxInitCandidates = 64;
// With RotationAveragingOptions::num_starts > 1, each start is screened by
// at most kScreeningIterations on about kScreeningInputs strided inputs.
constexpr int kScreeningInputs = 128;
constexpr int kScreeningIterations = 20;

// weights: one per rotation, >= 0 with a positive sum; empty means all 1.
RotationAveragingResult AverageRotations(
    const std::vector<so3::Mat3<double>>& rotations,
    const std::vector<double>& weights,
    const RotationAveragingOptions& options);

// The robust starting point described above (exposed for tests and tools):
// argmin over candidates of the weighted median of d(candidate, R_i).
so3::Mat3<double> RobustInitialRotation(
    const std::vector<so3::Mat3<double>>& rotations,
    const std::vector<double>& weights);
// The candidates of RobustInitialRotation (the chordal mean, then up to
// kMaxInitCandidates strided inputs), best weighted median first (stable
// among ties), at most `count` of them.
std::vector<so3::Mat3<double>> RobustInitialCandidates(
    const std::vector<so3::Mat3<double>>& rotations,
    const std::vector<double>& weights, int count);

// Weighted median of values (weights >= 0, positive sum): the smallest v
// such that the weight of {values <= v} is at least half the total.
double WeightedMedian(std::vector<double> values,
                      const std::vector<double>& weights);

}  // namespace posereg::cost_functions

#endif  // POSEREG_COST_FUNCTIONS_ROTATION_AVERAGING_H_
