#include "cost_functions/rotation_averaging.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <numeric>
#include <sstream>
#include <utility>

#include "ceres/loss_function.h"
#include "ceres/manifold.h"
#include "ceres/problem.h"
#include "ceres/solver.h"
#include "cost_functions/axis_angle_manifold.h"
#include "cost_functions/geodesic_residual.h"
#include "src/so3/distance.h"

namespace posereg::cost_functions {
namespace {

using so3::Mat3;
using so3::Vec3;
using so3::Vec4;

// Geodesic distance between unit quaternions, 2 acos |<p, q>|; accurate
// enough to rank starting points.
double QuaternionAngle(const Vec4<double>& p, const Vec4<double>& q) {
  return 2.0 * std::acos(std::min(1.0, std::abs(p.dot(q))));
}

std::unique_ptr<ceres::LossFunction> MakeLoss(RobustLoss loss, double scale) {
  switch (loss) {
    case RobustLoss::kNone:
      return nullptr;
    case RobustLoss::kHuber:
      return std::make_unique<ceres::HuberLoss>(scale);
    case RobustLoss::kCauchy:
      return std::make_unique<ceres::CauchyLoss>(scale);
    case RobustLoss::kSoftLOne:
      return std::make_unique<ceres::SoftLOneLoss>(scale);
  }
  return nullptr;
}

// Validates rotations and weights; fills *uniform with the effective weights.
bool CheckInputs(const std::vector<Mat3<double>>& rotations,
                 const std::vector<double>& weights, double rotation_tolerance,
                 std::vector<double>* effective, std::string* error) {
  std::ostringstream message;
  if (rotations.empty()) {
    *error = "AverageRotations: no rotations given";
    return false;
  }
  if (!weights.empty() && weights.size() != rotations.size()) {
    message << "AverageRotations: weights.size() = " << weights.size()
            << " does not match rotations.size() = " << rotations.size();
    *error = message.str();
    return false;
  }
  effective->assign(rotations.size(), 1.0);
  if (!weights.empty()) *effective = weights;
  double total = 0.0;
  for (size_t i = 0; i < effective->size(); ++i) {
    const double w = (*effective)[i];
    if (!std::isfinite(w) || w < 0.0) {
      message << "AverageRotations: weights[" << i << "] = " << w
              << " is not a finite non-negative number";
      *error = message.str();
      return false;
    }
    total += w;
  }
  if (!(total > 0.0)) {
    *error = "AverageRotations: the weights sum to 0";
    return false;
  }
  for (size_t i = 0; i < rotations.size(); ++i) {
    if (!so3::IsRotation(rotations[i], rotation_tolerance)) {
      message << "AverageRotations: rotations[" << i
              << "] is not a rotation matrix (tolerance " << rotation_tolerance
              << ")";
      *error = message.str();
      return false;
    }
  }
  return true;
}

}  // namespace

bool ParseRobustLoss(const std::string& name, RobustLoss* loss) {
  for (RobustLoss candidate : {RobustLoss::kNone, RobustLoss::kHuber,
                               RobustLoss::kCauchy, RobustLoss::kSoftLOne}) {
    if (name == RobustLossName(candidate)) {
      *loss = candidate;
      return true;
    }
  }
  return false;
}

const char* RobustLossName(RobustLoss loss) {
  switch (loss) {
    case RobustLoss::kNone:
      return "none";
    case RobustLoss::kHuber:
      return "huber";
    case RobustLoss::kCauchy:
      return "cauchy";
    case RobustLoss::kSoftLOne:
      return "softlone";
  }
  return "unknown";
}

bool RotationAveragingOptions::Check(std::string* error) const {
  std::ostringstream message;
  if (loss != RobustLoss::kNone &&
      !(std::isfinite(loss_scale) && loss_scale > 0.0)) {
    message << "RotationAveragingOptions: loss_scale = " << loss_scale
            << " must be a positive number (radians)";
  } else if (max_iterations < 1) {
    message << "RotationAveragingOptions: max_iterations = " << max_iterations
            << " must be >= 1";
  } else if (num_starts < 1) {
    message << "RotationAveragingOptions: num_starts = " << num_starts
            << " must be >= 1";
  } else if (!(rotation_tolerance > 0.0)) {
    message << "RotationAveragingOptions: rotation_tolerance = "
            << rotation_tolerance << " must be > 0";
  } else if (initial_rotation.has_value() &&
             !so3::IsRotation(*initial_rotation, rotation_tolerance)) {
    message << "RotationAveragingOptions: initial_rotation is not a rotation "
               "matrix";
  } else {
    return true;
  }
  *error = message.str();
  return false;
}

double WeightedMedian(std::vector<double> values,
                      const std::vector<double>& weights) {
  std::vector<size_t> order(values.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&values](size_t a, size_t b) { return values[a] < values[b]; });
  const double total = std::accumulate(weights.begin(), weights.end(), 0.0);
  double cumulative = 0.0;
  for (size_t i : order) {
    cumulative += weights[i];
    if (cumulative >= 0.5 * total) return values[i];
  }
  return values[order.back()];
}

