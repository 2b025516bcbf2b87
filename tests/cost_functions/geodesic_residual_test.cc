#include "cost_functions/geodesic_residual.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>

#include "ceres/gradient_checker.h"
#include "cost_functions/axis_angle_manifold.h"
#include "cost_functions/mse_residual.h"
#include "src/so3/distance.h"
#include "tests/cost_functions/random_rotations.h"

namespace posereg::cost_functions {
namespace {

using testing::Mat3d;
using testing::RandomAxisAngle;
using testing::RandomRotation;
using testing::Vec3d;
using testing::Vec4d;

constexpr double kPi = so3::kPi;
// ceres::GradientChecker compares every Jacobian entry, in relative terms,
// with a Ridders extrapolation of central differences whose first step is
// 2^5 * ridders_relative_initial_step_size * |x_j|. With Ceres's default
// 1e-2 that first step is a third of |x_j|, wide enough to cross the kinks of
// |<q_gt, q>| and of the arccos clamp for quaternion blocks; we start from
// 1e-4 (as ceres/manifold_test_utils.h does), which leaves the default
// extrapolation accurate to about 1e-10 here.
constexpr double kRiddersInitialStep = 1e-4;
constexpr double kGradientPrecision = 1e-7;

// Runs ceres::GradientChecker on a one-block cost function at `parameters`.
//
// ProbeResults is not used: its Eigen members are allocated inside libceres
// (built without -march=native, 16-byte Eigen alignment) and would be freed
// here, where POSEREG_NATIVE makes Eigen expect its own 64-byte aligned
// blocks (a crash in free()). With results = nullptr the checker keeps them
// internal; on failure the message shows the Jacobian from Evaluate.
::testing::AssertionResult JacobianMatchesNumeric(
    const ceres::CostFunction& cost, double* parameters) {
  ceres::NumericDiffOptions numeric_options;
  numeric_options.ridders_relative_initial_step_size = kRiddersInitialStep;
  const std::vector<const ceres::Manifold*>* no_manifolds = nullptr;
  ceres::GradientChecker checker(&cost, no_manifolds, numeric_options);
  double* blocks[] = {parameters};
  if (checker.Probe(blocks, kGradientPrecision, nullptr)) {
    return ::testing::AssertionSuccess();
  }
  const int rows = cost.num_residuals();
  const int cols = cost.parameter_block_sizes()[0];
  std::vector<double> residuals(rows), jacobian(rows * cols);
  double* jacobians[] = {jacobian.data()};
  cost.Evaluate(blocks, residuals.data(), jacobians);
  ::testing::AssertionResult failure = ::testing::AssertionFailure();
  failure << "GradientChecker rejected the Jacobian (row-major):";
  for (double v : jacobian) failure << " " << v;
  // Central differences for comparison.
  failure << "\ncentral differences (h = 1e-6), column-major:";
  std::vector<double> plus(rows), minus(rows);
  for (int j = 0; j < cols; ++j) {
    const double x = parameters[j];
    parameters[j] = x + 1e-6;
    cost.Evaluate(blocks, plus.data(), nullptr);
    parameters[j] = x - 1e-6;
    cost.Evaluate(blocks, minus.data(), nullptr);
    parameters[j] = x;
    for (int i = 0; i < rows; ++i) {
      failure << " " << (plus[i] - minus[i]) / 2e-6;
    }
  }
  return failure;
}

// A wrapper that corrupts one Jacobian entry by a relative 1e-4: the checker
// must reject it (shows the gradient checks below can fail).
class CorruptedJacobian : public ceres::CostFunction {
 public:
  explicit CorruptedJacobian(ceres::CostFunction* inner) : inner_(inner) {
    set_num_residuals(inner->num_residuals());
    *mutable_parameter_block_sizes() = inner->parameter_block_sizes();
  }
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    if (!inner_->Evaluate(parameters, residuals, jacobians)) return false;
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      jacobians[0][1] *= 1.0 + 1e-4;
    }
    return true;
  }

 private:
  std::unique_ptr<ceres::CostFunction> inner_;
};

// Random ground truth and a prediction at a geodesic distance in
// [min_angle, max_angle] from it.
struct Sample {
  Mat3d R_gt;
  Vec3d w;  // axis-angle prediction
  Vec4d q;  // quaternion prediction, random scale and sign
  double angle;
};

Sample MakeSample(std::mt19937* rng, double min_angle, double max_angle) {
  Sample s;
  s.R_gt = RandomRotation(rng);
  const Vec3d offset = RandomAxisAngle(rng, min_angle, max_angle);
  s.angle = offset.norm();
  const Mat3d R_pred = s.R_gt * so3::Exp(offset);
  s.w = so3::Log(R_pred);
  std::uniform_real_distribution<double> scale(0.5, 2.0);
  s.q = (((*rng)() & 1) ? 1.0 : -1.0) * scale(*rng) *
        so3::RotationToQuaternion(R_pred);
  return s;
}

