// Per-sample pose losses of the seed paper (Mahendran, Ali, Vidal 2017) as
// plain functions, shared by the Ceres residuals in this folder and by the
// first-order training path (network backward pass).
//
// A pose head outputs either an axis-angle vector w (3 numbers, R = Exp(w))
// or a quaternion q (4 numbers (w, x, y, z), not necessarily unit,
// R = R(q / |q|)). The ground truth is a rotation matrix R_gt, wrapped in a
// RotationTarget that caches its quaternion and axis-angle forms.
//
// The templated functions are written with unqualified math calls and only
// compare scalars with each other, so ceres::Jet passes through them. The
// double-precision *LossAndGradient functions return the loss and its
// gradient with respect to the 3 or 4 raw network outputs.
#ifndef POSEREG_COST_FUNCTIONS_POSE_LOSSES_H_
#define POSEREG_COST_FUNCTIONS_POSE_LOSSES_H_

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "src/so3/rotation.h"

namespace posereg::cost_functions {

// How a pose head parameterises its rotation output.
enum class RotationParam {
  kAxisAngle,   // 3 outputs w, R = Exp(w)
  kQuaternion,  // 4 outputs (w, x, y, z), R = R(q / |q|)
  kSixD,        // 6 outputs (a1, a2), R = Gram-Schmidt (so3::SixDToRotation)
  kSvd,         // 9 outputs M (row-major), R = the rotation nearest to M
                // (so3::ProcrustesQuaternion; the SVD projection)
  // Classification (Tulsiani & Malik's viewpoint bins; Render for CNN's 360):
  // 3 B scores, B per angle (azimuth, elevation, theta), each angle's circle
  // cut into B bins of width w = 2 pi / B, bin k = [k w, (k + 1) w) after
  // wrapping the angle into [0, 2 pi). R = R(a, e, t) of the three argmax
  // bins' centres (k + 1/2) w (so3::ViewpointToRotation).
  kBins24,   // B = 24 (15 degree bins)
  kBins360,  // B = 360 (1 degree bins)
  // Probabilistic: 9 outputs A (row-major), the parameter of the matrix
  // Fisher distribution p(R | A) = exp(tr(A^T R)) / c(A) (Mohlin et al.
  // 2020; src/so3/matrix_fisher.h); R = its mode, the rotation nearest to A
  // (as kSvd), and the singular values of A its concentration.
  kMatrixFisher,
  // Bin + delta (Mahendran, Ali, Vidal 2018): K = 24 pose bins, the
  // k-means centres C_1..C_K of the category's training rotations
  // (PoseBinCentres, cost_functions/pose_bins.h), saved with the head. 4 K
  // outputs: K bin scores z, then K axis-angle deltas d_k (3 each, linear).
  // R = C_k Exp(d_k) for the highest-scoring bin k (the lowest index wins a
  // tie). Loss: the cross-entropy of z against the truth's bin k* (its
  // nearest centre) plus the geodesic angle between Exp(d_k*) and the
  // residual C_k*^T R_gt, i.e. between C_k* Exp(d_k*) and R_gt.
  kBinDelta24,
};

// The regression parameterisations (a continuous output with a Log
// residual), in declaration order.
inline constexpr RotationParam kRotationParams[] = {
    RotationParam::kAxisAngle, RotationParam::kQuaternion, RotationParam::kSixD,
    RotationParam::kSvd};
// The classification ones.
inline constexpr RotationParam kClassificationParams[] = {
    RotationParam::kBins24, RotationParam::kBins360};
// The probabilistic ones (a distribution over SO(3) per sample).
inline constexpr RotationParam kProbabilisticParams[] = {
    RotationParam::kMatrixFisher};
// The classification + regression mixtures.
inline constexpr RotationParam kBinDeltaParams[] = {RotationParam::kBinDelta24};

// The one spelling of each parameterisation, in flags and in heads files:
// "axis_angle", "quaternion", "6d", "svd", "bins24", "bins360",
// "matrix_fisher", "bin_delta24". Parse refuses
// any other name (false, *param unchanged).
const char* RotationParamName(RotationParam param);
bool ParseRotationParam(const std::string& name, RotationParam* param);
// The names above, comma-separated, for help texts and error messages.
const char* RotationParamNames();

// Bins per angle of a classification parameterisation, 0 for regression.
constexpr int NumBins(RotationParam param) {
  return param == RotationParam::kBins24    ? 24
         : param == RotationParam::kBins360 ? 360
                                            : 0;
}
constexpr bool IsClassification(RotationParam param) {
  return NumBins(param) > 0;
}
constexpr bool IsProbabilistic(RotationParam param) {
  return param == RotationParam::kMatrixFisher;
}
// Pose bins of a bin + delta parameterisation (K), 0 for the others.
constexpr int NumPoseBins(RotationParam param) {
  return param == RotationParam::kBinDelta24 ? 24 : 0;
}
constexpr bool IsBinDelta(RotationParam param) {
  return NumPoseBins(param) > 0;
}
// A head trained with a loss of its own (the classifications'
// cross-entropy, the matrix Fisher negative log-likelihood, bin + delta's
// cross-entropy plus geodesic) rather than an angle of a Log residual: no
// robust log losses, no Levenberg-Marquardt.
constexpr bool HasOwnTrainingLoss(RotationParam param) {
  return IsClassification(param) || IsProbabilistic(param) || IsBinDelta(param);
}
// The name of that loss, for messages and tables: "cross-entropy",
// "negative log-likelihood", "cross-entropy + geodesic"; "geodesic" for the
// regressions.
const char* OwnTrainingLossName(RotationParam param);

// Number of network outputs of a parameterisation (3, 4, 6, 9, 3 B or 4 K).
constexpr int NumOutputs(RotationParam param) {
  switch (param) {
    case RotationParam::kAxisAngle:
      return 3;
    case RotationParam::kQuaternion:
      return 4;
    case RotationParam::kSixD:
      return 6;
    case RotationParam::kSvd:
    case RotationParam::kMatrixFisher:
      return 9;
    case RotationParam::kBins24:
    case RotationParam::kBins360:
      return 3 * NumBins(param);
    case RotationParam::kBinDelta24:
      return 4 * NumPoseBins(param);
  }
  return 0;
}
// The largest NumOutputs of a regression parameterisation (the Log
// residual's Jacobian buffers), and of any: per-sample output buffers.
constexpr int kMaxRegressionOutputs = 9;
constexpr int kMaxOutputs = 3 * 360;

// Which per-sample loss a head is trained with.
enum class PoseLoss {
  kGeodesic,  // the geodesic angle (radians) between prediction and truth
  kMse,       // squared Euclidean distance in representation space
};

// A bin + delta head's pose bins: the centres C_k, rotations.
using PoseBinCentres = std::vector<so3::Mat3<double>>;

// A ground-truth rotation in the forms the losses need. Implicitly
// constructible from a rotation matrix, so `GeodesicAxisAngleLoss(pred, R)`
// works; build it once per sample when the loss is evaluated many times.
struct RotationTarget {
  RotationTarget(const so3::Mat3<double>& R)  // NOLINT: implicit on purpose
      : rotation(R),
        quaternion(so3::RotationToQuaternion(R)),
        axis_angle(so3::QuaternionToAxisAngle(quaternion)),
        viewpoint(so3::RotationToViewpoint(R)) {}