std::vector<Mat3<double>> RobustInitialCandidates(
    const std::vector<Mat3<double>>& rotations,
    const std::vector<double>& weights, int count) {
  const size_t n = rotations.size();
  std::vector<Vec4<double>> quaternions(n);
  Mat3<double> weighted_sum = Mat3<double>::Zero();
  for (size_t i = 0; i < n; ++i) {
    quaternions[i] = so3::RotationToQuaternion(rotations[i]);
    weighted_sum += weights[i] * rotations[i];
  }
  std::vector<Mat3<double>> candidates = {so3::ProjectToRotation(weighted_sum)};
  const size_t num_from_inputs =
      std::min(n, static_cast<size_t>(kMaxInitCandidates));
  for (size_t k = 0; k < num_from_inputs; ++k) {
    candidates.push_back(rotations[k * n / num_from_inputs]);
  }

  std::vector<double> scores(candidates.size());
  std::vector<double> distances(n);
  for (size_t c = 0; c < candidates.size(); ++c) {
    const Vec4<double> q = so3::RotationToQuaternion(candidates[c]);
    for (size_t i = 0; i < n; ++i) {
      distances[i] = QuaternionAngle(q, quaternions[i]);
    }
    scores[c] = WeightedMedian(distances, weights);
  }
  std::vector<size_t> order(candidates.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&scores](size_t a, size_t b) {
    return scores[a] < scores[b];
  });
  std::vector<Mat3<double>> best;
  const size_t keep =
      std::min(order.size(), static_cast<size_t>(std::max(count, 1)));
  for (size_t k = 0; k < keep; ++k) best.push_back(candidates[order[k]]);
  return best;
}

Mat3<double> RobustInitialRotation(const std::vector<Mat3<double>>& rotations,
                                   const std::vector<double>& weights) {
  return RobustInitialCandidates(rotations, weights, 1).front();
}

namespace {

// One robust refinement from `start` (inputs already checked).
RotationAveragingResult RefineFrom(const std::vector<Mat3<double>>& rotations,
                                   const std::vector<double>& weights,
                                   const RotationAveragingOptions& options,
                                   const Mat3<double>& start) {
  RotationAveragingResult result;
  result.initial_rotation = start;

  // The base loss is shared by every residual through ScaledLoss (which does
  // not own it), so it must outlive the problem: declared first.
  const std::unique_ptr<ceres::LossFunction> base_loss =
      MakeLoss(options.loss, options.loss_scale);
  ceres::Problem problem;

  const bool quaternion =
      options.parameterization == RotationParam::kQuaternion;
  double parameters[4];
  if (quaternion) {
    const Vec4<double> q = so3::RotationToQuaternion(start);
    std::copy(q.data(), q.data() + 4, parameters);
    problem.AddParameterBlock(parameters, 4, new ceres::QuaternionManifold);
  } else {
    const Vec3<double> w = so3::Log(start);
    std::copy(w.data(), w.data() + 3, parameters);
    problem.AddParameterBlock(parameters, 3, new AxisAngleManifold);
  }

  for (size_t i = 0; i < rotations.size(); ++i) {
    const double weight = weights[i];
    if (weight == 0.0) continue;
    ceres::CostFunction* cost =
        quaternion ? LogQuaternionResidual::Create(rotations[i])
                   : LogAxisAngleResidual::Create(rotations[i]);
    // weight * rho(|r|^2); ScaledLoss with a null base scales |r|^2.
    ceres::LossFunction* loss = new ceres::ScaledLoss(
        base_loss.get(), weight, ceres::DO_NOT_TAKE_OWNERSHIP);
    problem.AddResidualBlock(cost, loss, parameters);
  }

  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::DENSE_QR;
  solver_options.max_num_iterations = options.max_iterations;
  solver_options.function_tolerance = 1e-16;
  solver_options.gradient_tolerance = 1e-16;
  solver_options.parameter_tolerance = 1e-14;
  solver_options.num_threads = 1;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);

