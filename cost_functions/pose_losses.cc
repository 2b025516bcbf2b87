#include "cost_functions/pose_losses.h"

#include <glog/logging.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "ceres/jet.h"
#include "src/so3/matrix_fisher.h"
#include "src/so3/pascal3d_camera.h"

namespace posereg::cost_functions {

namespace {

template <int N>
using Jet = ceres::Jet<double, N>;

// r = Error(output) on N-dimensional Jets, and dr/doutput (3 x N).
// GCC 12 reports the Jets' vectorised derivative lanes as maybe
// uninitialised here (a false positive: Jet's constructor sets every lane
// and the error functions write every residual); silenced for this function
// only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
template <int N, typename ErrorFn>
void JetResidual(const double* output, const RotationTarget& target,
                 ErrorFn error_fn, double* r, double* jacobian) {
  Jet<N> o[N], res[3];
  for (int i = 0; i < N; ++i) o[i] = Jet<N>(output[i], i);
  error_fn(o, target, res);
  for (int i = 0; i < 3; ++i) {
    r[i] = res[i].a;
    if (jacobian != nullptr) {
      for (int j = 0; j < N; ++j) jacobian[i * N + j] = res[i].v[j];
    }
  }
}
#pragma GCC diagnostic pop

// The 6D prediction's Log residual: Gram-Schmidt, then the relative
// quaternion of the rotation (Shepperd's method is smooth on each branch).
template <typename T>
void LogSixDError(const T* pred, const RotationTarget& target, T* residual) {
  const so3::Vec4<T> q = so3::RotationToQuaternion(so3::SixDToRotation(pred));
  LogQuaternionError(q.data(), target, residual);
}

}  // namespace

const char* RotationParamName(RotationParam param) {
  switch (param) {
    case RotationParam::kAxisAngle:
      return "axis_angle";
    case RotationParam::kQuaternion:
      return "quaternion";
    case RotationParam::kSixD:
      return "6d";
    case RotationParam::kSvd:
      return "svd";
    case RotationParam::kBins24:
      return "bins24";
    case RotationParam::kBins360:
      return "bins360";
    case RotationParam::kMatrixFisher:
      return "matrix_fisher";
    case RotationParam::kBinDelta24:
      return "bin_delta24";
  }
  return "?";
}

const char* OwnTrainingLossName(RotationParam param) {
  if (IsClassification(param)) return "cross-entropy";
  if (IsProbabilistic(param)) return "negative log-likelihood";
  if (IsBinDelta(param)) return "cross-entropy + geodesic";
  return "geodesic";
}

const char* RotationParamNames() {
  return "axis_angle, quaternion, 6d, svd, bins24, bins360, matrix_fisher, "
         "bin_delta24";
}

bool ParseRotationParam(const std::string& name, RotationParam* param) {
  auto find_in = [&](const auto& list) {
    for (RotationParam p : list) {
      if (name == RotationParamName(p)) {
        *param = p;
        return true;
      }
    }
    return false;
  };
  return find_in(kRotationParams) || find_in(kClassificationParams) ||
         find_in(kProbabilisticParams) || find_in(kBinDeltaParams);
}

namespace {

// The bin of an angle (radians) on a circle cut into `bins` bins from 0.
int AngleBin(double angle, int bins) {
  const double two_pi = 2 * so3::kPi;
  double wrapped = std::fmod(angle, two_pi);
  if (wrapped < 0) wrapped += two_pi;
  const int k = static_cast<int>(std::floor(wrapped / (two_pi / bins)));
  // wrapped + 2 pi can round to 2 pi exactly for a tiny negative angle.
  return std::clamp(k, 0, bins - 1);
}

}  // namespace

void ViewpointToBins(RotationParam param, const so3::ViewAngles<double>& view,
                     int bins[3]) {
  const int b = NumBins(param);
  CHECK_GT(b, 0) << RotationParamName(param) << " is not a classification";
  bins[0] = AngleBin(view.azimuth, b);
  bins[1] = AngleBin(view.elevation, b);
  bins[2] = AngleBin(view.theta, b);
}

void RotationToBins(RotationParam param, const so3::Mat3<double>& R,
                    int bins[3]) {
  ViewpointToBins(param, so3::RotationToViewpoint(R), bins);
}

double BinCrossEntropyLossAndGradient(RotationParam param, const double* pred,
                                      const RotationTarget& target,
                                      double* gradient) {
  const int b = NumBins(param);
  int truth[3];
  ViewpointToBins(param, target.viewpoint, truth);
  double loss = 0;
  for (int a = 0; a < 3; ++a) {
    const double* z = pred + a * b;
    // log sum exp, shifted by the maximum so that exp cannot overflow.
    const double top = *std::max_element(z, z + b);
    double sum = 0;
    for (int j = 0; j < b; ++j) sum += std::exp(z[j] - top);
    const double log_sum = top + std::log(sum);
    loss += log_sum - z[truth[a]];
    if (gradient != nullptr) {
      for (int j = 0; j < b; ++j)
        gradient[a * b + j] = std::exp(z[j] - log_sum);
      gradient[a * b + truth[a]] -= 1;
    }
  }
  return loss;
}

void LogResidualAndJacobian(RotationParam param, const double* output,
                            const RotationTarget& target, double* r,
                            double* jacobian) {
  CHECK(!IsClassification(param) && !IsBinDelta(param))
      << RotationParamName(param) << " outputs have no Log residual";
  switch (param) {
    case RotationParam::kBins24:
    case RotationParam::kBins360:
    case RotationParam::kBinDelta24:
      return;
    case RotationParam::kAxisAngle:
      JetResidual<3>(
          output, target,
          [](const auto* p, const RotationTarget& t, auto* res) {
            LogAxisAngleError(p, t, res);
          },
          r, jacobian);
      return;
    case RotationParam::kQuaternion:
      JetResidual<4>(
          output, target,
          [](const auto* p, const RotationTarget& t, auto* res) {
            LogQuaternionError(p, t, res);
          },
          r, jacobian);
      return;
    case RotationParam::kSixD:
      JetResidual<6>(
          output, target,
          [](const auto* p, const RotationTarget& t, auto* res) {
            LogSixDError(p, t, res);
          },
          r, jacobian);
      return;
    case RotationParam::kSvd:
    case RotationParam::kMatrixFisher: {
      // M row-major: Eigen's Map of a row-major 3x3.
      const so3::Mat3<double> M =
          Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(
              output);
      Eigen::Matrix<double, 4, 9> dq_dm;
      const so3::Vec4<double> q =
          so3::ProcrustesQuaternion(M, jacobian ? &dq_dm : nullptr);
      double dr_dq[12];
      JetResidual<4>(
          q.data(), target,
          [](const auto* p, const RotationTarget& t, auto* res) {
            LogQuaternionError(p, t, res);
          },
          r, jacobian ? dr_dq : nullptr);
      if (jacobian == nullptr) return;
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 9; ++j) {
          double sum = 0;
          for (int k = 0; k < 4; ++k) sum += dr_dq[i * 4 + k] * dq_dm(k, j);
          jacobian[i * 9 + j] = sum;
        }
      }
      return;
    }
  }
}