  so3::Mat3<double> rotation;
  so3::Vec4<double> quaternion;  // unit, canonical sign (w >= 0)
  so3::Vec3<double> axis_angle;  // Log(R), angle in [0, pi]
  // (azimuth, elevation, theta) of R, radians (so3::RotationToViewpoint):
  // the classification heads' bins.
  so3::ViewAngles<double> viewpoint;
  // Bin + delta heads only (AssignPoseBin): the truth's bin k (its nearest
  // centre C_k) and the residual C_k^T R that the bin's delta regresses;
  // -1 and null otherwise.
  int pose_bin = -1;
  std::shared_ptr<const RotationTarget> bin_residual;
};

// The bin of R: the centre nearest to it in geodesic angle (the largest
// tr(C_k^T R)); the lowest index wins a tie.
int NearestPoseBin(const PoseBinCentres& centres, const so3::Mat3<double>& R);
// Sets target->pose_bin and target->bin_residual for these centres.
void AssignPoseBin(const PoseBinCentres& centres, RotationTarget* target);

// ---------------------------------------------------------------------------
// Geodesic losses (scalar), the paper's formulas.

// Axis-angle prediction w:
//   d_A = arccos((tr(R_gt^T Exp(w)) - 1) / 2),
// with tr(R_gt^T P) = sum_ij R_gt(i, j) P(i, j). The acos argument is clamped
// (so3::SafeAcos); its derivative is unbounded at d_A = 0 and d_A = pi, so
// use the Log residual below where the error can be near zero.
template <typename T>
T GeodesicAxisAngleLoss(const T* pred, const RotationTarget& target) {
  const so3::Mat3<T> predicted =
      so3::Exp(so3::Vec3<T>(pred[0], pred[1], pred[2]));
  T trace(0);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j)
      trace += target.rotation(i, j) * predicted(i, j);
  }
  return so3::SafeAcos((trace - T(1)) / T(2));
}

