#include "cost_functions/pose_losses.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "tests/cost_functions/random_rotations.h"

namespace posereg::cost_functions {
namespace {

using testing::Mat3d;
using testing::RandomAxisAngle;
using testing::RandomQuaternion;
using testing::RandomRotation;
using testing::Vec3d;
using testing::Vec4d;

constexpr double kPi = so3::kPi;

// A prediction at a known geodesic distance from R_gt: R_pred = R_gt Exp(d),
// so d(R_gt, R_pred) = |d| (for |d| <= pi).
struct Case {
  Mat3d R_gt;
  Vec3d offset;  // d
  Vec3d axis_angle_pred;
  Vec4d quaternion_pred;  // random scale and sign
  double six_d_pred[6];   // R_pred's columns 1, 2: random scales and shear
  double svd_pred[9];     // R_pred S, S symmetric positive definite
};

Case MakeCase(std::mt19937* rng, double min_angle, double max_angle) {
  Case c;
  c.R_gt = RandomRotation(rng);
  c.offset = RandomAxisAngle(rng, min_angle, max_angle);
  const Mat3d R_pred = c.R_gt * so3::Exp(c.offset);
  c.axis_angle_pred = so3::Log(R_pred);
  std::uniform_real_distribution<double> scale(0.3, 3.0);
  const double sign = ((*rng)() & 1) ? 1.0 : -1.0;
  c.quaternion_pred = sign * scale(*rng) * so3::RotationToQuaternion(R_pred);
  // Gram-Schmidt of (s1 c1, s2 c2 + h c1) and the nearest rotation to R S
  // are R_pred (tests/so3 checks both maps).
  std::uniform_real_distribution<double> shear(-1.0, 1.0);
  const Vec3d a1 = scale(*rng) * R_pred.col(0);
  const Vec3d a2 = scale(*rng) * R_pred.col(1) + shear(*rng) * R_pred.col(0);
  for (int i = 0; i < 3; ++i) {
    c.six_d_pred[i] = a1(i);
    c.six_d_pred[3 + i] = a2(i);
  }
  Mat3d A;
  for (int k = 0; k < 9; ++k) A(k) = 0.3 * shear(*rng);
  const Mat3d M =
      R_pred * (scale(*rng) * Mat3d::Identity() + A * A.transpose());
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) c.svd_pred[3 * i + j] = M(i, j);
  }
  return c;
}

const double* Prediction(const Case& c, RotationParam param) {
  switch (param) {
    case RotationParam::kAxisAngle:
      return c.axis_angle_pred.data();
    case RotationParam::kQuaternion:
      return c.quaternion_pred.data();
    case RotationParam::kSixD:
      return c.six_d_pred;
    case RotationParam::kSvd:
      return c.svd_pred;
    case RotationParam::kBins24:
    case RotationParam::kBins360:
      break;  // ClassificationTest below
    case RotationParam::kMatrixFisher:
      break;  // MatrixFisherTest below
    case RotationParam::kBinDelta24:
      break;  // pose_bins_test.cc
  }
  return nullptr;
}

// The losses written out independently of pose_losses.cc: the templated
// paper formulas for axis-angle and quaternion; for 6D and SVD the known
// offset angle (geodesic) and the squared differences to R's first two
// columns or to R itself (MSE).
double ExpectedLoss(const Case& c, RotationParam param, PoseLoss loss,
                    const RotationTarget& target) {
  const double* pred = Prediction(c, param);
  switch (param) {
    case RotationParam::kAxisAngle:
      return loss == PoseLoss::kGeodesic ? GeodesicAxisAngleLoss(pred, target)
                                         : MseAxisAngleLoss(pred, target);
    case RotationParam::kQuaternion:
      return loss == PoseLoss::kGeodesic ? GeodesicQuaternionLoss(pred, target)
                                         : MseQuaternionLoss(pred, target);
    case RotationParam::kSixD:
    case RotationParam::kSvd:
    case RotationParam::kBins24:  // not reached: ClassificationTest below
    case RotationParam::kBins360:
    case RotationParam::kMatrixFisher:  // MatrixFisherTest below
    case RotationParam::kBinDelta24:    // pose_bins_test.cc
      break;
  }
  if (loss == PoseLoss::kGeodesic) return c.offset.norm();
  double sum = 0;
  for (int i = 0; i < 3; ++i) {
    if (param == RotationParam::kSixD) {
      sum += std::pow(pred[i] - c.R_gt(i, 0), 2) +
             std::pow(pred[3 + i] - c.R_gt(i, 1), 2);
    } else {
      for (int j = 0; j < 3; ++j)
        sum += std::pow(pred[3 * i + j] - c.R_gt(i, j), 2);
    }
  }
  return sum;
}

