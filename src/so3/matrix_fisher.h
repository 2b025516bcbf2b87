// The matrix Fisher distribution on SO(3) (Downs 1972; as a network output,
// Mohlin, Sullivan and Bianchi 2020): for a 3x3 parameter A,
//   p(R | A) = exp(tr(A^T R)) / c(A)
// with respect to the Haar measure normalised to total mass 1 (A = 0 is the
// uniform distribution, c(0) = 1).
//
// With the proper SVD A = U diag(s) V^T (U, V rotations, s1 >= s2 >= |s3|,
// s3 carrying the sign of det A), c(A) = c(diag(s)) and, by Lee's one-
// dimensional form (T. Lee, "Bayesian attitude estimation with the matrix
// Fisher distributions on SO(3)", IEEE TAC 2018),
//   c(s) = int_{-1}^{1} 1/2 I0(a (1 - u)) I0(b (1 + u)) exp(s3 u) du,
//   a = (s1 - s2) / 2,  b = (s1 + s2) / 2,
// with I0 the modified Bessel function. The mode is U V^T (the rotation
// nearest to A: the SVD head's decoding); s is the concentration about it
// (s2 + s3 about the first axis of V, s1 + s3 the second, s1 + s2 the
// third).
//
// Sampling uses the distribution's quaternion form: Q = U^T R V has density
// proportional to exp(tr(diag(s) Q)) = exp(q^T B q) for Q = R(q), with
// B = diag(s1 + s2 + s3, s1 - s2 - s3, s2 - s1 - s3, s3 - s1 - s2) in
// (w, x, y, z) order: a Bingham distribution on the unit 3-sphere, drawn by
// rejection from an angular central Gaussian envelope (Kent, Ganeiber and
// Mardia 2013; the bound is derived in MatrixFisherSampler).
#ifndef POSEREG_SRC_SO3_MATRIX_FISHER_H_
#define POSEREG_SRC_SO3_MATRIX_FISHER_H_

#include <Eigen/Core>
#include <cmath>

#include "src/so3/rotation.h"

namespace posereg::so3 {

// exp(-|x|) I0(x) and exp(-|x|) I1(x) (I1 odd): finite for every x. Power
// series below |x| = 20, the large-argument asymptotic series above, each
// summed to double rounding.
double ScaledBesselI0(double x);
double ScaledBesselI1(double x);

// A = U diag(s) V^T with U, V in SO(3), s1 >= s2 >= |s3|.
struct ProperSvd {
  Mat3<double> U = Mat3<double>::Identity();
  Mat3<double> V = Mat3<double>::Identity();
  Vec3<double> s = Vec3<double>::Zero();
};
ProperSvd ComputeProperSvd(const Mat3<double>& A);

// log c(diag(s)) and, when `gradient` is not null, d log c / ds. Any s is
// accepted (c is symmetric: it is first brought to the proper order
// s1 >= s2 >= |s3|). The integral above is written as
//   c = exp(s1 + s2 + s3) int_0^2 1/2 I0e(a w) I0e(b (2 - w)) exp(-(s2 + s3) w)
//   dw
// (w = 1 - u, I0e the scaled Bessel function), so nothing overflows, and
// integrated by Gauss-Legendre on intervals that halve towards both ends,
// down to the integrand's narrowest scale 1 / (s1 + 1): relative error near
// double rounding for every s (tests/so3/matrix_fisher_test.cc, against an
// independent integration over SO(3)).
double MatrixFisherLogNormaliser(const Vec3<double>& s,
                                 Vec3<double>* gradient = nullptr);

// log p(R | A) = tr(A^T R) - log c(A): 0 everywhere for the uniform A = 0.
double MatrixFisherLogDensity(const Mat3<double>& A, const Mat3<double>& R);

// The negative log-likelihood -log p(R | A) and, when `gradient` is not
// null, its derivative with respect to A:
//   d/dA [log c(A) - tr(A^T R)] = U diag(d log c / ds) V^T - R,
// which holds at repeated singular values too (log c is a smooth function of
// A, symmetric in its singular values).
double MatrixFisherNegativeLogLikelihood(const Mat3<double>& A,
                                         const Mat3<double>& R,
                                         Mat3<double>* gradient = nullptr);

// The distribution's mode U V^T.
inline Mat3<double> MatrixFisherMode(const ProperSvd& svd) {
  return svd.U * svd.V.transpose();
}

// Draws rotations from p(R | A). `Generator` has Uniform() in [0, 1) and
// Normal() (standard normal), e.g. util::Random.
//
// Rejection from an angular central Gaussian (ACG). The target on the unit
// 3-sphere is f(x) = exp(-x^T M x) with M = tr(s) I - B = diag(0, 2 (s2 +
// s3), 2 (s1 + s3), 2 (s1 + s2)) >= 0. The ACG density is proportional to
// (x^T W x)^-2 with W = I + 2 M / b; on the sphere x^T W x = 1 + 2 z / b with
// z = x^T M x, so f / ACG = h(z) = exp(-z) (1 + 2 z / b)^2, whose maximum
// over z >= 0 is at 1 + 2 z / b = 4 / b: h* = exp(-(4 - b) / 2) (4 / b)^2.
// A draw x = y / |y|, y ~ N(0, W^-1), is accepted with probability h(z) / h*.
// b in [1, 4] is the root of sum_i 1 / (b + 2 m_i) = 1, which maximises the
// acceptance rate (Kent et al.); b = 4 and every draw accepted at M = 0.
class MatrixFisherSampler {
 public:
  explicit MatrixFisherSampler(const Mat3<double>& A);

  template <typename Generator>
  Mat3<double> Draw(Generator* generator) const {
    while (true) {
      Vec4<double> x;
      for (int i = 0; i < 4; ++i) x(i) = generator->Normal() * sigma_(i);
      const double norm2 = x.squaredNorm();
      if (!(norm2 > 0)) continue;
      x /= std::sqrt(norm2);
      const double z = x.cwiseAbs2().dot(m_);
      const double log_h = -z + 2.0 * std::log1p(2.0 * z / b_);
      if (std::log(1.0 - generator->Uniform()) <= log_h - log_h_max_) {
        return svd_.U * QuaternionToRotation(x) * svd_.V.transpose();
      }
    }
  }

  const ProperSvd& svd() const { return svd_; }

 private:
  ProperSvd svd_;
  Vec4<double> m_;      // M's diagonal
  Vec4<double> sigma_;  // standard deviations of y: W^-1/2
  double b_ = 4;
  double log_h_max_ = 0;
};

}  // namespace posereg::so3

#endif  // POSEREG_SRC_SO3_MATRIX_FISHER_H_
