// Agreement of src/so3 with an independent implementation, SciPy's
// scipy.spatial.transform.Rotation, through the fixtures in tests/fixtures/so3
// written by tools/make_so3_fixtures.py (no Python at test time). The
// fixtures include angles near 0 and near pi, and elevations at +-90 degrees.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "src/so3/rotation.h"
#include "tests/so3/so3_test_util.h"

namespace posereg::so3 {
namespace {

using testing::AngleDifference;
using testing::AxisAngleMismatch;
using testing::CsvTable;
using testing::EigenAngleBetween;
using testing::Mat3d;
using testing::MatrixAt;
using testing::QuaternionMismatch;
using testing::ReadSo3Fixture;
using testing::Vec3At;
using testing::Vec3d;
using testing::Vec4At;
using testing::Vec4d;

// The brief: conversions and distances agree with SciPy to 1e-9 rad.
constexpr double kAngleTolerance = 1e-9;
// Matrix entries and unit-quaternion components: both libraries are accurate
// to rounding, so entries agree far below the angle tolerance.
constexpr double kEntryTolerance = 1e-12;

double MaxAbs(const Mat3d& m) { return m.cwiseAbs().maxCoeff(); }

TEST(ScipyFixtureTest, Conversions) {
  const CsvTable table = ReadSo3Fixture("conversions.csv");
  ASSERT_GE(table.rows.size(), 300u);
  const int rv = table.Column("rx"), qw = table.Column("qw"),
            m = table.Column("m00");
  int near_zero = 0, near_pi = 0;
  for (size_t r = 0; r < table.rows.size(); ++r) {
    const std::vector<double>& row = table.rows[r];
    SCOPED_TRACE(::testing::Message() << "conversions.csv data row " << r + 1);
    const Vec3d rotvec = Vec3At(row, rv);
    const Vec4d quat = Vec4At(row, qw);
    const Mat3d R = MatrixAt(row, m);
    const double angle = rotvec.norm();
    if (angle < 1e-6) ++near_zero;
    if (angle > kPi - 1e-6) ++near_pi;

    // rotvec -> matrix, matrix -> rotvec.
    const Mat3d exp_r = Exp(rotvec);
    EXPECT_LT(EigenAngleBetween(exp_r, R), kAngleTolerance);
    EXPECT_LT(MaxAbs(exp_r - R), kEntryTolerance);
    const Vec3d log_r = Log(R);
    EXPECT_LT(AxisAngleMismatch(log_r, rotvec), kAngleTolerance);
    EXPECT_NEAR(log_r.norm(), angle, kAngleTolerance);
    // Relative accuracy of tiny angles (SciPy keeps them exactly).
    if (angle > 0 && angle < 1e-6) {
      EXPECT_LT((log_r - rotvec).norm(), 1e-9 * angle);
    }

    // quaternion <-> matrix (canonical sign w >= 0 on both sides; at w ~ 0
    // the sign is decided by rounding, so compare up to sign there).
    const Vec4d q_of_r = RotationToQuaternion(R);
    if (quat(0) > 1e-9) {
      EXPECT_LT((q_of_r - quat).norm(), kEntryTolerance);
    } else {
      EXPECT_LT(QuaternionMismatch(q_of_r, quat), kEntryTolerance);
    }
    EXPECT_LT(MaxAbs(QuaternionToRotation(quat) - R), kEntryTolerance);

    // quaternion <-> rotvec.
    EXPECT_LT(QuaternionMismatch(AxisAngleToQuaternion(rotvec), quat),
              kEntryTolerance);
    EXPECT_LT(AxisAngleMismatch(QuaternionToAxisAngle(quat), rotvec),
              kAngleTolerance);
  }
  EXPECT_GE(near_zero, 40);
  EXPECT_GE(near_pi, 30);
}

TEST(ScipyFixtureTest, PascalViewpoints) {
  const CsvTable table = ReadSo3Fixture("viewpoints.csv");
  ASSERT_GE(table.rows.size(), 200u);
  const int a = table.Column("azimuth"), e = table.Column("elevation"),
            t = table.Column("theta"), m = table.Column("m00"),
            sa = table.Column("scipy_azimuth"),
            se = table.Column("scipy_elevation"),
            st = table.Column("scipy_theta"), f = table.Column("f00");
  int degenerate = 0;
  for (size_t r = 0; r < table.rows.size(); ++r) {
    const std::vector<double>& row = table.rows[r];
    SCOPED_TRACE(::testing::Message() << "viewpoints.csv data row " << r + 1);
    const Mat3d R_scipy = MatrixAt(row, m);
    // (a, e, t) -> R against SciPy's from_euler.
    const Mat3d R = ViewpointToRotation(row[a], row[e], row[t]);
    EXPECT_LT(EigenAngleBetween(R, R_scipy), kAngleTolerance);
    EXPECT_LT(MaxAbs(R - R_scipy), kEntryTolerance);

    // R -> (a, e, t): rebuilds SciPy's matrix everywhere, and equals SciPy's
    // own inverse (as_euler) wherever that is defined.
    const ViewAngles<double> v = RotationToViewpoint(R_scipy);
    EXPECT_LT(
        EigenAngleBetween(ViewpointToRotation(v.azimuth, v.elevation, v.theta),
                          R_scipy),
        kAngleTolerance);
    if (std::isnan(row[sa])) {
      ++degenerate;
    } else {
      EXPECT_LT(AngleDifference(v.azimuth, row[sa]), kAngleTolerance);
      EXPECT_NEAR(v.elevation, row[se], kAngleTolerance);
      EXPECT_LT(AngleDifference(v.theta, row[st]), kAngleTolerance);
      // Same ranges as SciPy's values after mapping.
      EXPECT_GE(v.azimuth, 0.0);
      EXPECT_LT(v.azimuth, 2 * kPi);
      EXPECT_GT(v.theta, -kPi);
      EXPECT_LE(v.theta, kPi);
    }
    if (std::abs(std::cos(row[e])) < 1e-15) {
      EXPECT_EQ(v.azimuth, 0.0);  // the convention at the poles
    }

    // The flip against SciPy's rotation of (-a, e, -t).
    const Mat3d flipped_scipy = MatrixAt(row, f);
    EXPECT_LT(EigenAngleBetween(FlipRotation(R_scipy), flipped_scipy),
              kAngleTolerance);
    EXPECT_LT(MaxAbs(FlipRotation(R_scipy) - flipped_scipy), kEntryTolerance);
  }
  EXPECT_GE(degenerate, 20);
}

TEST(ScipyFixtureTest, DistancesAllThreeForms) {
  const CsvTable table = ReadSo3Fixture("distances.csv");
  ASSERT_GE(table.rows.size(), 150u);
  const int q1 = table.Column("q1w"), q2 = table.Column("q2w"),
            m1 = table.Column("a00"), m2 = table.Column("b00"),
            d = table.Column("distance");
  int near_zero = 0, near_pi = 0;
  for (size_t r = 0; r < table.rows.size(); ++r) {
    const std::vector<double>& row = table.rows[r];
    SCOPED_TRACE(::testing::Message() << "distances.csv data row " << r + 1
                                      << " distance " << row[d]);
    const Mat3d R1 = MatrixAt(row, m1), R2 = MatrixAt(row, m2);
    const Vec4d a = Vec4At(row, q1), b = Vec4At(row, q2);
    const double expected = row[d];
    if (expected < 1e-6) ++near_zero;
    if (expected > kPi - 1e-6) ++near_pi;
    EXPECT_NEAR(GeodesicDistanceLog(R1, R2), expected, kAngleTolerance);
    EXPECT_NEAR(GeodesicDistanceTrace(R1, R2), expected, kAngleTolerance);
    EXPECT_NEAR(GeodesicDistanceQuaternion(a, b), expected, kAngleTolerance);
    EXPECT_NEAR(GeodesicDistance(R1, R2), expected, kAngleTolerance);
  }
  EXPECT_GE(near_zero, 20);
  EXPECT_GE(near_pi, 20);
}

TEST(ScipyFixtureTest, ProjectionsFollowTheConventionsDoc) {
  const CsvTable table = ReadSo3Fixture("projections.csv");
  ASSERT_GE(table.rows.size(), 100u);
  const int a = table.Column("azimuth"), e = table.Column("elevation"),
            t = table.Column("theta"), dist = table.Column("distance"),
            focal = table.Column("focal"), viewport = table.Column("viewport"),
            px = table.Column("px"), py = table.Column("py"),
            x = table.Column("x"), u = table.Column("u"), v = table.Column("v");
  for (size_t r = 0; r < table.rows.size(); ++r) {
    const std::vector<double>& row = table.rows[r];
    SCOPED_TRACE(::testing::Message() << "projections.csv data row " << r + 1);
    const ViewAngles<double> view{row[a], row[e], row[t]};
    Pascal3dCamera camera;
    camera.distance = row[dist];
    camera.focal = row[focal];
    camera.viewport = row[viewport];
    camera.px = row[px];
    camera.py = row[py];
    Eigen::Matrix3Xd point(3, 1);
    point.col(0) = Vec3At(row, x);
    const Eigen::Vector2d uv = ProjectPoints(point, view, camera).col(0);
    // Pixels are O(1e3): 1e-9 px is a relative agreement of ~1e-12.
    EXPECT_NEAR(uv.x(), row[u], 1e-9);
    EXPECT_NEAR(uv.y(), row[v], 1e-9);
    const Eigen::Vector2d literal =
        ProjectPointLiteral(point.col(0), view, camera);
    EXPECT_NEAR(literal.x(), row[u], 1e-9);
    EXPECT_NEAR(literal.y(), row[v], 1e-9);
  }
}

// The 6D and SVD heads' conversions (SixDToRotation, ProjectToRotation
// through ProcrustesQuaternion) against SciPy's QR and SVD.
TEST(ScipyFixtureTest, HeadOutputs) {
  const CsvTable table = ReadSo3Fixture("head_outputs.csv");
  ASSERT_GE(table.rows.size(), 200u);
  const int a = table.Column("a0"), r6 = table.Column("r6_00"),
            m = table.Column("m00"), r9 = table.Column("r9_00");
  for (size_t r = 0; r < table.rows.size(); ++r) {
    const std::vector<double>& row = table.rows[r];
    SCOPED_TRACE(::testing::Message() << "head_outputs.csv data row " << r + 1);
    const Mat3d six_d = SixDToRotation(row.data() + a);
    // The near-parallel pairs lose digits in a2 - <b1, a2> b1 in both
    // implementations (a relative difference of 1e-3): 1e-9 covers them.
    EXPECT_LT(MaxAbs(six_d - MatrixAt(row, r6)), 1e-9);
    EXPECT_TRUE(IsRotation(six_d, 1e-12));
    const Mat3d nearest = ProjectToRotation(MatrixAt(row, m));
    EXPECT_LT(MaxAbs(nearest - MatrixAt(row, r9)), 1e-9);
    EXPECT_TRUE(IsRotation(nearest, 1e-12));
  }
}

}  // namespace
}  // namespace posereg::so3
