// SO(3) core: Hat/Vee, Exp/Log, and conversions between rotation matrices,
// unit quaternions and axis-angle vectors.
//
// Everything is templated on the scalar so that ceres::Jet passes through; the
// functions use unqualified math calls (found by ADL for Jets) after
// `using std::...`, and only compare scalars with each other.
//
// Conventions:
// - A quaternion is stored as Vec4 (w, x, y, z), the order Ceres uses. It
//   represents the rotation R(q) with R(q) v = q v q*.
// - An axis-angle vector w has angle |w| and axis w / |w|; Exp(w) is the
//   rotation by |w| about that axis (right-handed).
#ifndef POSEREG_SRC_SO3_ROTATION_H_
#define POSEREG_SRC_SO3_ROTATION_H_

#include <Eigen/Core>
#include <cmath>

namespace posereg::so3 {

template <typename T>
using Mat3 = Eigen::Matrix<T, 3, 3>;
template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Vec4 = Eigen::Matrix<T, 4, 1>;

constexpr double kPi = 3.14159265358979323846;

// Hat(v) is the skew matrix with Hat(v) x = v cross x.
template <typename T>
Mat3<T> Hat(const Vec3<T>& v) {
  Mat3<T> m;
  m << T(0), -v(2), v(1),  //
      v(2), T(0), -v(0),   //
      -v(1), v(0), T(0);
  return m;
}

// Vee is the inverse of Hat on skew matrices; for a general matrix it returns
// Vee of its skew part (M - M^T) / 2.
template <typename T>
Vec3<T> Vee(const Mat3<T>& m) {
  return Vec3<T>(m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)) *
         T(0.5);
}

// Exp(w) = I + sin(a)/a Hat(w) + (1 - cos(a))/a^2 Hat(w)^2, a = |w|
// (Rodrigues). Below a^2 < eps the Taylor series to second order is used,
// which is exact to double precision there and keeps Jet derivatives right
// at w = 0.
template <typename T>
Mat3<T> Exp(const Vec3<T>& w) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const T theta2 = w.squaredNorm();
  const Mat3<T> W = Hat(w);
  T a, b;  // coefficients of Hat(w) and Hat(w)^2
  if (theta2 > T(1e-10)) {
    const T theta = sqrt(theta2);
    a = sin(theta) / theta;
    b = (T(1) - cos(theta)) / theta2;
  } else {
    a = T(1) - theta2 / T(6);
    b = T(0.5) - theta2 / T(24);
  }
  return Mat3<T>::Identity() + a * W + b * (W * W);
}

// Normalised copy of q with w >= 0 (q and -q are the same rotation). When
// w == 0 the first non-zero of x, y, z is made positive, so that the
// canonical form is unique.
template <typename T>
Vec4<T> CanonicalQuaternion(const Vec4<T>& q) {
  using std::sqrt;
  Vec4<T> u = q / sqrt(q.squaredNorm());
  for (int i = 0; i < 4; ++i) {
    if (u(i) > T(0)) return u;
    if (u(i) < T(0)) return -u;
  }
  return u;
}

// Unit quaternion (w, x, y, z) of a rotation matrix, by Shepperd's method:
// the largest of 1 + tr, 1 + 2 R_ii - tr is used as the pivot, so no step
// divides by a number smaller than 1/2. Canonical sign (w >= 0).
template <typename T>
Vec4<T> RotationToQuaternion(const Mat3<T>& R) {
  using std::sqrt;
  const T trace = R(0, 0) + R(1, 1) + R(2, 2);
  Vec4<T> q;
  if (trace >= R(0, 0) && trace >= R(1, 1) && trace >= R(2, 2)) {
    const T s = sqrt(T(1) + trace);  // s = 2 |w|
    q(0) = T(0.5) * s;
    const T f = T(0.5) / s;
    q(1) = (R(2, 1) - R(1, 2)) * f;
    q(2) = (R(0, 2) - R(2, 0)) * f;
    q(3) = (R(1, 0) - R(0, 1)) * f;
  } else {
    int i = 0;
    if (R(1, 1) > R(0, 0)) i = 1;
    if (R(2, 2) > R(i, i)) i = 2;
    const int j = (i + 1) % 3;
    const int k = (j + 1) % 3;
    const T s = sqrt(R(i, i) - R(j, j) - R(k, k) + T(1));  // s = 2 |q_i|
    q(i + 1) = T(0.5) * s;
    const T f = T(0.5) / s;
    q(0) = (R(k, j) - R(j, k)) * f;
    q(j + 1) = (R(j, i) + R(i, j)) * f;
    q(k + 1) = (R(k, i) + R(i, k)) * f;
  }
  return CanonicalQuaternion(q);
}

// Rotation matrix of a quaternion; q need not be normalised (it is scaled by
// 1 / |q|^2), so the map is smooth on R^4 \ {0}.
template <typename T>
Mat3<T> QuaternionToRotation(const Vec4<T>& q) {
  const T w = q(0), x = q(1), y = q(2), z = q(3);
  const T n = q.squaredNorm();
  const T s = T(2) / n;
  Mat3<T> R;
  R << T(1) - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y),
      s * (x * y + w * z), T(1) - s * (x * x + z * z), s * (y * z - w * x),
      s * (x * z - w * y), s * (y * z + w * x), T(1) - s * (x * x + y * y);
  return R;
}