  result.success = summary.IsSolutionUsable();
  result.converged = summary.termination_type == ceres::CONVERGENCE;
  result.message = summary.BriefReport();
  result.initial_cost = summary.initial_cost;
  result.final_cost = summary.final_cost;
  result.iterations =
      summary.num_successful_steps + summary.num_unsuccessful_steps;
  result.rotation =
      quaternion
          ? so3::QuaternionToRotation(Vec4<double>(
                parameters[0], parameters[1], parameters[2], parameters[3]))
          : so3::Exp(Vec3<double>(parameters[0], parameters[1], parameters[2]));
  return result;
}


}  // namespace

RotationAveragingResult AverageRotations(
    const std::vector<Mat3<double>>& rotations,
    const std::vector<double>& weights,
    const RotationAveragingOptions& options) {
  RotationAveragingResult result;
  std::vector<double> effective_weights;
  if (!options.Check(&result.message) ||
      !CheckInputs(rotations, weights, options.rotation_tolerance,
                   &effective_weights, &result.message)) {
    return result;
  }
  const std::vector<Mat3<double>> starts =
      options.initial_rotation.has_value()
          ? std::vector<Mat3<double>>{*options.initial_rotation}
          : RobustInitialCandidates(rotations, effective_weights,
                                    options.num_starts);
  result = RefineFrom(rotations, effective_weights, options, starts.front());
  if (starts.size() == 1) return result;
  // Several starts: each is screened by a short refinement on a strided
  // subsample (a full one per start would cost num_starts x as much: 2.5 s
  // per start on 3000 inputs), the screened winner's end point is refined on
  // all inputs, and the lower of that and the first start's result is kept.
  const size_t n = rotations.size();
  const size_t stride = std::max<size_t>(1, n / kScreeningInputs);
  std::vector<Mat3<double>> sample;
  std::vector<double> sample_weights;
  for (size_t i = 0; i < n; i += stride) {
    sample.push_back(rotations[i]);
    sample_weights.push_back(effective_weights[i]);
  }
  RotationAveragingOptions screening = options;
  screening.max_iterations =
      std::min(options.max_iterations, kScreeningIterations);
  double best_screened = std::numeric_limits<double>::infinity();
  size_t winner = 0;
  Mat3<double> winner_end = starts.front();
  for (size_t k = 0; k < starts.size(); ++k) {
    const RotationAveragingResult screened =
        RefineFrom(sample, sample_weights, screening, starts[k]);
    if (screened.success && screened.final_cost < best_screened) {
      best_screened = screened.final_cost;
      winner = k;
      winner_end = screened.rotation;
    }
  }
  if (winner == 0) return result;
  RotationAveragingResult attempt =
      RefineFrom(rotations, effective_weights, options, winner_end);
  attempt.initial_rotation = starts[winner];
  if (attempt.success &&
      (!result.success || attempt.final_cost < result.final_cost)) {
    result = std::move(attempt);
  }
  return result;
}

}  // namespace posereg::cost_functions