TEST(GeodesicResidualTest, ScalarResidualsEqualSo3Distances) {
  std::mt19937 rng(21);
  for (int trial = 0; trial < 100; ++trial) {
    Sample s = MakeSample(&rng, 0.05, kPi - 0.05);
    const Mat3d R_pred = so3::Exp(s.w);
    std::unique_ptr<ceres::CostFunction> axis_angle(
        GeodesicAxisAngleResidual::Create(s.R_gt));
    std::unique_ptr<ceres::CostFunction> quaternion(
        GeodesicQuaternionResidual::Create(s.R_gt));
    double r;
    double* w_block[] = {s.w.data()};
    double* q_block[] = {s.q.data()};
    ASSERT_TRUE(axis_angle->Evaluate(w_block, &r, nullptr));
    EXPECT_NEAR(r, so3::GeodesicDistanceTrace(s.R_gt, R_pred), 1e-12);
    EXPECT_NEAR(r, s.angle, 1e-9);
    ASSERT_TRUE(quaternion->Evaluate(q_block, &r, nullptr));
    EXPECT_NEAR(r, so3::GeodesicDistance(s.R_gt, R_pred), 1e-9);
    EXPECT_NEAR(r, s.angle, 1e-9);
  }
}

TEST(GeodesicResidualTest, LogResidualsHaveTheGeodesicNorm) {
  std::mt19937 rng(22);
  for (int trial = 0; trial < 100; ++trial) {
    Sample s = MakeSample(&rng, 0.0, kPi - 1e-3);
    const Mat3d relative = s.R_gt.transpose() * so3::Exp(s.w);
    std::unique_ptr<ceres::CostFunction> axis_angle(
        LogAxisAngleResidual::Create(s.R_gt));
    std::unique_ptr<ceres::CostFunction> quaternion(
        LogQuaternionResidual::Create(s.R_gt));
    Vec3d r;
    double* w_block[] = {s.w.data()};
    double* q_block[] = {s.q.data()};
    ASSERT_TRUE(axis_angle->Evaluate(w_block, r.data(), nullptr));
    EXPECT_NEAR(r.norm(), so3::GeodesicDistance(s.R_gt, so3::Exp(s.w)), 1e-9);
    EXPECT_LT((r - so3::Log(relative)).norm(), 1e-9);
    ASSERT_TRUE(quaternion->Evaluate(q_block, r.data(), nullptr));
    EXPECT_NEAR(r.norm(), s.angle, 1e-9);
    EXPECT_LT((r - so3::Log(relative)).norm(), 1e-9);
  }
}

// Every residual's autodiff Jacobian against Ceres's numeric one, at random
// points away from the singularities (zero error for the arccos forms, pi
// for all, the hemisphere switch <q, q_gt> = 0 for the quaternion MSE).
TEST(GeodesicResidualTest, GradientCheckerAcceptsEveryResidual) {
  std::mt19937 rng(23);
  for (int trial = 0; trial < 50; ++trial) {
    Sample s = MakeSample(&rng, 0.1, kPi - 0.1);
    std::unique_ptr<ceres::CostFunction> costs_3[] = {
        std::unique_ptr<ceres::CostFunction>(
            GeodesicAxisAngleResidual::Create(s.R_gt)),
        std::unique_ptr<ceres::CostFunction>(
            LogAxisAngleResidual::Create(s.R_gt)),
        std::unique_ptr<ceres::CostFunction>(
            MseAxisAngleResidual::Create(s.R_gt))};
    for (const auto& cost : costs_3) {
      EXPECT_TRUE(JacobianMatchesNumeric(*cost, s.w.data()));
    }
    std::unique_ptr<ceres::CostFunction> costs_4[] = {
        std::unique_ptr<ceres::CostFunction>(
            GeodesicQuaternionResidual::Create(s.R_gt)),
        std::unique_ptr<ceres::CostFunction>(
            LogQuaternionResidual::Create(s.R_gt)),
        std::unique_ptr<ceres::CostFunction>(
            MseQuaternionResidual::Create(s.R_gt))};
    for (const auto& cost : costs_4) {
      EXPECT_TRUE(JacobianMatchesNumeric(*cost, s.q.data()));
    }
  }
}

