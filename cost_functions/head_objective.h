// Pose-head training objectives on cached features, for the Ceres solvers
// (and shared with the first-order solvers in src/train).
//
// A head maps a feature f_i to raw outputs o_i (3 for axis-angle after
// pi*tanh, 4 for a quaternion before or after L2 normalisation, 6 or 9
// linear outputs for 6D and SVD). The
// objective over a set of N samples is the mean per-sample loss
//
//   L(theta) = 1/N sum_i loss(o_i(theta), R_i)
//
// with loss one of (HeadLoss):
//   kMse        |o_i - rep(R_i)|^2 in representation space (warm start);
//   kGeodesic   the paper's d_A (axis-angle) or d_Q (quaternion), computed
//               stably as |Log(R_i^T R(o_i))|;
//   kLogRobust  rho(|r_i|^2) with r_i = Log(R_i^T R(o_i)) the 3-vector log
//               residual and rho a robust function of the squared angle:
//                 none      rho(s) = s              (sum of squared angles)
//                 angle     rho(s) = sqrt(s + d^2) - d   (-> the paper's sum
//                           of geodesic angles as d -> 0; d = scale)
//                 huber, cauchy, softlone: Ceres's losses with scale a
//                           (RobustRho below gives the exact forms).
//
// HeadObjective evaluates L and dL/dtheta with the network's backward pass
// in chunks (BatchNorm in batch mode per chunk, so the objective is a fixed
// deterministic function for a fixed chunking). HeadFirstOrderFunction wraps
// it for ceres::GradientProblemSolver (L-BFGS and the other line-search
// directions). OutputLayerCost is one residual block per sample for
// Levenberg-Marquardt on the output layer with the hidden layers fixed.
#ifndef POSEREG_COST_FUNCTIONS_HEAD_OBJECTIVE_H_
#define POSEREG_COST_FUNCTIONS_HEAD_OBJECTIVE_H_

#include <ceres/ceres.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "cost_functions/pose_losses.h"
#include "network/network.h"

namespace posereg::cost_functions {

struct HeadLoss {
  enum class Kind { kMse, kGeodesic, kLogRobust };
  enum class Robust { kNone, kAngle, kHuber, kCauchy, kSoftLOne };
  Kind kind = Kind::kGeodesic;
  Robust robust = Robust::kAngle;
  double scale = 1e-3;  // radians; d for kAngle, a for the Ceres-style losses

  // "mse", "geodesic", "log", "log:<robust>[:<scale>]" e.g. "log:cauchy:0.2".
  static bool Parse(const std::string& text, HeadLoss* loss,
                    std::string* error);
  std::string ToString() const;
};

// rho(s) and rho'(s) for a squared angle s >= 0 (see the header comment):
//   none      s                                  1
//   angle     sqrt(s + d^2) - d                  1 / (2 sqrt(s + d^2))
//   huber     s (s <= a^2);  2 a sqrt(s) - a^2   1;  a / sqrt(s)
//   cauchy    a^2 log(1 + s / a^2)               1 / (1 + s / a^2)
//   softlone  2 a^2 (sqrt(1 + s / a^2) - 1)      1 / sqrt(1 + s / a^2)
// Each is ceres's loss with its scale a (ceres::HuberLoss(a) etc.), and each
// behaves like s near 0 except `angle`, which behaves like the angle sqrt(s).
void RobustRho(HeadLoss::Robust robust, double scale, double s, double* rho,
               double* drho);

// The Ceres LossFunction with the same rho (Ceres's cost is 1/2 sum rho, so
// it is scaled by 2 to match), or nullptr for kNone. Caller owns it (or hands
// it to a ceres::Problem).
ceres::LossFunction* MakeCeresLoss(HeadLoss::Robust robust, double scale);

// Per-sample loss and dloss/d(raw head output) (3 or 4 entries).
double HeadSampleLoss(RotationParam param, const HeadLoss& loss,
                      const double* output, const RotationTarget& target,
                      double* gradient);

// The training set of one head: N feature rows (row-major, contiguous,
// not owned) and their targets.
struct HeadData {
  const float* features = nullptr;
  int64_t num_samples = 0;
  int64_t feature_dim = 0;
  std::vector<RotationTarget> targets;
};

// T = float is what the solvers use; T = double (a NetworkT<double> head) is
// the same objective in double precision, for gradient checks against finite
// differences (float rounding swamps central differences at useful steps).
template <typename T>
class HeadObjectiveT {
 public:
  // `head` ends in the pose output layer (pi*tanh or l2_normalize); the loss
  // is taken on its final output.
  HeadObjectiveT(network::NetworkT<T>* head, RotationParam param,
                 const HeadData* data, int chunk_size = 1024);