// Quaternion prediction q (normalised here):
//   d_Q = 2 arccos |<q_gt, q / |q|>|.
// Invariant to the scale and the sign of q.
template <typename T>
T GeodesicQuaternionLoss(const T* pred, const RotationTarget& target) {
  using std::sqrt;
  T dot(0), norm2(0);
  for (int i = 0; i < 4; ++i) {
    dot += target.quaternion(i) * pred[i];
    norm2 += pred[i] * pred[i];
  }
  dot /= sqrt(norm2);
  return T(2) * so3::SafeAcos(dot < T(0) ? T(-dot) : dot);
}

// ---------------------------------------------------------------------------
// Log residuals (3-vectors) r = Log(R_gt^T R_pred), |r| = geodesic angle.
//
// Both go through the relative quaternion q_rel = conj(q_gt) * q_pred
// (R(q_rel) = R_gt^T R_pred) and so3::QuaternionToAxisAngle, which is smooth
// at q_rel = identity: unlike the scalar losses, r has finite derivatives at
// zero error (dr/dw = J_r(w) there for axis-angle predictions). The only
// discontinuity is at angle pi, where Log jumps to the antipodal vector.

// Relative quaternion conj(q_gt) * q for a prediction q of type T.
template <typename T>
so3::Vec4<T> RelativeQuaternion(const so3::Vec4<T>& q,
                                const RotationTarget& target) {
  const so3::Vec4<double>& g = target.quaternion;
  const so3::Vec4<T> g_conj(T(g(0)), T(-g(1)), T(-g(2)), T(-g(3)));
  return so3::QuaternionProduct(g_conj, q);
}

// Axis-angle prediction: r = Log(R_gt^T Exp(w)).
template <typename T>
void LogAxisAngleError(const T* pred, const RotationTarget& target,
                       T* residual) {
  const so3::Vec4<T> q =
      so3::AxisAngleToQuaternion(so3::Vec3<T>(pred[0], pred[1], pred[2]));
  const so3::Vec3<T> r =
      so3::QuaternionToAxisAngle(RelativeQuaternion(q, target));
  for (int i = 0; i < 3; ++i) residual[i] = r(i);
}

// Quaternion prediction: r = Log(R_gt^T R(q)), scale and sign invariant
// (QuaternionToAxisAngle accepts non-unit quaternions).
template <typename T>
void LogQuaternionError(const T* pred, const RotationTarget& target,
                        T* residual) {
  const so3::Vec4<T> q(pred[0], pred[1], pred[2], pred[3]);
  const so3::Vec3<T> r =
      so3::QuaternionToAxisAngle(RelativeQuaternion(q, target));
  for (int i = 0; i < 3; ++i) residual[i] = r(i);
}