// Central differences of f at x (n entries), step h.
std::vector<double> CentralDifferences(
    const std::function<double(const double*)>& f, const double* x, int n,
    double h = 1e-6) {
  std::vector<double> grad(n);
  std::vector<double> xp(x, x + n), xm(x, x + n);
  for (int i = 0; i < n; ++i) {
    xp[i] = x[i] + h;
    xm[i] = x[i] - h;
    grad[i] = (f(xp.data()) - f(xm.data())) / (2 * h);
    xp[i] = xm[i] = x[i];
  }
  return grad;
}

TEST(GeodesicLossTest, AxisAngleEqualsKnownAngleAndSo3Distances) {
  std::mt19937 rng(1);
  for (int trial = 0; trial < 200; ++trial) {
    const Case c = MakeCase(&rng, 0.05, kPi - 0.05);
    const double expected = c.offset.norm();
    const double loss = GeodesicAxisAngleLoss(c.axis_angle_pred.data(), c.R_gt);
    const Mat3d R_pred = so3::Exp(c.axis_angle_pred);
    EXPECT_NEAR(loss, expected, 1e-9);
    EXPECT_NEAR(loss, so3::GeodesicDistanceTrace(c.R_gt, R_pred), 1e-12);
    EXPECT_NEAR(loss, so3::GeodesicDistance(c.R_gt, R_pred), 1e-9);
    // Independent of src/so3: Eigen's angle-axis of R_gt^T R_pred.
    EXPECT_NEAR(loss,
                Eigen::AngleAxisd(Mat3d(c.R_gt.transpose() * R_pred)).angle(),
                1e-9);
    // The same rotation written with angle |w| - 2 pi (outside the ball):
    // the loss depends on the rotation only.
    const Vec3d w = c.axis_angle_pred;
    const Vec3d wrapped = w * (1.0 - 2.0 * kPi / w.norm());
    EXPECT_NEAR(GeodesicAxisAngleLoss(wrapped.data(), c.R_gt), expected, 1e-9);
  }
}

TEST(GeodesicLossTest, QuaternionEqualsKnownAngleAndIsScaleSignInvariant) {
  std::mt19937 rng(2);
  for (int trial = 0; trial < 200; ++trial) {
    const Case c = MakeCase(&rng, 0.05, kPi - 0.05);
    const RotationTarget target(c.R_gt);
    const double loss =
        GeodesicQuaternionLoss(c.quaternion_pred.data(), target);
    EXPECT_NEAR(loss, c.offset.norm(), 1e-9);
    EXPECT_NEAR(
        loss,
        so3::GeodesicDistanceQuaternion(target.quaternion, c.quaternion_pred),
        1e-12);
    const Vec4d flipped = -2.5 * c.quaternion_pred;
    EXPECT_NEAR(GeodesicQuaternionLoss(flipped.data(), target), loss, 1e-12);
  }
}

TEST(LogErrorTest, ExpOfResidualIsRelativeRotation) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 200; ++trial) {
    const Case c = MakeCase(&rng, 0.0, kPi - 1e-3);
    const RotationTarget target(c.R_gt);
    Vec3d r_axis_angle, r_quaternion;
    LogAxisAngleError(c.axis_angle_pred.data(), target, r_axis_angle.data());
    LogQuaternionError(c.quaternion_pred.data(), target, r_quaternion.data());
    // R_gt^T R_pred = Exp(offset), and Log returns the offset itself since
    // its angle is below pi.
    EXPECT_LT((r_axis_angle - c.offset).norm(), 1e-9);
    EXPECT_LT((r_quaternion - c.offset).norm(), 1e-9);
    const Mat3d relative = c.R_gt.transpose() * so3::Exp(c.axis_angle_pred);
    EXPECT_LT((so3::Exp(r_axis_angle) - relative).norm(), 1e-12);
    EXPECT_LT((so3::Log(relative) - r_axis_angle).norm(), 1e-9);
  }
}

