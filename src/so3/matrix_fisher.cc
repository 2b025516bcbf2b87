#include "src/so3/matrix_fisher.h"

#include <Eigen/LU>   // determinant()
#include <Eigen/SVD>  // JacobiSVD
#include <algorithm>
#include <array>
#include <cmath>

namespace posereg::so3 {

namespace {

// Below this argument the power series, above it the asymptotic series: at
// 20 the asymptotic terms fall to 1e-17 of the sum before they diverge, and
// the series' positive terms need about 60 terms.
constexpr double kBesselSeriesLimit = 20.0;

// exp(-x) I0(x) and exp(-x) I1(x) for x >= 0, computed together.
void ScaledBesselPair(double x, double* i0, double* i1) {
  if (x < kBesselSeriesLimit) {
    // I0(x) = sum_k t_k, I1(x) = sum_k t_k (x/2) / (k + 1) with
    // t_k = (x^2/4)^k / (k!)^2: positive terms.
    const double quarter_x2 = 0.25 * x * x, half_x = 0.5 * x;
    double term = 1.0, sum0 = 1.0, sum1 = half_x;
    for (int k = 1; k < 200; ++k) {
      term *= quarter_x2 / (static_cast<double>(k) * k);
      sum0 += term;
      sum1 += term * half_x / (k + 1);
      if (term < 1e-17 * sum0) break;
    }
    const double scale = std::exp(-x);
    *i0 = sum0 * scale;
    *i1 = sum1 * scale;
    return;
  }
  // I_nu(x) ~ e^x / sqrt(2 pi x) sum_k (-1)^k a_k(nu) / x^k with
  // a_k(nu) = prod_{j=1..k} (4 nu^2 - (2j - 1)^2) / (k! 8^k); each series
  // stopped at its smallest term (they are asymptotic).
  double sums[2];
  for (int nu = 0; nu < 2; ++nu) {
    const double mu = 4.0 * nu * nu;
    double term = 1.0, sum = 1.0;
    for (int k = 1; k < 60; ++k) {
      const double odd = 2.0 * k - 1.0;
      const double next = -term * (mu - odd * odd) / (8.0 * k * x);
      if (std::abs(next) >= std::abs(term)) break;
      term = next;
      sum += term;
      if (std::abs(term) < 1e-17 * std::abs(sum)) break;
    }
    sums[nu] = sum;
  }
  const double scale = 1.0 / std::sqrt(2.0 * kPi * x);
  *i0 = sums[0] * scale;
  *i1 = sums[1] * scale;
}

// Gauss-Legendre nodes and weights on [-1, 1], by Newton's method on P_n.
struct GaussLegendre {
  static constexpr int kNodes = 12;
  std::array<double, kNodes> nodes{}, weights{};
  GaussLegendre() {
    for (int i = 0; i < kNodes; ++i) {
      double x = std::cos(kPi * (i + 0.75) / (kNodes + 0.5));
      double derivative = 0;
      for (int iteration = 0; iteration < 100; ++iteration) {
        double p0 = 1, p1 = x;  // P_0, P_1; recurrence up to P_n
        for (int k = 2; k <= kNodes; ++k) {
          const double p2 = ((2.0 * k - 1) * x * p1 - (k - 1.0) * p0) / k;
          p0 = p1;
          p1 = p2;
        }
        derivative = kNodes * (x * p1 - p0) / (x * x - 1);
        const double step = p1 / derivative;
        x -= step;
        if (std::abs(step) < 1e-16) break;
      }
      nodes[i] = x;
      weights[i] = 2 / ((1 - x * x) * derivative * derivative);
    }
  }
};

const GaussLegendre& Rule() {
  static const GaussLegendre rule;
  return rule;
}

}  // namespace

double ScaledBesselI0(double x) {
  double i0, i1;
  ScaledBesselPair(std::abs(x), &i0, &i1);
  return i0;
}

double ScaledBesselI1(double x) {
  double i0, i1;
  ScaledBesselPair(std::abs(x), &i0, &i1);
  return x < 0 ? -i1 : i1;
}

// GCC 12 reports JacobiSVD's fixed-size singular value storage as maybe
// uninitialised when it is copied out (a false positive: compute() writes
// all three); silenced for this function only.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
ProperSvd ComputeProperSvd(const Mat3<double>& A) {
  // Square: no QR preconditioning needed.
  const Eigen::JacobiSVD<Mat3<double>, Eigen::NoQRPreconditioner> svd(
      A, Eigen::ComputeFullU | Eigen::ComputeFullV);
  ProperSvd out;
  out.U = svd.matrixU();
  out.V = svd.matrixV();
  out.s = svd.singularValues();
  // Make U and V rotations by flipping their last columns; the product of
  // the two signs goes to s3: U diag(s) V^T is unchanged.
  const double det_u = out.U.determinant() < 0 ? -1.0 : 1.0;
  const double det_v = out.V.determinant() < 0 ? -1.0 : 1.0;
  out.U.col(2) *= det_u;
  out.V.col(2) *= det_v;
  out.s(2) *= det_u * det_v;
  return out;
}
#pragma GCC diagnostic pop

double MatrixFisherLogNormaliser(const Vec3<double>& values,
                                 Vec3<double>* gradient) {
  // c(diag(s)) is unchanged by permuting s and by flipping the signs of two
  // entries (conjugation and multiplication by signed permutation
  // rotations), so any s is first brought to the proper order
  // (|s| descending, the sign of s1 s2 s3 on the last), and the gradient is
  // mapped back.
  int order[3] = {0, 1, 2};
  std::sort(order, order + 3, [&](int i, int j) {
    return std::abs(values(i)) > std::abs(values(j));
  });
  const double product_sign =
      values(0) * values(1) * values(2) < 0 ? -1.0 : 1.0;
  Vec3<double> sign;  // s(p) = sign(p) values(order[p])
  for (int p = 0; p < 3; ++p) {
    const double entry_sign = values(order[p]) < 0 ? -1.0 : 1.0;
    sign(p) = p < 2 ? entry_sign : product_sign * entry_sign;
  }
  Vec3<double> s;
  for (int p = 0; p < 3; ++p) s(p) = sign(p) * values(order[p]);

  const double a = 0.5 * (s(0) - s(1)), b = 0.5 * (s(0) + s(1));
  const double k = s(1) + s(2);
  // Integrand features are as narrow as 1 / a, 1 / b or 1 / k near the ends
  // w = 0 and w = 2. The intervals are [0, h], [h, 2h], ..., [1/2, 1] and
  // their mirror images about w = 1, with h = 2^-(levels - 1) the last
  // halving of 1 above 1 / (s1 + 1); on each, 12 Gauss-Legendre nodes
  // integrate the integrand to about 1e-14. (Beyond w ~ 1 / a it behaves
  // like (a w)^-1/2, as if singular at w = 0; on [h, 2h] that bounds the
  // Bernstein ellipse by rho = 2 + sqrt(3), error ~ rho^-24. The fixture
  // test checks the result to 1e-9.)
  const double finest = 1.0 / (std::abs(s(0)) + 1.0);
  int levels = 1;
  while (std::ldexp(1.0, -levels) > finest && levels < 60) ++levels;

  const GaussLegendre& rule = Rule();
  // c e^-(s1+s2+s3) and its derivatives, same scale.
  double c = 0, dc1 = 0, dc2 = 0, dc3 = 0;
  auto integrate = [&](double lo, double hi) {
    // The integrand is at most exp(-k lo) / 2 here, and the integral at
    // least about I0e(2 b) / (2 (k + 1)): past k lo = 60 an interval adds
    // less than 1e-20 of it.
    if (k * lo > 60) return;
    const double half = 0.5 * (hi - lo), mid = 0.5 * (hi + lo);
    for (int n = 0; n < GaussLegendre::kNodes; ++n) {
      const double w = mid + half * rule.nodes[n];
      const double u = 1.0 - w;
      const double weight = half * rule.weights[n] * 0.5 * std::exp(-k * w);
      double i0a, i1a, i0b, i1b;
      ScaledBesselPair(a * w, &i0a, &i1a);
      ScaledBesselPair(b * (2.0 - w), &i0b, &i1b);
      c += weight * i0a * i0b;
      if (gradient != nullptr) {
        // d/ds1 and d/ds2 of I0(a (1 - u)) I0(b (1 + u)) through
        // da/ds1 = 1/2, da/ds2 = -1/2, db/ds1 = db/ds2 = 1/2 and I0' = I1;
        // d/ds3 brings down u.
        const double from_a = 0.5 * w * i1a * i0b;
        const double from_b = 0.5 * (2.0 - w) * i0a * i1b;
        dc1 += weight * (from_a + from_b);
        dc2 += weight * (from_b - from_a);
        dc3 += weight * u * i0a * i0b;
      }
    }
  };
  const double h = std::ldexp(1.0, -(levels - 1));
  integrate(0.0, h);
  integrate(2.0 - h, 2.0);
  for (double lo = h; lo < 1.0; lo *= 2) {
    integrate(lo, 2 * lo);
    integrate(2.0 - 2 * lo, 2.0 - lo);
  }
  if (gradient != nullptr) {
    const Vec3<double> proper_gradient = Vec3<double>(dc1, dc2, dc3) / c;
    for (int p = 0; p < 3; ++p)
      (*gradient)(order[p]) = sign(p) * proper_gradient(p);
  }
  return s.sum() + std::log(c);
}

double MatrixFisherLogDensity(const Mat3<double>& A, const Mat3<double>& R) {
  return (A.cwiseProduct(R)).sum() -
         MatrixFisherLogNormaliser(ComputeProperSvd(A).s);
}

double MatrixFisherNegativeLogLikelihood(const Mat3<double>& A,
                                         const Mat3<double>& R,
                                         Mat3<double>* gradient) {
  const ProperSvd svd = ComputeProperSvd(A);
  Vec3<double> d_log_c;
  const double log_c =
      MatrixFisherLogNormaliser(svd.s, gradient ? &d_log_c : nullptr);
  if (gradient != nullptr) {
    *gradient = svd.U * d_log_c.asDiagonal() * svd.V.transpose() - R;
  }
  return log_c - A.cwiseProduct(R).sum();
}

MatrixFisherSampler::MatrixFisherSampler(const Mat3<double>& A)
    : svd_(ComputeProperSvd(A)) {
  const Vec3<double>& s = svd_.s;
  m_ = Vec4<double>(0.0, 2 * (s(1) + s(2)), 2 * (s(0) + s(2)),
                    2 * (s(0) + s(1)))
           .cwiseMax(0.0);  // >= 0 up to rounding when s2 = -s3
  // sum_i 1 / (b + 2 m_i) - 1 decreases in b; >= 0 at b = 1 (the term of
  // m_0 = 0 is 1 / b), <= 0 at b = 4. Bisection to rounding.
  double lo = 1.0, hi = 4.0;
  for (int iteration = 0; iteration < 200 && hi - lo > 1e-15; ++iteration) {
    const double mid = 0.5 * (lo + hi);
    double sum = 0;
    for (int i = 0; i < 4; ++i) sum += 1.0 / (mid + 2.0 * m_(i));
    (sum > 1.0 ? lo : hi) = mid;
  }
  b_ = 0.5 * (lo + hi);
  for (int i = 0; i < 4; ++i)
    sigma_(i) = 1.0 / std::sqrt(1.0 + 2.0 * m_(i) / b_);
  log_h_max_ = -0.5 * (4.0 - b_) + 2.0 * std::log(4.0 / b_);
}

}  // namespace posereg::so3