// ---------------------------------------------------------------------------
// MSE in representation space (the paper's warm-start loss).

// Axis-angle: e = w - Log(R_gt) (the target's angle is in [0, pi]).
template <typename T>
void MseAxisAngleError(const T* pred, const RotationTarget& target, T* error) {
  for (int i = 0; i < 3; ++i) error[i] = pred[i] - target.axis_angle(i);
}

// Quaternion: e = q - s q_gt with s = sign <q, q_gt> (s = +1 at 0), i.e. the
// ground-truth sign is the one in the prediction's hemisphere, which is the
// minimiser of |q - s q_gt| over s in {+1, -1}. The raw output is used (no
// normalisation). s is piecewise constant, so de/dq = I.
template <typename T>
void MseQuaternionError(const T* pred, const RotationTarget& target, T* error) {
  T dot(0);
  for (int i = 0; i < 4; ++i) dot += target.quaternion(i) * pred[i];
  const double sign = dot < T(0) ? -1.0 : 1.0;
  for (int i = 0; i < 4; ++i) error[i] = pred[i] - sign * target.quaternion(i);
}

// L_MSE = |e|^2: the sum over the 3 components (no 1/2, no 1/n).
template <typename T>
T MseAxisAngleLoss(const T* pred, const RotationTarget& target) {
  T e[3];
  MseAxisAngleError(pred, target, e);
  return e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
}

// L_MSE = min_s |q - s q_gt|^2: the sum over the 4 components.
template <typename T>
T MseQuaternionLoss(const T* pred, const RotationTarget& target) {
  T e[4];
  MseQuaternionError(pred, target, e);
  return e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
}

// ---------------------------------------------------------------------------
// Every parameterisation, double precision.

// The Log residual r = Log(R_gt^T R(output)) (3 entries) and, when
// `jacobian` is not null, dr/doutput (3 x NumOutputs(param), row-major).
// Regression and matrix Fisher parameterisations (the latter's rotation is
// its mode, as kSvd's); not the classifications (their rotation is
// piecewise constant in the scores: it has no useful Jacobian).
// Axis-angle, quaternion and 6D go through forward-mode Jets; SVD chains
// the Jets' dr/dq* with so3::ProcrustesQuaternion's dq*/dM.
void LogResidualAndJacobian(RotationParam param, const double* output,
                            const RotationTarget& target, double* r,
                            double* jacobian);

// Loss + gradient with respect to the raw outputs, for the network backward
// pass. `gradient` (NumOutputs(param) entries) may be null.
//
// The geodesic loss is |r| with r the Log residual, its gradient
// (dr/dpred)^T r / |r|. This is the angle of GeodesicAxisAngleLoss /
// GeodesicQuaternionLoss at full accuracy at small angles, where the arccos
// form loses half of the digits of the value and more of the gradient. At
// exactly zero error the loss is not differentiable (it is a cone); the
// gradient returned there is 0, a valid subgradient.
//
// The MSE loss is |e|^2 (gradient 2 e) with e the difference in
// representation space: pred - Log(R_gt) (axis-angle), pred - s q_gt
// (quaternion, the nearer sign), pred - (first two columns of R_gt) (6D),
// pred - R_gt row-major (SVD: |M - R_gt|_F^2, the squared chordal distance
// when M is a rotation).
double GeodesicAxisAngleLossAndGradient(const double* pred,
                                        const RotationTarget& target,
                                        double* gradient);
double GeodesicQuaternionLossAndGradient(const double* pred,
                                         const RotationTarget& target,
                                         double* gradient);
double MseAxisAngleLossAndGradient(const double* pred,
                                   const RotationTarget& target,
                                   double* gradient);
double MseQuaternionLossAndGradient(const double* pred,
                                    const RotationTarget& target,
                                    double* gradient);