TEST(LogErrorTest, ZeroAtTheTarget) {
  std::mt19937 rng(4);
  for (int trial = 0; trial < 50; ++trial) {
    const Mat3d R = RandomRotation(&rng);
    const RotationTarget target(R);
    Vec3d r;
    LogAxisAngleError(target.axis_angle.data(), target, r.data());
    EXPECT_LT(r.norm(), 1e-14);
    const Vec4d q = -0.7 * target.quaternion;
    LogQuaternionError(q.data(), target, r.data());
    EXPECT_LT(r.norm(), 1e-14);
  }
}

TEST(MseLossTest, AxisAngleIsSquaredDistanceToLogOfTarget) {
  std::mt19937 rng(5);
  for (int trial = 0; trial < 100; ++trial) {
    const Mat3d R = RandomRotation(&rng);
    const Vec3d w = RandomAxisAngle(&rng, 0.0, 4.0);
    const Vec3d w_gt =
        Eigen::AngleAxisd(R).angle() * Eigen::AngleAxisd(R).axis();
    EXPECT_NEAR(MseAxisAngleLoss(w.data(), R), (w - w_gt).squaredNorm(), 1e-9);
  }
}

TEST(MseLossTest, QuaternionUsesTheNearerSignOfTheTarget) {
  std::mt19937 rng(6);
  int negative_hemisphere = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const Mat3d R = RandomRotation(&rng);
    const RotationTarget target(R);
    const Vec4d q = 1.3 * RandomQuaternion(&rng);
    const double plus = (q - target.quaternion).squaredNorm();
    const double minus = (q + target.quaternion).squaredNorm();
    if (minus < plus) ++negative_hemisphere;
    EXPECT_NEAR(MseQuaternionLoss(q.data(), target), std::min(plus, minus),
                1e-12);
    // The loss depends on the rotation, not on the sign it was stored with.
    const Vec4d q_gt_other_sign = -target.quaternion;
    EXPECT_NEAR(MseQuaternionLoss(q.data(), target),
                std::min((q - q_gt_other_sign).squaredNorm(),
                         (q + q_gt_other_sign).squaredNorm()),
                1e-12);
  }
  // Both branches of the sign choice were exercised.
  EXPECT_GT(negative_hemisphere, 50);
  EXPECT_LT(negative_hemisphere, 150);
}

// Loss + gradient functions against the templated losses (value) and central
// finite differences (gradient), for every (param, loss).
struct LossCase {
  RotationParam param;
  PoseLoss loss;
};

class LossAndGradientTest : public ::testing::TestWithParam<LossCase> {};

