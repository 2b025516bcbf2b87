#include "src/so3/rotation.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>  // determinant()
#include <algorithm>

namespace posereg::so3 {

namespace {

// K(M) with tr(R(q)^T M) = q^T K(M) q for unit q = (w, x, y, z): expanding
// R(q)'s quadratic entries, the diagonal collects +-M_ii and the
// off-diagonal entries the sums and differences of M's mirrored entries.
Eigen::Matrix4d ProcrustesMatrix(const Mat3<double>& M) {
  Eigen::Matrix4d K;
  K(0, 0) = M(0, 0) + M(1, 1) + M(2, 2);
  K(1, 1) = M(0, 0) - M(1, 1) - M(2, 2);
  K(2, 2) = -M(0, 0) + M(1, 1) - M(2, 2);
  K(3, 3) = -M(0, 0) - M(1, 1) + M(2, 2);
  K(0, 1) = K(1, 0) = M(2, 1) - M(1, 2);
  K(0, 2) = K(2, 0) = M(0, 2) - M(2, 0);
  K(0, 3) = K(3, 0) = M(1, 0) - M(0, 1);
  K(1, 2) = K(2, 1) = M(0, 1) + M(1, 0);
  K(1, 3) = K(3, 1) = M(0, 2) + M(2, 0);
  K(2, 3) = K(3, 2) = M(1, 2) + M(2, 1);
  return K;
}

}  // namespace

Vec4<double> ProcrustesQuaternion(const Mat3<double>& M,
                                  Eigen::Matrix<double, 4, 9>* jacobian) {
  const Eigen::Matrix4d K = ProcrustesMatrix(M);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> eigen(K);
  const Eigen::Vector4d& values = eigen.eigenvalues();  // ascending
  const Eigen::Matrix4d& vectors = eigen.eigenvectors();
  // An eigenvector's sign is arbitrary: the canonical one is returned, and
  // the Jacobian below, linear in q*, is that of the returned sign.
  const Vec4<double> q = CanonicalQuaternion(Vec4<double>(vectors.col(3)));
  if (jacobian != nullptr) {
    const double min_gap = 1e-12 * std::max(1.0, values.cwiseAbs().maxCoeff());
    // u_k = v_k / (l1 - l_k) for the three other eigenvectors; then
    // dq*/dM_ij = sum_k u_k (v_k^T K(E_ij) q*).
    Eigen::Matrix<double, 4, 3> u;
    for (int k = 0; k < 3; ++k) {
      u.col(k) = vectors.col(k) / std::max(values(3) - values(k), min_gap);
    }
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        Mat3<double> unit = Mat3<double>::Zero();
        unit(i, j) = 1.0;
        const Eigen::Vector4d dK_q = ProcrustesMatrix(unit) * q;
        Eigen::Vector4d column = Eigen::Vector4d::Zero();
        for (int k = 0; k < 3; ++k) {
          column += u.col(k) * vectors.col(k).dot(dK_q);
        }
        // v_k enters twice (v_k v_k^T): its sign cancels.
        jacobian->col(3 * i + j) = column;
      }
    }
  }
  return q;
}

Mat3<double> ProjectToRotation(const Mat3<double>& m) {
  return QuaternionToRotation(ProcrustesQuaternion(m));
}

bool IsRotation(const Mat3<double>& R, double tol) {
  if (!R.allFinite()) return false;
  const double orth =
      (R.transpose() * R - Mat3<double>::Identity()).cwiseAbs().maxCoeff();
  return orth <= tol && std::abs(R.determinant() - 1.0) <= tol;
}

}  // namespace posereg::so3