namespace {

// loss = |r|, gradient = (dr/dpred)^T r / |r| (0 at r = 0).
double GeodesicLossAndGradient(RotationParam param, const double* pred,
                               const RotationTarget& target, double* gradient) {
  const int n = NumOutputs(param);
  double r[3], jacobian[3 * kMaxRegressionOutputs];
  LogResidualAndJacobian(param, pred, target, r, gradient ? jacobian : nullptr);
  const double loss = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
  if (gradient != nullptr) {
    for (int i = 0; i < n; ++i) gradient[i] = 0.0;
    if (loss > 0.0) {
      for (int k = 0; k < 3; ++k) {
        for (int i = 0; i < n; ++i)
          gradient[i] += r[k] * jacobian[k * n + i] / loss;
      }
    }
  }
  return loss;
}

// |pred - target|^2 over n entries, gradient 2 (pred - target).
double SquaredDifference(const double* pred, const double* target, int n,
                         double* gradient) {
  double loss = 0;
  for (int i = 0; i < n; ++i) {
    const double e = pred[i] - target[i];
    loss += e * e;
    if (gradient != nullptr) gradient[i] = 2.0 * e;
  }
  return loss;
}

}  // namespace

double GeodesicAxisAngleLossAndGradient(const double* pred,
                                        const RotationTarget& target,
                                        double* gradient) {
  return GeodesicLossAndGradient(RotationParam::kAxisAngle, pred, target,
                                 gradient);
}