// Matrix Fisher: the negative log-likelihood of the truth under the
// distribution of parameter A = the 9 outputs (row-major),
//   L = log c(A) - tr(A^T R_gt),   dL/dA = U diag(d log c / ds) V^T - R_gt
// (so3::MatrixFisherNegativeLogLikelihood). The geodesic PoseLoss kind of a
// matrix Fisher head is this loss; its MSE kind is the SVD head's
// |A - R_gt|_F^2 (the warm start: it brings A near the truth with unit
// concentration, from which the likelihood sharpens it).
double MatrixFisherLossAndGradient(const double* pred,
                                   const RotationTarget& target,
                                   double* gradient);

// Classification: the softmax cross-entropy of each angle's B scores z_a
// against the bin k_a of the truth's angle, summed over the three angles,
//   L = sum_a (log sum_j exp(z_a,j) - z_a,k_a),   dL/dz_a = softmax(z_a) -
//   1_k_a.
// Both PoseLoss kinds of a classification parameterisation are this loss
// (it is the head's training loss; a "geodesic" of the decoded bins would
// be piecewise constant).
double BinCrossEntropyLossAndGradient(RotationParam param, const double* pred,
                                      const RotationTarget& target,
                                      double* gradient);

// Bin + delta: the cross-entropy of the K scores z against the truth's bin
// k (target.pose_bin, which must be assigned: AssignPoseBin) plus, for the
// geodesic kind, the geodesic angle between Exp(d_k) and the residual
// C_k^T R_gt (the Log residual's norm, as the axis-angle head's), for the
// MSE kind (the warm start) |d_k - Log(C_k^T R_gt)|^2:
//   L = log sum_j exp(z_j) - z_k + l(d_k),
// dL/dz = softmax(z) - 1_k, dL/dd_k = l'(d_k), 0 for the other deltas.
double BinDeltaLossAndGradient(RotationParam param, PoseLoss loss,
                               const double* pred, const RotationTarget& target,
                               double* gradient);

// The bin of each angle (azimuth, elevation, theta) of R, B = NumBins(param)
// (classification only; see RotationParam). An angle on a bin edge goes to
// the bin above it, and 2 pi wraps to bin 0. The second form takes the
// angles themselves (a RotationTarget's viewpoint).
void RotationToBins(RotationParam param, const so3::Mat3<double>& R,
                    int bins[3]);
void ViewpointToBins(RotationParam param, const so3::ViewAngles<double>& view,
                     int bins[3]);

// Dispatches on (param, loss); pred and gradient have NumOutputs(param)
// entries.
double PoseLossAndGradient(RotationParam param, PoseLoss loss,
                           const double* pred, const RotationTarget& target,
                           double* gradient);

// The rotation a head output stands for: Exp(w), R(q / |q|), the
// Gram-Schmidt rotation of (a1, a2), the rotation nearest to M (SVD; the
// matrix Fisher mode), the rotation of the three highest-scoring bins'
// centres, or C_k Exp(d_k) of the highest-scoring pose bin k (the lowest
// index wins a tie). A bin + delta head needs its centres (K of them).
so3::Mat3<double> OutputToRotation(RotationParam param, const double* pred,
                                   const PoseBinCentres* centres = nullptr);

// The output of a parameterisation that stands for R (the MSE target):
// Log(R), q(R) with w >= 0, R's first two columns, R row-major (SVD, matrix
// Fisher), scores
// 1 at R's bins and 0 elsewhere, or (bin + delta, with its centres) score 1
// at R's pose bin k, d_k = Log(C_k^T R) and 0 elsewhere; NumOutputs(param)
// entries.
void RotationToOutput(RotationParam param, const so3::Mat3<double>& R,
                      double* output, const PoseBinCentres* centres = nullptr);

}  // namespace posereg::cost_functions

#endif  // POSEREG_COST_FUNCTIONS_POSE_LOSSES_H_