TEST_P(LossAndGradientTest, MatchesValueAndCentralDifferences) {
  const auto [param, loss_kind] = GetParam();
  std::mt19937 rng(7 + static_cast<int>(param) * 2 +
                   static_cast<int>(loss_kind));
  const int n = NumOutputs(param);
  for (int trial = 0; trial < 100; ++trial) {
    // Geodesic errors away from 0 and pi (where the angle is not smooth);
    // quaternion predictions away from the MSE sign switch <q, q_gt> = 0.
    const Case c = MakeCase(&rng, 0.05, kPi - 0.05);
    const RotationTarget target(c.R_gt);
    const double* pred = Prediction(c, param);
    if (param == RotationParam::kQuaternion && loss_kind == PoseLoss::kMse &&
        std::abs(c.quaternion_pred.normalized().dot(target.quaternion)) <
            0.05) {
      continue;
    }
    double gradient[kMaxOutputs];
    const double value =
        PoseLossAndGradient(param, loss_kind, pred, target, gradient);
    const double expected_value = ExpectedLoss(c, param, loss_kind, target);
    EXPECT_NEAR(value, expected_value, 1e-9);
    const auto f = [&](const double* x) {
      return PoseLossAndGradient(param, loss_kind, x, target, nullptr);
    };
    const std::vector<double> numeric = CentralDifferences(f, pred, n);
    for (int i = 0; i < n; ++i) {
      EXPECT_NEAR(gradient[i], numeric[i], 1e-7)
          << "component " << i << " trial " << trial;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(
    AllLosses, LossAndGradientTest,
    ::testing::Values(LossCase{RotationParam::kAxisAngle, PoseLoss::kGeodesic},
                      LossCase{RotationParam::kAxisAngle, PoseLoss::kMse},
                      LossCase{RotationParam::kQuaternion, PoseLoss::kGeodesic},
                      LossCase{RotationParam::kQuaternion, PoseLoss::kMse},
                      LossCase{RotationParam::kSixD, PoseLoss::kGeodesic},
                      LossCase{RotationParam::kSixD, PoseLoss::kMse},
                      LossCase{RotationParam::kSvd, PoseLoss::kGeodesic},
                      LossCase{RotationParam::kSvd, PoseLoss::kMse}),
    [](const ::testing::TestParamInfo<LossCase>& info) {
      return std::string(RotationParamName(info.param.param)) +
             (info.param.loss == PoseLoss::kGeodesic ? "_geodesic" : "_mse");
    });

// The Log residual's Jacobian (used by LM and the robust losses) against
// central differences, for every parameterisation.
TEST(LogResidualTest, JacobianMatchesCentralDifferences) {
  std::mt19937 rng(21);
  for (RotationParam param : kRotationParams) {
    const int n = NumOutputs(param);
    for (int trial = 0; trial < 50; ++trial) {
      const Case c = MakeCase(&rng, 0.05, kPi - 0.05);
      const RotationTarget target(c.R_gt);
      const double* pred = Prediction(c, param);
      double r[3], jacobian[3 * kMaxOutputs];
      LogResidualAndJacobian(param, pred, target, r, jacobian);
      EXPECT_NEAR(Vec3d(r[0], r[1], r[2]).norm(), c.offset.norm(), 1e-9);
      for (int k = 0; k < 3; ++k) {
        const auto f = [&](const double* x) {
          double rx[3];
          LogResidualAndJacobian(param, x, target, rx, nullptr);
          return rx[k];
        };
        const std::vector<double> numeric = CentralDifferences(f, pred, n);
        for (int i = 0; i < n; ++i) {
          EXPECT_NEAR(jacobian[k * n + i], numeric[i], 1e-7)
              << RotationParamName(param) << " residual " << k << " output "
              << i << " trial " << trial;
        }
      }
    }
  }
}

// Every parameterisation's output means a rotation, whatever the raw
// numbers: R^T R = I and det R = 1.
TEST(OutputToRotationTest, EveryRawOutputGivesARotation) {
  std::mt19937 rng(22);
  std::normal_distribution<double> normal(0, 1);
  for (RotationParam param : kRotationParams) {
    for (int trial = 0; trial < 200; ++trial) {
      double raw[kMaxOutputs];
      const double scale = std::pow(10.0, normal(rng));
      for (double& x : raw) x = scale * normal(rng);
      EXPECT_TRUE(so3::IsRotation(OutputToRotation(param, raw), 1e-6))
          << RotationParamName(param) << " trial " << trial;
    }
    // RotationToOutput is a right inverse: R -> output -> R.
    for (int trial = 0; trial < 50; ++trial) {
      const Mat3d R = RandomRotation(&rng);
      double out[kMaxOutputs];
      RotationToOutput(param, R, out);
      EXPECT_LT((OutputToRotation(param, out) - R).cwiseAbs().maxCoeff(), 1e-12)
          << RotationParamName(param);
    }
  }
}

TEST(GeodesicGradientTest, QuaternionGradientIsOrthogonalToThePrediction) {
  // d_Q is scale invariant, so its gradient has no radial component.
  std::mt19937 rng(11);
  for (int trial = 0; trial < 50; ++trial) {
    const Case c = MakeCase(&rng, 0.05, kPi - 0.05);
    Vec4d gradient;
    GeodesicQuaternionLossAndGradient(c.quaternion_pred.data(), c.R_gt,
                                      gradient.data());
    EXPECT_NEAR(gradient.dot(c.quaternion_pred), 0.0, 1e-12);
    // |d angle / d q| = 2 / |q| for the unit-speed angle on S^3 scaled by |q|.
    EXPECT_NEAR(gradient.norm(), 2.0 / c.quaternion_pred.norm(), 1e-9);
  }
}

TEST(GeodesicGradientTest, AccurateAtSmallAnglesAndZeroAtZeroError) {
  std::mt19937 rng(12);
  for (int trial = 0; trial < 50; ++trial) {
    const Case c = MakeCase(&rng, 1e-7, 2e-7);
    const double expected = c.offset.norm();
    Vec3d g3;
    Vec4d g4;
    EXPECT_NEAR(GeodesicAxisAngleLossAndGradient(c.axis_angle_pred.data(),
                                                 c.R_gt, g3.data()),
                expected, 1e-6 * expected);
    EXPECT_NEAR(GeodesicQuaternionLossAndGradient(c.quaternion_pred.data(),
                                                  c.R_gt, g4.data()),
                expected, 1e-6 * expected);
    EXPECT_TRUE(g3.allFinite());
    EXPECT_TRUE(g4.allFinite());
    // Moving the prediction back along the gradient reduces the error to
    // first order: the gradient points away from the target.
    const Vec3d back = c.axis_angle_pred - 0.5 * expected * g3;
    EXPECT_LT(GeodesicAxisAngleLossAndGradient(back.data(), c.R_gt, nullptr),
              0.9 * expected);

    // At the target up to rounding the gradient stays finite.
    const RotationTarget target(c.R_gt);
    EXPECT_LT(GeodesicAxisAngleLossAndGradient(target.axis_angle.data(), target,
                                               g3.data()),
              1e-14);
    EXPECT_TRUE(g3.allFinite());
  }
  // Exactly zero error (identity target, exact outputs): the subgradient 0.
  const RotationTarget identity(Mat3d::Identity());
  const Vec3d zero3 = Vec3d::Zero();
  const Vec4d unit(2.0, 0.0, 0.0, 0.0);
  Vec3d g3 = Vec3d::Constant(1.0);
  Vec4d g4 = Vec4d::Constant(1.0);
  EXPECT_EQ(GeodesicAxisAngleLossAndGradient(zero3.data(), identity, g3.data()),
            0.0);
  EXPECT_EQ(GeodesicQuaternionLossAndGradient(unit.data(), identity, g4.data()),
            0.0);
  EXPECT_EQ(g3.norm(), 0.0);
  EXPECT_EQ(g4.norm(), 0.0);
}

TEST(OutputToRotationTest, MatchesExpAndNormalisedQuaternion) {
  std::mt19937 rng(13);
  const Vec3d w = RandomAxisAngle(&rng, 0.1, 3.0);
  EXPECT_LT(
      (OutputToRotation(RotationParam::kAxisAngle, w.data()) - so3::Exp(w))
          .norm(),
      1e-15);
  const Vec4d q = RandomQuaternion(&rng);
  const Vec4d q_scaled = -3.0 * q;
  EXPECT_LT((OutputToRotation(RotationParam::kQuaternion, q_scaled.data()) -
             Eigen::Quaterniond(q(0), q(1), q(2), q(3)).toRotationMatrix())
                .norm(),
            1e-14);
}

}  // namespace
}  // namespace posereg::cost_functions

namespace posereg::cost_functions {
namespace {

// The rotation of three bin indices' centres, (k + 1/2) 2 pi / B each.
Mat3d BinCentreRotation(int bins, int azimuth, int elevation, int theta) {
  const double w = 2 * so3::kPi / bins;
  return so3::ViewpointToRotation((azimuth + 0.5) * w, (elevation + 0.5) * w,
                                  (theta + 0.5) * w);
}

// Elevation bins whose centre is a valid elevation, in [-pi/2, pi/2] after
// wrapping: the others stand for the same rotations as valid ones.
std::vector<int> ValidElevationBins(int bins) {
  std::vector<int> valid;
  for (int k = 0; k < bins; ++k) {
    const double centre = (k + 0.5) * 2 * so3::kPi / bins;
    if (centre < so3::kPi / 2 || centre > 1.5 * so3::kPi) valid.push_back(k);
  }
  return valid;
}

// Decoding is exact on bin centres: the scores of a centre rotation
// (RotationToOutput) decode to the same rotation, and RotationToBins gives
// back its bins.
TEST(ClassificationTest, DecodingIsExactOnBinCentres) {
  std::mt19937 rng(5);
  for (RotationParam param : kClassificationParams) {
    SCOPED_TRACE(RotationParamName(param));
    const int b = NumBins(param);
    const std::vector<int> elevations = ValidElevationBins(b);
    std::uniform_int_distribution<int> any(0, b - 1);
    std::uniform_int_distribution<int> valid(0, elevations.size() - 1);
    for (int trial = 0; trial < 200; ++trial) {
      const int az = any(rng), el = elevations[valid(rng)], th = any(rng);
      const Mat3d R = BinCentreRotation(b, az, el, th);
      int bins[3];
      RotationToBins(param, R, bins);
      EXPECT_EQ(bins[0], az);
      EXPECT_EQ(bins[1], el);
      EXPECT_EQ(bins[2], th);
      std::vector<double> scores(NumOutputs(param));
      RotationToOutput(param, R, scores.data());
      EXPECT_LT((OutputToRotation(param, scores.data()) - R).norm(), 1e-12);
    }
  }
}

// Bin assignment is stable: every angle within 0.49 of a bin width of a
// centre falls in that bin, at both ends of the circle too (azimuth just
// below 2 pi is the last bin, theta just below 0 wraps to the last bin).
TEST(ClassificationTest, BinAssignmentIsStableInsideEachBin) {
  for (RotationParam param : kClassificationParams) {
    SCOPED_TRACE(RotationParamName(param));
    const int b = NumBins(param);
    const double w = 2 * so3::kPi / b;
    for (int k = 0; k < b; ++k) {
      for (double offset : {-0.49, -0.25, 0.0, 0.25, 0.49}) {
        const double angle = (k + 0.5 + offset) * w;
        int bins[3];
        // Elevation held at a mid value; azimuth and theta sweep the circle
        // (theta as the equivalent angle in (-pi, pi]).
        RotationToBins(
            param,
            so3::ViewpointToRotation(
                angle, 0.3, angle > so3::kPi ? angle - 2 * so3::kPi : angle),
            bins);
        EXPECT_EQ(bins[0], k) << "azimuth " << angle;
        EXPECT_EQ(bins[2], k) << "theta " << angle;
      }
    }
    int bins[3];
    RotationToBins(param, so3::ViewpointToRotation(-1e-9, 0.3, -1e-9), bins);
    EXPECT_EQ(bins[0], b - 1);
    EXPECT_EQ(bins[2], b - 1);
  }
}

// The cross-entropy equals sum_a -log softmax(z_a)[k_a] computed directly,
// and its gradient matches central differences, for scores from mild to
// large (the log-sum-exp shift must keep it finite).
TEST(ClassificationTest, CrossEntropyAndGradientMatchCentralDifferences) {
  std::mt19937 rng(9);
  for (RotationParam param : kClassificationParams) {
    SCOPED_TRACE(RotationParamName(param));
    const int b = NumBins(param), n = NumOutputs(param);
    for (double spread : {0.5, 5.0, 300.0}) {
      std::normal_distribution<double> normal(0, spread);
      const Mat3d R = RandomRotation(&rng);
      std::vector<double> z(n), gradient(n);
      for (double& v : z) v = normal(rng);
      const double loss = PoseLossAndGradient(param, PoseLoss::kGeodesic,
                                              z.data(), R, gradient.data());
      int truth[3];
      RotationToBins(param, R, truth);
      long double expected = 0;
      for (int a = 0; a < 3; ++a) {
        long double sum = 0;
        for (int j = 0; j < b; ++j) {
          sum += std::exp(static_cast<long double>(z[a * b + j]) -
                          z[a * b + truth[a]]);
        }
        expected += std::log(sum);
      }
      EXPECT_NEAR(loss, static_cast<double>(expected),
                  1e-9 * std::max(1.0, loss));
      EXPECT_EQ(
          PoseLossAndGradient(param, PoseLoss::kMse, z.data(), R, nullptr),
          loss);
      if (spread > 100) continue;  // differences of a saturated softmax
      const double h = 1e-6;
      for (int j = 0; j < n; j += std::max(1, n / 40)) {
        std::vector<double> plus = z, minus = z;
        plus[j] += h;
        minus[j] -= h;
        const double numeric = (PoseLossAndGradient(param, PoseLoss::kGeodesic,
                                                    plus.data(), R, nullptr) -
                                PoseLossAndGradient(param, PoseLoss::kGeodesic,
                                                    minus.data(), R, nullptr)) /
                               (2 * h);
        EXPECT_NEAR(gradient[j], numeric, 1e-7) << "score " << j;
      }
    }
  }
}

// Any scores decode to a rotation (R^T R = I, det 1), ties to the lowest bin.
TEST(ClassificationTest, EveryScoreVectorGivesARotationAndTiesGoLow) {
  std::mt19937 rng(13);
  std::normal_distribution<double> normal(0, 3);
  for (RotationParam param : kClassificationParams) {
    SCOPED_TRACE(RotationParamName(param));
    std::vector<double> z(NumOutputs(param));
    for (int trial = 0; trial < 50; ++trial) {
      for (double& v : z) v = normal(rng);
      const Mat3d R = OutputToRotation(param, z.data());
      EXPECT_LT((R.transpose() * R - Mat3d::Identity()).norm(), 1e-12);
      EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
    }
    std::fill(z.begin(), z.end(), 0.0);
    EXPECT_LT((OutputToRotation(param, z.data()) -
               BinCentreRotation(NumBins(param), 0, 0, 0))
                  .norm(),
              1e-12);
  }
}

// Matrix Fisher heads: the loss is a negative log-likelihood, so two
// truths under one A differ by tr(A^T (R2 - R1)) whatever log c is (log c
// itself is checked against an integration over SO(3) in
// tests/so3/matrix_fisher_test.cc); A = 0 (uniform) scores 0; the MSE kind
// is the SVD head's; decoding is the mode, the rotation nearest to A.
TEST(MatrixFisherTest, LossIsTheNegativeLogLikelihood) {
  std::mt19937 rng(21);
  std::normal_distribution<double> normal;
  const RotationParam param = RotationParam::kMatrixFisher;
  EXPECT_EQ(NumOutputs(param), 9);
  EXPECT_TRUE(IsProbabilistic(param) && HasOwnTrainingLoss(param));
  for (int trial = 0; trial < 20; ++trial) {
    double a[9];
    for (double& v : a) v = 4 * normal(rng);
    const Mat3d A =
        Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(a);
    const Mat3d R1 = RandomRotation(&rng), R2 = RandomRotation(&rng);
    const double l1 =
        PoseLossAndGradient(param, PoseLoss::kGeodesic, a, R1, nullptr);
    const double l2 =
        PoseLossAndGradient(param, PoseLoss::kGeodesic, a, R2, nullptr);
    EXPECT_NEAR(l1 - l2, A.cwiseProduct(R2 - R1).sum(), 1e-10);
    double mse = 0;
    for (int k = 0; k < 9; ++k) mse += std::pow(a[k] - R1(k / 3, k % 3), 2);
    EXPECT_NEAR(PoseLossAndGradient(param, PoseLoss::kMse, a, R1, nullptr), mse,
                1e-12);
    const Mat3d mode = OutputToRotation(param, a);
    EXPECT_LT((mode - OutputToRotation(RotationParam::kSvd, a)).norm(), 1e-12);
    EXPECT_LT((mode.transpose() * mode - Mat3d::Identity()).norm(), 1e-9);
    EXPECT_NEAR(mode.determinant(), 1.0, 1e-9);
    // The mode is the most likely rotation.
    EXPECT_LE(PoseLossAndGradient(param, PoseLoss::kGeodesic, a,
                                  RotationTarget(mode), nullptr),
              std::min(l1, l2));
  }
  const double zero[9] = {};
  // log c(0) = 0 up to the quadrature's rounding.
  EXPECT_NEAR(PoseLossAndGradient(param, PoseLoss::kGeodesic, zero,
                                  RotationTarget(Mat3d::Identity()), nullptr),
              0.0, 1e-15);
}

TEST(MatrixFisherTest, GradientMatchesCentralDifferences) {
  std::mt19937 rng(22);
  std::normal_distribution<double> normal;
  const RotationParam param = RotationParam::kMatrixFisher;
  for (double scale : {1e-4, 0.5, 5.0, 60.0}) {
    SCOPED_TRACE(scale);
    for (PoseLoss loss : {PoseLoss::kGeodesic, PoseLoss::kMse}) {
      double a[9], gradient[9];
      for (double& v : a) v = scale * normal(rng);
      const RotationTarget R(RandomRotation(&rng));
      PoseLossAndGradient(param, loss, a, R, gradient);
      const std::vector<double> numeric = CentralDifferences(
          [&](const double* x) {
            return PoseLossAndGradient(param, loss, x, R, nullptr);
          },
          a, 9, 1e-6 * (1 + scale));
      for (int k = 0; k < 9; ++k)
        EXPECT_NEAR(gradient[k], numeric[k], 1e-6 * (1 + std::abs(numeric[k])))
            << k;
    }
  }
}

}  // namespace
}  // namespace posereg::cost_functions