double GeodesicQuaternionLossAndGradient(const double* pred,
                                         const RotationTarget& target,
                                         double* gradient) {
  return GeodesicLossAndGradient(RotationParam::kQuaternion, pred, target,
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

double MatrixFisherLossAndGradient(const double* pred,
                                   const RotationTarget& target,
                                   double* gradient) {
  using RowMajor = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
  const so3::Mat3<double> A = Eigen::Map<const RowMajor>(pred);
  so3::Mat3<double> dA;
  const double loss = so3::MatrixFisherNegativeLogLikelihood(
      A, target.rotation, gradient ? &dA : nullptr);
  if (gradient != nullptr) {
    Eigen::Map<RowMajor> out(gradient);
    out = dA;
  }
  return loss;
}

int NearestPoseBin(const PoseBinCentres& centres, const so3::Mat3<double>& R) {
  CHECK(!centres.empty());
  int best = 0;
  double best_trace = -std::numeric_limits<double>::infinity();
  for (size_t k = 0; k < centres.size(); ++k) {
    // tr(C^T R) = sum_ij C_ij R_ij = 1 + 2 cos(angle): larger is nearer.
    const double trace = centres[k].cwiseProduct(R).sum();
    if (trace > best_trace) {
      best_trace = trace;
      best = static_cast<int>(k);
    }
  }
  return best;
}

void AssignPoseBin(const PoseBinCentres& centres, RotationTarget* target) {
  target->pose_bin = NearestPoseBin(centres, target->rotation);
  target->bin_residual =
      std::make_shared<const RotationTarget>(so3::Mat3<double>(
          centres[target->pose_bin].transpose() * target->rotation));
}

double BinDeltaLossAndGradient(RotationParam param, PoseLoss loss,
                               const double* pred, const RotationTarget& target,
                               double* gradient) {
  const int bins = NumPoseBins(param);
  CHECK_GT(bins, 0) << RotationParamName(param) << " is not bin + delta";
  CHECK(target.pose_bin >= 0 && target.pose_bin < bins && target.bin_residual)
      << "a bin + delta target needs its pose bin (AssignPoseBin)";
  const int k = target.pose_bin;
  // log sum exp, shifted by the maximum so that exp cannot overflow.
  const double top = *std::max_element(pred, pred + bins);
  double sum = 0;
  for (int j = 0; j < bins; ++j) sum += std::exp(pred[j] - top);
  const double log_sum = top + std::log(sum);
  double value = log_sum - pred[k];
  const double* delta = pred + bins + 3 * k;
  double delta_gradient[3];
  double* g = gradient ? delta_gradient : nullptr;
  value +=
      loss == PoseLoss::kGeodesic
          ? GeodesicAxisAngleLossAndGradient(delta, *target.bin_residual, g)
          : MseAxisAngleLossAndGradient(delta, *target.bin_residual, g);
  if (gradient != nullptr) {
    std::fill(gradient, gradient + NumOutputs(param), 0.0);
    for (int j = 0; j < bins; ++j) gradient[j] = std::exp(pred[j] - log_sum);
    gradient[k] -= 1;
    for (int i = 0; i < 3; ++i) gradient[bins + 3 * k + i] = delta_gradient[i];
  }
  return value;
}

double PoseLossAndGradient(RotationParam param, PoseLoss loss,
                           const double* pred, const RotationTarget& target,
                           double* gradient) {
  if (IsBinDelta(param)) {
    return BinDeltaLossAndGradient(param, loss, pred, target, gradient);
  }
  if (IsClassification(param)) {
    return BinCrossEntropyLossAndGradient(param, pred, target, gradient);
  }
  if (param == RotationParam::kMatrixFisher && loss == PoseLoss::kGeodesic) {
    return MatrixFisherLossAndGradient(pred, target, gradient);
  }
  if (loss == PoseLoss::kGeodesic) {
    return GeodesicLossAndGradient(param, pred, target, gradient);
  }
  switch (param) {
    case RotationParam::kAxisAngle:
      return MseAxisAngleLossAndGradient(pred, target, gradient);
    case RotationParam::kQuaternion:
      return MseQuaternionLossAndGradient(pred, target, gradient);
    case RotationParam::kSixD:
    case RotationParam::kSvd:
    case RotationParam::kMatrixFisher: {
      double rep[kMaxRegressionOutputs];
      RotationToOutput(param, target.rotation, rep);
      return SquaredDifference(pred, rep, NumOutputs(param), gradient);
    }
    case RotationParam::kBins24:
    case RotationParam::kBins360:
    case RotationParam::kBinDelta24:
      break;  // handled above
  }
  return 0;
}

so3::Mat3<double> OutputToRotation(RotationParam param, const double* pred,
                                   const PoseBinCentres* centres) {
  switch (param) {
    case RotationParam::kAxisAngle:
      return so3::Exp(so3::Vec3<double>(pred[0], pred[1], pred[2]));
    case RotationParam::kQuaternion:
      return so3::QuaternionToRotation(
          so3::Vec4<double>(pred[0], pred[1], pred[2], pred[3]));
    case RotationParam::kSixD:
      return so3::SixDToRotation(pred);
    case RotationParam::kSvd:
    case RotationParam::kMatrixFisher:
      return so3::ProjectToRotation(
          Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(pred));
    case RotationParam::kBins24:
    case RotationParam::kBins360: {
      const int b = NumBins(param);
      const double width = 2 * so3::kPi / b;
      double centre[3];
      for (int a = 0; a < 3; ++a) {
        const double* z = pred + a * b;
        centre[a] = (std::max_element(z, z + b) - z + 0.5) * width;
      }
      return so3::ViewpointToRotation(centre[0], centre[1], centre[2]);
    }
    case RotationParam::kBinDelta24: {
      const int bins = NumPoseBins(param);
      CHECK(centres && static_cast<int>(centres->size()) == bins)
          << "a bin + delta output needs its head's " << bins << " pose bins";
      const int k =
          static_cast<int>(std::max_element(pred, pred + bins) - pred);
      const double* d = pred + bins + 3 * k;
      return (*centres)[k] * so3::Exp(so3::Vec3<double>(d[0], d[1], d[2]));
    }
  }
  return so3::Mat3<double>::Identity();
}

void RotationToOutput(RotationParam param, const so3::Mat3<double>& R,
                      double* output, const PoseBinCentres* centres) {
  switch (param) {
    case RotationParam::kAxisAngle: {
      const so3::Vec3<double> w = so3::Log(R);
      for (int i = 0; i < 3; ++i) output[i] = w(i);
      return;
    }
    case RotationParam::kQuaternion: {
      const so3::Vec4<double> q = so3::RotationToQuaternion(R);
      for (int i = 0; i < 4; ++i) output[i] = q(i);
      return;
    }
    case RotationParam::kSixD:
      for (int i = 0; i < 3; ++i) {
        output[i] = R(i, 0);
        output[3 + i] = R(i, 1);
      }
      return;
    case RotationParam::kSvd:
    case RotationParam::kMatrixFisher:
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) output[3 * i + j] = R(i, j);
      }
      return;
    case RotationParam::kBins24:
    case RotationParam::kBins360: {
      const int b = NumBins(param);
      int bins[3];
      RotationToBins(param, R, bins);
      std::fill(output, output + 3 * b, 0.0);
      for (int a = 0; a < 3; ++a) output[a * b + bins[a]] = 1;
      return;
    }
    case RotationParam::kBinDelta24: {
      const int bins = NumPoseBins(param);
      CHECK(centres && static_cast<int>(centres->size()) == bins)
          << "a bin + delta output needs its head's " << bins << " pose bins";
      std::fill(output, output + NumOutputs(param), 0.0);
      const int k = NearestPoseBin(*centres, R);
      output[k] = 1;
      const so3::Vec3<double> d =
          so3::Log(so3::Mat3<double>((*centres)[k].transpose() * R));
      for (int i = 0; i < 3; ++i) output[bins + 3 * k + i] = d(i);
      return;
    }
  }
}

}  // namespace posereg::cost_functions