  // Mean loss over the data at the head's current parameters; with
  // gradient != nullptr also its gradient with respect to the head's flat
  // parameters (gradient->size() == num_parameters()). BatchNorm runs in
  // batch mode per chunk (training mode), dropout is off.
  double Evaluate(const HeadLoss& loss, std::vector<T>* gradient);

  int64_t num_parameters() const { return head_->num_parameters(); }
  network::NetworkT<T>* head() { return head_; }
  int64_t num_samples() const { return data_->num_samples; }

 private:
  network::NetworkT<T>* head_;
  RotationParam param_;
  const HeadData* data_;
  int chunk_size_;
  network::TensorT<T> grad_output_;
  // The chunk's features converted to T (unused for T = float, which views
  // the cached rows directly).
  network::TensorT<T> input_;
  std::vector<double> sample_losses_;
};

using HeadObjective = HeadObjectiveT<float>;

// The parameters the L2 (Tikhonov) term penalises: the weight matrices and
// kernels (rank >= 2). Biases and BatchNorm's scale and shift are not
// penalised: they set the output's offset (the output bias starts at the
// category's mean rotation) and the features' scale, not the fit's
// complexity.
template <typename T>
bool IsPenalised(const network::ParameterT<T>& parameter) {
  return parameter.shape.rank() >= 2;
}

// [begin, end) ranges of the penalised parameters in the head's flat
// parameter buffer.
template <typename T>
std::vector<std::pair<int64_t, int64_t>> PenalisedRanges(
    network::NetworkT<T>& head);

// ceres::FirstOrderFunction over the head's flat parameters (double copies of
// the network's parameters). Each Evaluate writes the parameters into the
// head. With l2 = lambda > 0 the function is the regularised objective
//   F(theta) = L(theta) + lambda/2 sum_{k in W} theta_k^2,
//   dF/dtheta_k = dL/dtheta_k + lambda theta_k   (k in W, else dL/dtheta_k),
// W the penalised entries (PenalisedRanges): the same term that the
// first-order solvers' weight decay adds to their gradients.
template <typename T>
class HeadFirstOrderFunctionT : public ceres::FirstOrderFunction {
 public:
  HeadFirstOrderFunctionT(HeadObjectiveT<T>* objective, HeadLoss loss,
                          double l2 = 0.0);
  bool Evaluate(const double* parameters, double* cost,
                double* gradient) const override;
  int NumParameters() const override {
    return static_cast<int>(objective_->num_parameters());
  }
  int64_t evaluations() const { return evaluations_; }

 private:
  HeadObjectiveT<T>* objective_;
  HeadLoss loss_;
  double l2_;
  std::vector<std::pair<int64_t, int64_t>> penalised_;
  mutable std::vector<T> gradient_;
  mutable int64_t evaluations_ = 0;
};

// Ridge term of Levenberg-Marquardt on the output layer: one residual block
// r = sqrt(n lambda) vec(W) on the output weights W (size entries), so that
// its Ceres cost 1/2 |r|^2 = n lambda/2 |W|^2 is n times
// HeadFirstOrderFunction's L2 term, as the n per-sample blocks (1/2 sum rho,
// rho scaled by 2) are n times its mean loss: LM and L-BFGS minimise the same
// regularised objective. Does nothing when lambda == 0.
void AddOutputLayerRidge(ceres::Problem* problem, double* weights, int size,
                         int64_t num_samples, double lambda);

using HeadFirstOrderFunction = HeadFirstOrderFunctionT<float>;

// The head's output layer for a parameterisation: pi tanh (axis-angle), L2
// normalisation (quaternion), linear (6D, SVD).
network::PoseOutput PoseOutputOf(RotationParam param);

// One sample's residual for Levenberg-Marquardt on the head's output layer
// y = W h + b with the hidden features h (dimension H) fixed:
//   axis-angle  o = s tanh(y),  r = Log(R^T Exp(o))
//   quaternion  r = Log(R^T R(y))   (scale invariant: no normalisation needed)
//   6D, SVD     r = Log(R^T R(y))   with R(y) Gram-Schmidt or the nearest
//                                   rotation (pose_losses.h)
// Parameter blocks: W (row-major, out x H) and b (out). Residuals: 3.
// Jacobians are analytic: dr/dW = (dr/dy) (x) h^T, dr/db = dr/dy, with dr/dy
// from LogResidualAndJacobian.
class OutputLayerCost : public ceres::CostFunction {
 public:
  OutputLayerCost(RotationParam param, double tanh_scale, const float* hidden,
                  int hidden_dim, const RotationTarget* target);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;

 private:
  RotationParam param_;
  double tanh_scale_;
  const float* hidden_;
  int hidden_dim_;
  int outputs_;
  const RotationTarget* target_;
};

}  // namespace posereg::cost_functions

#endif  // POSEREG_COST_FUNCTIONS_HEAD_OBJECTIVE_H_
