// Tests of src/so3/rotation.h: Hat/Vee, Exp/Log and the quaternion and
// axis-angle conversions, on 100,000 random rotations and on adversarial ones
// (angles within 1e-12 of 0 and of pi, axes along the coordinate axes).
#include "src/so3/rotation.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "tests/so3/so3_test_util.h"

namespace posereg::so3 {
namespace {

using testing::AxisAngleMismatch;
using testing::EigenAngleBetween;
using testing::Mat3d;
using testing::QuaternionMismatch;
using testing::RandomRotation;
using testing::RandomUnitQuaternion;
using testing::RandomUnitVector;
using testing::Vec3d;
using testing::Vec4d;

constexpr int kRandomRotations = 100000;
// Log returns k v with |k v| = 2 atan2(|v|, w) <= pi up to the rounding of
// the product: two ulps of pi.
constexpr double kLogAngleSlack = 1e-15;

// Rotation by `angle` about unit `axis` from Eigen (independent reference).
Mat3d EigenRotation(double angle, const Vec3d& axis) {
  return Eigen::AngleAxisd(angle, axis).toRotationMatrix();
}

double MaxAbs(const Mat3d& m) { return m.cwiseAbs().maxCoeff(); }

// Unit axes that stress the pivot choice of the matrix -> quaternion map
// (zero components, ties between diagonal entries), plus random ones.
std::vector<Vec3d> AdversarialAxes(std::mt19937_64& rng) {
  std::vector<Vec3d> axes = {
      Vec3d::UnitX(),    Vec3d::UnitY(),  Vec3d::UnitZ(),  -Vec3d::UnitX(),
      -Vec3d::UnitY(),   -Vec3d::UnitZ(), Vec3d(1, 1, 0),  Vec3d(0, 1, -1),
      Vec3d(1, 0, 1),    Vec3d(1, 1, 1),  Vec3d(-1, 1, 1), Vec3d(1e-9, 1, 0),
      Vec3d(1, 1e-13, 0)};
  for (Vec3d& a : axes) a.normalize();
  for (int i = 0; i < 20; ++i) axes.push_back(RandomUnitVector(rng));
  return axes;
}

TEST(HatVeeTest, HatIsTheCrossProductAndVeeInvertsIt) {
  std::mt19937_64 rng(1);
  for (int i = 0; i < 100; ++i) {
    const Vec3d v = 3.0 * RandomUnitVector(rng);
    const Vec3d x = RandomUnitVector(rng);
    EXPECT_LT((Hat(v) * x - v.cross(x)).norm(), 1e-15);
    EXPECT_EQ(Hat(v).transpose(), -Hat(v));
    EXPECT_EQ(Vee(Hat(v)), v);
  }
}

TEST(HatVeeTest, VeeOfAGeneralMatrixIsVeeOfItsSkewPart) {
  Mat3d m;
  m << 1, 2, 3, 4, 5, 6, 7, 8, 10;
  const Mat3d skew = (m - m.transpose()) / 2;
  EXPECT_EQ(Vee(m), Vec3d(skew(2, 1), skew(0, 2), skew(1, 0)));
  EXPECT_EQ(Vee(m), Vec3d(1, -2, 1));
}

TEST(ExpTest, AgreesWithEigenAngleAxis) {
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> angle(0, 3 * kPi);
  for (int i = 0; i < 1000; ++i) {
    const double a = angle(rng);
    const Vec3d axis = RandomUnitVector(rng);
    EXPECT_LT(MaxAbs(Exp(Vec3d(a * axis)) - EigenRotation(a, axis)), 1e-14)
        << "angle " << a;
  }
}

TEST(ExpTest, IsExactAtZeroAndFirstOrderAccurateBelowTheTaylorSwitch) {
  EXPECT_EQ(Exp(Vec3d::Zero().eval()), Mat3d::Identity());
  // Exp(w) = I + Hat(w) + O(|w|^2): the skew part carries w to full relative
  // precision even where it is far below the rounding of the diagonal.
  for (double a : {1e-300, 1e-100, 1e-20, 1e-12, 3e-6, 1e-5 * (1 + 1e-15)}) {
    const Vec3d w = a * Vec3d(1, -2, 2) / 3;
    const Mat3d R = Exp(w);
    EXPECT_LT((Vee(R) - w).norm(), 1e-15 * a + a * a) << a;
    EXPECT_LT(MaxAbs(R - EigenRotation(a, w / a)), 4e-16) << a;
  }
}

TEST(RoundTripTest, RandomRotations) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> angle(0, kPi);
  double log_exp = 0, exp_log = 0, q_r_q = 0, r_q_r = 0, w_q_w = 0, q_w_q = 0;
  double quat_vs_exp = 0, eigen_angle = 0, max_log_angle = 0, orth = 0;
  int negative_w = 0;
  for (int i = 0; i < kRandomRotations; ++i) {
    // Axis-angle with angle uniform in [0, pi).
    const Vec3d w = angle(rng) * RandomUnitVector(rng);
    const Mat3d Rw = Exp(w);
    log_exp = std::max(log_exp, (Log(Rw) - w).norm());
    const Vec4d qw = AxisAngleToQuaternion(w);
    w_q_w = std::max(w_q_w, (QuaternionToAxisAngle(qw) - w).norm());
    quat_vs_exp = std::max(quat_vs_exp, MaxAbs(QuaternionToRotation(qw) - Rw));

    // Haar-random rotation and quaternion.
    const Vec4d q = RandomUnitQuaternion(rng);
    const Mat3d R = RandomRotation(rng);
    const Vec3d log_r = Log(R);
    max_log_angle = std::max(max_log_angle, log_r.norm());
    exp_log = std::max(exp_log, MaxAbs(Exp(log_r) - R));
    eigen_angle = std::max(
        eigen_angle, std::abs(log_r.norm() - Eigen::AngleAxisd(R).angle()));
    const Vec4d q_of_r = RotationToQuaternion(R);
    if (q_of_r(0) < 0) ++negative_w;
    r_q_r = std::max(r_q_r, MaxAbs(QuaternionToRotation(q_of_r) - R));
    const Mat3d Rq = QuaternionToRotation(q);
    orth = std::max(orth, MaxAbs(Rq.transpose() * Rq - Mat3d::Identity()));
    q_r_q = std::max(
        q_r_q, (RotationToQuaternion(Rq) - CanonicalQuaternion(q)).norm());
    q_w_q = std::max(
        q_w_q,
        QuaternionMismatch(AxisAngleToQuaternion(QuaternionToAxisAngle(q)), q));
  }
  EXPECT_LT(log_exp, 1e-12);
  EXPECT_LT(w_q_w, 1e-12);
  EXPECT_LT(quat_vs_exp, 1e-14);
  EXPECT_LT(exp_log, 1e-14);
  EXPECT_LT(eigen_angle, 1e-13);
  EXPECT_LE(max_log_angle, kPi + kLogAngleSlack);
  EXPECT_EQ(negative_w, 0);
  EXPECT_LT(r_q_r, 1e-14);
  EXPECT_LT(orth, 1e-14);
  EXPECT_LT(q_r_q, 1e-14);
  EXPECT_LT(q_w_q, 1e-14);
}

TEST(RoundTripTest, AnglesWithin1e12OfZero) {
  std::mt19937_64 rng(4);
  const double angles[] = {0,     1e-300, 1e-200, 1e-100, 1e-30, 1e-20,
                           1e-16, 1e-14,  1e-13,  5e-13,  1e-12};
  for (const Vec3d& axis : AdversarialAxes(rng)) {
    for (double a : angles) {
      SCOPED_TRACE(::testing::Message()
                   << "angle " << a << " axis " << axis.transpose());
      const Vec3d w = a * axis;
      const Mat3d R = Exp(w);
      EXPECT_TRUE(IsRotation(R, 4e-15));
      EXPECT_LT(MaxAbs(R - EigenRotation(a, axis)), 1e-16);
      // Relative accuracy of the small angle, not just |Log| < tolerance.
      EXPECT_LE((Log(R) - w).norm(), 1e-15 * a);
      const Vec4d q = AxisAngleToQuaternion(w);
      EXPECT_LE((q - Vec4d(1, w(0) / 2, w(1) / 2, w(2) / 2)).norm(), 1e-16);
      EXPECT_LE((QuaternionToAxisAngle(q) - w).norm(), 1e-15 * a);
      EXPECT_LE((RotationToQuaternion(R) - q).norm(), 1e-16);
      EXPECT_LE(MaxAbs(QuaternionToRotation(q) - R), 1e-16);
    }
  }
}

TEST(RoundTripTest, AnglesWithin1e12OfPi) {
  std::mt19937_64 rng(5);
  const double offsets[] = {0,     1e-16, 1e-15,  1e-14,  1e-13,
                            5e-13, 1e-12, -1e-16, -1e-13, -1e-12};
  for (const Vec3d& axis : AdversarialAxes(rng)) {
    for (double offset : offsets) {
      const double a = kPi - offset;  // offset < 0: just beyond pi
      SCOPED_TRACE(::testing::Message() << "pi - angle = " << offset << " axis "
                                        << axis.transpose());
      const Vec3d w = a * axis;
      const Mat3d R = Exp(w);
      EXPECT_TRUE(IsRotation(R, 4e-15));
      EXPECT_LT(MaxAbs(R - EigenRotation(a, axis)), 1e-15);
      const Vec3d log_r = Log(R);
      // The angle is at most pi up to the rounding of |k v| (kLogAngleSlack).
      EXPECT_LE(log_r.norm(), kPi + kLogAngleSlack);
      EXPECT_NEAR(log_r.norm(), std::min(a, 2 * kPi - a), 1e-14);
      EXPECT_LT(MaxAbs(Exp(log_r) - R), 4e-15);
      // The rotation by 2 pi - a about -axis is the same; at a = pi up to
      // rounding the sign of the axis is not determined.
      const Vec3d expected = a <= kPi ? w : Vec3d((a - 2 * kPi) * axis);
      if (offset > 1e-14) {
        EXPECT_LT((log_r - expected).norm(), 1e-14);
      } else {
        EXPECT_LT(AxisAngleMismatch(log_r, expected), 1e-14);
      }
      const Vec4d q = AxisAngleToQuaternion(w);
      EXPECT_LT(std::abs(q(0)), 1e-12);
      EXPECT_LT(AxisAngleMismatch(QuaternionToAxisAngle(q), expected), 1e-14);
      EXPECT_LT(QuaternionMismatch(RotationToQuaternion(R), q), 4e-15);
      EXPECT_GE(RotationToQuaternion(R)(0), 0.0);
      EXPECT_LT(MaxAbs(QuaternionToRotation(q) - R), 4e-15);
    }
  }
}

TEST(RoundTripTest, HalfTurnsBuiltExactly) {
  // R = 2 n n^T - I is the rotation by pi about n, with no rounding in the
  // skew part (it is exactly symmetric).
  std::mt19937_64 rng(6);
  for (const Vec3d& n : AdversarialAxes(rng)) {
    const Mat3d R = 2 * n * n.transpose() - Mat3d::Identity();
    const Vec3d log_r = Log(R);
    EXPECT_NEAR(log_r.norm(), kPi, 1e-15);
    EXPECT_LT(std::min((log_r / kPi - n).norm(), (log_r / kPi + n).norm()),
              1e-15);
    EXPECT_LT(MaxAbs(Exp(log_r) - R), 1e-15);
    const Vec4d q = RotationToQuaternion(R);
    EXPECT_LT(QuaternionMismatch(q, Vec4d(0, n(0), n(1), n(2))), 1e-15);
  }
}

TEST(QuaternionTest, ShepperdPivotsOnCoordinateHalfTurns) {
  const Mat3d Rx = Vec3d(1, -1, -1).asDiagonal();
  const Mat3d Ry = Vec3d(-1, 1, -1).asDiagonal();
  const Mat3d Rz = Vec3d(-1, -1, 1).asDiagonal();
  EXPECT_EQ(RotationToQuaternion(Rx), Vec4d(0, 1, 0, 0));
  EXPECT_EQ(RotationToQuaternion(Ry), Vec4d(0, 0, 1, 0));
  EXPECT_EQ(RotationToQuaternion(Rz), Vec4d(0, 0, 0, 1));
  EXPECT_EQ(RotationToQuaternion(Mat3d::Identity().eval()), Vec4d(1, 0, 0, 0));
}

TEST(QuaternionTest, MatchesEigenQuaternion) {
  std::mt19937_64 rng(7);
  for (int i = 0; i < 1000; ++i) {
    const Mat3d R = RandomRotation(rng);
    const Eigen::Quaterniond e(R);
    const Vec4d q = RotationToQuaternion(R);
    EXPECT_LT(QuaternionMismatch(q, Vec4d(e.w(), e.x(), e.y(), e.z())), 1e-15);
  }
}

TEST(QuaternionTest, CanonicalFormIsUniqueAndUnit) {
  const Vec4d q(-0.5, 0.5, -0.5, 0.5);
  EXPECT_EQ(CanonicalQuaternion(q), Vec4d(0.5, -0.5, 0.5, -0.5));
  EXPECT_EQ(CanonicalQuaternion(Vec4d(-q)), Vec4d(0.5, -0.5, 0.5, -0.5));
  EXPECT_EQ(CanonicalQuaternion(Vec4d(0, 0, -2, 1)),
            Vec4d(0, 0, 2 / std::sqrt(5.0), -1 / std::sqrt(5.0)));
  EXPECT_EQ(CanonicalQuaternion(Vec4d(0, -3, 0, 0)), Vec4d(0, 1, 0, 0));
}

TEST(QuaternionTest, UnnormalisedQuaternionsGiveTheSameRotation) {
  std::mt19937_64 rng(8);
  for (int i = 0; i < 100; ++i) {
    const Vec4d q = RandomUnitQuaternion(rng);
    EXPECT_LT(
        MaxAbs(QuaternionToRotation(Vec4d(7.5 * q)) - QuaternionToRotation(q)),
        1e-15);
    EXPECT_LT(
        (QuaternionToAxisAngle(Vec4d(0.01 * q)) - QuaternionToAxisAngle(q))
            .norm(),
        1e-13);
  }
}

TEST(QuaternionTest, ProductComposesRotations) {
  std::mt19937_64 rng(9);
  for (int i = 0; i < 1000; ++i) {
    const Vec4d p = RandomUnitQuaternion(rng);
    const Vec4d q = RandomUnitQuaternion(rng);
    EXPECT_LT(MaxAbs(QuaternionToRotation(QuaternionProduct(p, q)) -
                     QuaternionToRotation(p) * QuaternionToRotation(q)),
              1e-15);
    EXPECT_LT(MaxAbs(QuaternionToRotation(QuaternionConjugate(p)) -
                     QuaternionToRotation(p).transpose()),
              1e-15);
  }
}

TEST(ProjectToRotationTest, NearestRotationOfNoisyAndScaledMatrices) {
  std::mt19937_64 rng(10);
  std::normal_distribution<double> noise(0, 1e-3);
  for (int i = 0; i < 200; ++i) {
    const Mat3d R = RandomRotation(rng);
    Mat3d noisy = R;
    for (int k = 0; k < 9; ++k) noisy(k) += noise(rng);
    const Mat3d P = ProjectToRotation(noisy);
    EXPECT_TRUE(IsRotation(P, 1e-13));
    EXPECT_LT(EigenAngleBetween(P, R), 1e-2);
    // Nearest in Frobenius norm: no worse than R itself.
    EXPECT_LE((P - noisy).norm(), (R - noisy).norm() + 1e-15);
    EXPECT_LT(MaxAbs(ProjectToRotation(Mat3d(3.0 * R)) - R), 1e-14);
  }
  // A reflection is mapped to a proper rotation.
  const Mat3d reflection = Vec3d(1, 1, -1).asDiagonal();
  EXPECT_TRUE(IsRotation(ProjectToRotation(reflection), 1e-14));
}

TEST(SixDToRotationTest, InvertsTheFirstTwoColumnsAndIgnoresScaleAndShear) {
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> scale(0.1, 10.0), shear(-2.0, 2.0);
  for (int i = 0; i < 200; ++i) {
    const Mat3d R = RandomRotation(rng);
    // (s1 c1, s2 c2 + h c1) spans the same oriented plane: Gram-Schmidt
    // returns R exactly.
    const Vec3d a1 = scale(rng) * R.col(0);
    const Vec3d a2 = scale(rng) * R.col(1) + shear(rng) * R.col(0);
    const double a[6] = {a1(0), a1(1), a1(2), a2(0), a2(1), a2(2)};
    EXPECT_LT(MaxAbs(SixDToRotation(a) - R), 1e-14);
  }
}

// ProcrustesQuaternion's dq*/dM against central differences of q*(M), on
// random matrices (well separated eigenvalues) and on M = R S with S
// symmetric positive definite (whose nearest rotation is R).
TEST(ProcrustesQuaternionTest, JacobianMatchesCentralDifferences) {
  std::mt19937_64 rng(13);
  std::normal_distribution<double> normal(0, 1);
  for (int i = 0; i < 100; ++i) {
    Mat3d M;
    for (int k = 0; k < 9; ++k) M(k) = normal(rng);
    const Mat3d R = RandomRotation(rng);
    if (i % 2 == 1) {
      Mat3d A;
      for (int k = 0; k < 9; ++k) A(k) = 0.3 * normal(rng);
      M = R * (Mat3d::Identity() + A * A.transpose());
      EXPECT_LT(MaxAbs(QuaternionToRotation(ProcrustesQuaternion(M)) - R),
                1e-12);
    }
    Eigen::Matrix<double, 4, 9> jacobian;
    const Vec4d q = ProcrustesQuaternion(M, &jacobian);
    EXPECT_NEAR(q.norm(), 1.0, 1e-14);
    const double h = 1e-6;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) {
        Mat3d plus = M, minus = M;
        plus(r, c) += h;
        minus(r, c) -= h;
        Vec4d qp = ProcrustesQuaternion(plus), qm = ProcrustesQuaternion(minus);
        // Both on q's side (the canonical sign can flip where w ~ 0).
        if (qp.dot(q) < 0) qp = -qp;
        if (qm.dot(q) < 0) qm = -qm;
        const Vec4d numeric = (qp - qm) / (2 * h);
        EXPECT_LT((jacobian.col(3 * r + c) - numeric).cwiseAbs().maxCoeff(),
                  1e-6)
            << "matrix " << i << " entry (" << r << ", " << c << ")";
      }
    }
  }
}

TEST(IsRotationTest, RejectsReflectionsNonOrthogonalAndNonFinite) {
  EXPECT_TRUE(IsRotation(Mat3d::Identity()));
  EXPECT_FALSE(IsRotation(Mat3d(Vec3d(1, 1, -1).asDiagonal())));
  EXPECT_FALSE(IsRotation(Mat3d(1.01 * Mat3d::Identity())));
  Mat3d nan = Mat3d::Identity();
  nan(1, 2) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(IsRotation(nan));
  EXPECT_TRUE(IsRotation(Mat3d(1.0000001 * Mat3d::Identity()), 1e-6));
}

}  // namespace
}  // namespace posereg::so3