// q = (cos(a/2), sin(a/2) w/a), a = |w|; sin(a/2)/a -> 1/2 - a^2/48 near 0.
template <typename T>
Vec4<T> AxisAngleToQuaternion(const Vec3<T>& w) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const T theta2 = w.squaredNorm();
  T k, c;
  if (theta2 > T(1e-10)) {
    const T theta = sqrt(theta2);
    k = sin(theta / T(2)) / theta;
    c = cos(theta / T(2));
  } else {
    k = T(0.5) - theta2 / T(48);
    c = T(1) - theta2 / T(8);
  }
  return Vec4<T>(c, k * w(0), k * w(1), k * w(2));
}

// Axis-angle vector with angle in [0, pi] of a (not necessarily unit)
// quaternion. The angle is 2 atan2(|v|, |w|) after flipping q to w >= 0,
// which is well conditioned at every angle; near 0 the ratio angle / |v| is
// replaced by its limit 2 / w (derivatives stay right at the identity).
template <typename T>
Vec3<T> QuaternionToAxisAngle(const Vec4<T>& q_in) {
  using std::atan2;
  using std::sqrt;
  const Vec4<T> q = q_in(0) < T(0) ? Vec4<T>(-q_in) : q_in;
  const Vec3<T> v = q.template tail<3>();
  const T sin2 = v.squaredNorm();
  T k;
  if (sin2 > T(1e-20)) {
    const T sin_half = sqrt(sin2);
    k = T(2) * atan2(sin_half, q(0)) / sin_half;
  } else {
    k = T(2) / q(0);
  }
  return k * v;
}

// Log(R): the axis-angle vector of R with angle in [0, pi]; through the
// quaternion, which is stable near 0 and near pi (tests/so3: round trips to
// ~1e-15 within 1e-12 of both). The angle 2 atan2(|v|, w) is at most pi; the
// norm of the returned vector may exceed it by the rounding of one product
// (an ulp). At angle pi up to rounding the sign of the axis is arbitrary.
template <typename T>
Vec3<T> Log(const Mat3<T>& R) {
  return QuaternionToAxisAngle(RotationToQuaternion(R));
}

// Hamilton product p * q, both (w, x, y, z); R(p * q) = R(p) R(q).
template <typename T>
Vec4<T> QuaternionProduct(const Vec4<T>& p, const Vec4<T>& q) {
  return Vec4<T>(p(0) * q(0) - p(1) * q(1) - p(2) * q(2) - p(3) * q(3),
                 p(0) * q(1) + p(1) * q(0) + p(2) * q(3) - p(3) * q(2),
                 p(0) * q(2) - p(1) * q(3) + p(2) * q(0) + p(3) * q(1),
                 p(0) * q(3) + p(1) * q(2) - p(2) * q(1) + p(3) * q(0));
}

template <typename T>
Vec4<T> QuaternionConjugate(const Vec4<T>& q) {
  return Vec4<T>(q(0), -q(1), -q(2), -q(3));
}

// The rotation of a continuous 6D vector (a1, a2), two 3-vectors (Zhou et
// al. 2019): Gram-Schmidt, R = [b1 b2 b3] by columns with
//   b1 = a1 / |a1|,  b2 = (a2 - <b1, a2> b1) / |...|,  b3 = b1 x b2.
// Smooth wherever a1 != 0 and a2 is not parallel to a1; the inverse is
// "the first two columns of R".
template <typename T>
Mat3<T> SixDToRotation(const T* a) {
  using std::sqrt;
  const Vec3<T> a1(a[0], a[1], a[2]), a2(a[3], a[4], a[5]);
  const Vec3<T> b1 = a1 / sqrt(a1.squaredNorm());
  Vec3<T> u = a2 - b1.dot(a2) * b1;
  // A second projection restores the orthogonality that cancellation loses
  // when a2 is nearly parallel to a1 ("twice is enough"); it is zero, and
  // so is its first-order change, in exact arithmetic.
  u -= b1.dot(u) * b1;
  const Vec3<T> b2 = u / sqrt(u.squaredNorm());
  Mat3<T> R;
  R.col(0) = b1;
  R.col(1) = b2;
  R.col(2) = Hat(b1) * b2;  // b1 x b2
  return R;
}

// The special orthogonal Procrustes problem: the rotation nearest to a 3x3
// matrix M in the Frobenius norm, R* = argmax_{R in SO(3)} tr(R^T M), which is
// U diag(1, 1, det(U V^T)) V^T for M = U S V^T (the SVD head of Levinson et
// al. 2020). Solved as the unit quaternion q* maximising q^T K(M) q, since
// tr(R(q)^T M) = q^T K(M) q for unit q with the symmetric 4x4 K linear in M
// (Horn 1987): q* is K's eigenvector of the largest eigenvalue l1, with the
// canonical sign (w >= 0). The 4x9 Jacobian dq*/dM (M row-major), when
// asked for, is first-order eigenvector perturbation:
//   dq* = sum_{k > 1} v_k (v_k^T dK q*) / (l1 - l_k),
// unbounded as the eigenvalue gap l1 - l2 closes (M of rank <= 1, or with
// two equal smallest singular values of the wrong determinant sign); gaps
// below 1e-12 |K| are clamped there. double only.
Vec4<double> ProcrustesQuaternion(
    const Mat3<double>& M, Eigen::Matrix<double, 4, 9>* jacobian = nullptr);

// Projects a 3x3 matrix to the nearest rotation (Frobenius norm):
// R(ProcrustesQuaternion(m)); for tools that read rotations from text files.
Mat3<double> ProjectToRotation(const Mat3<double>& m);

// True when R^T R = I and det R = 1 within tol (entry-wise).
bool IsRotation(const Mat3<double>& R, double tol = 1e-6);

}  // namespace posereg::so3

#endif  // POSEREG_SRC_SO3_ROTATION_H_