TEST(GeodesicResidualTest, GradientCheckerRejectsACorruptedJacobian) {
  std::mt19937 rng(24);
  Sample s = MakeSample(&rng, 0.5, 2.0);
  CorruptedJacobian axis_angle(LogAxisAngleResidual::Create(s.R_gt));
  EXPECT_FALSE(JacobianMatchesNumeric(axis_angle, s.w.data()));
  CorruptedJacobian quaternion(GeodesicQuaternionResidual::Create(s.R_gt));
  EXPECT_FALSE(JacobianMatchesNumeric(quaternion, s.q.data()));
}

// Central differences of a 3-residual, n-parameter cost at x.
Eigen::MatrixXd NumericJacobian(const ceres::CostFunction& cost,
                                const double* x, int n, double h = 1e-6) {
  // Three rows at compile time: with a dynamic column, GCC 12 cannot see
  // that Eigen's 4-wide packet path is never taken for a 3-vector and warns
  // -Warray-bounds about reading past rp and rm.
  Eigen::Matrix<double, 3, Eigen::Dynamic> jacobian(3, n);
  std::vector<double> xp(x, x + n), xm(x, x + n);
  Vec3d rp, rm;
  for (int i = 0; i < n; ++i) {
    xp[i] = x[i] + h;
    xm[i] = x[i] - h;
    double* p_block[] = {xp.data()};
    double* m_block[] = {xm.data()};
    EXPECT_TRUE(cost.Evaluate(p_block, rp.data(), nullptr));
    EXPECT_TRUE(cost.Evaluate(m_block, rm.data(), nullptr));
    jacobian.col(i) = (rp - rm) / (2 * h);
    xp[i] = xm[i] = x[i];
  }
  return jacobian;
}

// At zero error the Log residuals stay differentiable: their Jacobians are
// finite, match central differences, and for axis-angle equal J_r(w).
TEST(GeodesicResidualTest, LogResidualJacobiansAreFiniteAtZeroError) {
  std::mt19937 rng(25);
  for (int trial = 0; trial < 30; ++trial) {
    // trial 0: identity target and exact zero prediction.
    const Vec3d w0 =
        trial == 0 ? Vec3d::Zero() : RandomAxisAngle(&rng, 0.0, kPi - 0.1);
    const Mat3d R_gt = so3::Exp(w0);
    Vec3d w = w0;
    Vec3d r;
    Eigen::Matrix<double, 3, 3, Eigen::RowMajor> jacobian_w;
    double* w_block[] = {w.data()};
    double* w_jacobian[] = {jacobian_w.data()};
    std::unique_ptr<ceres::CostFunction> axis_angle(
        LogAxisAngleResidual::Create(R_gt));
    ASSERT_TRUE(axis_angle->Evaluate(w_block, r.data(), w_jacobian));
    EXPECT_LT(r.norm(), 1e-14);
    ASSERT_TRUE(jacobian_w.allFinite());
    // d/dw Log(Exp(w0)^T Exp(w)) at w = w0 is the right Jacobian J_r(w0).
    EXPECT_LT((jacobian_w - RightJacobian(w0)).norm(), 1e-12);
    EXPECT_LT((jacobian_w - NumericJacobian(*axis_angle, w.data(), 3)).norm(),
              1e-8);

    // Quaternion prediction equal to the target up to scale and sign.
    Vec4d q = (trial % 2 ? -1.7 : 0.6) * so3::RotationToQuaternion(R_gt);
    Eigen::Matrix<double, 3, 4, Eigen::RowMajor> jacobian_q;
    double* q_block[] = {q.data()};
    double* q_jacobian[] = {jacobian_q.data()};
    std::unique_ptr<ceres::CostFunction> quaternion(
        LogQuaternionResidual::Create(R_gt));
    ASSERT_TRUE(quaternion->Evaluate(q_block, r.data(), q_jacobian));
    EXPECT_LT(r.norm(), 1e-14);
    ASSERT_TRUE(jacobian_q.allFinite());
    EXPECT_LT((jacobian_q - NumericJacobian(*quaternion, q.data(), 4)).norm(),
              1e-8);
    // The radial direction does not change the rotation.
    EXPECT_LT((jacobian_q * q).norm(), 1e-12);
    // A rotation by angle t about axis u moves q to q (cos(t/2), sin(t/2) u):
    // dr/dt = u, i.e. J(q) * (d/dt q(t)) = u with d/dt q(t) = q * (0, u / 2).
    const Vec3d u = testing::RandomUnitVector(&rng);
    const Vec4d dq =
        so3::QuaternionProduct(q, Vec4d(0.0, u(0) / 2, u(1) / 2, u(2) / 2));
    EXPECT_LT((jacobian_q * dq - u).norm(), 1e-12);
  }
}

}  // namespace
}  // namespace posereg::cost_functions
