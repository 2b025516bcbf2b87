#include "cost_functions/pose_losses.h"

#include <cmath>

#include "ceres/jet.h"

namespace posereg::cost_functions {

const char* RotationParamName(RotationParam param) {
  return param == RotationParam::kAxisAngle ? "axis_angle" : "quaternion";
}

bool ParseRotationParam(const std::string& name, RotationParam* param) {
  for (RotationParam p :
       {RotationParam::kAxisAngle, RotationParam::kQuaternion}) {
    if (name == RotationParamName(p)) {
      *param = p;
      return true;
    }
  }
  return false;
}

namespace {

// loss = |r(pred)| with r the Log residual, gradient = (dr/dpred)^T r / |r|;
// Error(pred, target, r) evaluates r on N-dimensional Jets.
template <int N, typename ErrorFn>
double LogNormLossAndGradient(const double* pred, const RotationTarget& target,
                              ErrorFn error_fn, double* gradient) {
  using Jet = ceres::Jet<double, N>;
  Jet pred_jet[N];
  for (int i = 0; i < N; ++i) pred_jet[i] = Jet(pred[i], i);
  Jet r[3];
  error_fn(pred_jet, target, r);
  const double loss =
      std::sqrt(r[0].a * r[0].a + r[1].a * r[1].a + r[2].a * r[2].a);
  if (gradient != nullptr) {
    for (int i = 0; i < N; ++i) gradient[i] = 0.0;
    if (loss > 0.0) {
      for (int k = 0; k < 3; ++k) {
        for (int i = 0; i < N; ++i) gradient[i] += r[k].a * r[k].v[i] / loss;
      }
    }
  }
  return loss;
}

}  // namespace

double GeodesicAxisAngleLossAndGradient(const double* pred,
                                        const RotationTarget& target,
                                        double* gradient) {
  return LogNormLossAndGradient<3>(
      pred, target,
      [](const auto* p, const RotationTarget& t, auto* r) {
        LogAxisAngleError(p, t, r);
      },
      gradient);
}

double GeodesicQuaternionLossAndGradient(const double* pred,
                                         const RotationTarget& target,
                                         double* gradient) {
  return LogNormLossAndGradient<4>(
      pred, target,
      [](const auto* p, const RotationTarget& t, auto* r) {
        LogQuaternionError(p, t, r);
      },
      gradient);
}

double MseAxisAngleLossAndGradient(const double* pred,
                                   const RotationTarget& target,
                                   double* gradient) {
  double e[3];
  MseAxisAngleError(pred, target, e);
  if (gradient != nullptr) {
    for (int i = 0; i < 3; ++i) gradient[i] = 2.0 * e[i];
  }
  return e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
}

double MseQuaternionLossAndGradient(const double* pred,
                                    const RotationTarget& target,
                                    double* gradient) {
  double e[4];
  MseQuaternionError(pred, target, e);
  if (gradient != nullptr) {
    for (int i = 0; i < 4; ++i) gradient[i] = 2.0 * e[i];
  }
  return e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
}

double PoseLossAndGradient(RotationParam param, PoseLoss loss,
                           const double* pred, const RotationTarget& target,
                           double* gradient) {
  if (param == RotationParam::kAxisAngle) {
    return loss == PoseLoss::kGeodesic
               ? GeodesicAxisAngleLossAndGradient(pred, target, gradient)
               : MseAxisAngleLossAndGradient(pred, target, gradient);
  }
  return loss == PoseLoss::kGeodesic
             ? GeodesicQuaternionLossAndGradient(pred, target, gradient)
             : MseQuaternionLossAndGradient(pred, target, gradient);
}

so3::Mat3<double> OutputToRotation(RotationParam param, const double* pred) {
  if (param == RotationParam::kAxisAngle) {
    return so3::Exp(so3::Vec3<double>(pred[0], pred[1], pred[2]));
  }
  return so3::QuaternionToRotation(
      so3::Vec4<double>(pred[0], pred[1], pred[2], pred[3]));
}

}  // namespace posereg::cost_functions
