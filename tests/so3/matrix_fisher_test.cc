// The matrix Fisher distribution (src/so3/matrix_fisher.h): the scaled
// Bessel functions against the standard library's, the normalising constant
// and its gradient against an independent integration over SO(3) (fixture
// tests/fixtures/so3/matrix_fisher.csv, tools/make_matrix_fisher_fixtures.py),
// the negative log-likelihood's gradient against central differences, and
// the sampler's moments against the normaliser's gradient.
#include "src/so3/matrix_fisher.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <random>
#include <vector>

#include "src/so3/rotation.h"
#include "src/util/random.h"
#include "tests/so3/so3_test_util.h"

namespace posereg::so3 {
namespace {

using testing::CsvTable;
using testing::Mat3d;
using testing::RandomRotation;
using testing::ReadSo3Fixture;
using testing::Vec3d;

TEST(ScaledBesselTest, MatchesTheStandardLibrary) {
  for (double x : {0.0, 1e-9, 1e-3, 0.5, 1.0, 3.0, 7.5, 12.0, 19.999, 20.0,
                   20.001, 35.0, 80.0, 200.0, 500.0, 700.0}) {
    SCOPED_TRACE(x);
    const double i0 = std::cyl_bessel_i(0.0, x) * std::exp(-x);
    const double i1 = std::cyl_bessel_i(1.0, x) * std::exp(-x);
    EXPECT_NEAR(ScaledBesselI0(x), i0, 2e-14 * i0);
    EXPECT_NEAR(ScaledBesselI1(x), i1, 2e-14 * i1 + 1e-300);
    // Even and odd.
    EXPECT_EQ(ScaledBesselI0(-x), ScaledBesselI0(x));
    EXPECT_EQ(ScaledBesselI1(-x), -ScaledBesselI1(x));
  }
  // Far beyond exp's range the scaled values stay finite:
  // I0e(x) ~ 1 / sqrt(2 pi x).
  EXPECT_NEAR(ScaledBesselI0(1e6) * std::sqrt(2 * kPi * 1e6), 1.0, 1e-6);
}

TEST(ProperSvdTest, RotationsAndSignedValuesReproduceTheMatrix) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 200; ++trial) {
    Mat3d A;
    for (int i = 0; i < 9; ++i) A(i / 3, i % 3) = 10 * normal(rng);
    const ProperSvd svd = ComputeProperSvd(A);
    EXPECT_TRUE(IsRotation(svd.U, 1e-12));
    EXPECT_TRUE(IsRotation(svd.V, 1e-12));
    EXPECT_GE(svd.s(0), svd.s(1));
    EXPECT_GE(svd.s(1), std::abs(svd.s(2)));
    EXPECT_EQ(svd.s(2) < 0, A.determinant() < 0);
    EXPECT_LT((svd.U * svd.s.asDiagonal() * svd.V.transpose() - A)
                  .cwiseAbs()
                  .maxCoeff(),
              1e-12 * 10 * 3);
    // The mode is the rotation nearest to A (the SVD head's decoding).
    EXPECT_LT(
        (MatrixFisherMode(svd) - ProjectToRotation(A)).cwiseAbs().maxCoeff(),
        1e-9);
  }
}

// The fixture's integration and ours use unrelated methods; scipy's
// quad_vec was asked for a relative error of 1e-12 on c, so log c agrees to
// about 1e-11 in absolute terms, and d log c / ds (a ratio of two such
// integrals) to about 1e-11 as well. Tolerances 1e-9 leave room for the
// fixture's quadrature.
constexpr double kLogNormaliserTolerance = 1e-9;
constexpr double kGradientTolerance = 1e-9;

TEST(MatrixFisherNormaliserTest, MatchesIntegrationOverSo3) {
  const CsvTable table = ReadSo3Fixture("matrix_fisher.csv");
  ASSERT_GE(table.rows.size(), 15u);
  const int s1 = table.Column("s1"), log_c = table.Column("log_c"),
            d1 = table.Column("dlogc_ds1");
  double largest = 0;
  for (size_t r = 0; r < table.rows.size(); ++r) {
    const std::vector<double>& row = table.rows[r];
    const Vec3d s(row[s1], row[s1 + 1], row[s1 + 2]);
    SCOPED_TRACE(::testing::Message() << "s = " << s.transpose());
    largest = std::max(largest, s(0));
    Vec3d gradient;
    EXPECT_NEAR(MatrixFisherLogNormaliser(s, &gradient), row[log_c],
                kLogNormaliserTolerance);
    for (int i = 0; i < 3; ++i)
      EXPECT_NEAR(gradient(i), row[d1 + i], kGradientTolerance) << i;
  }
  EXPECT_GE(largest, 400.0);  // the rows reach peaked distributions
}

TEST(MatrixFisherNormaliserTest, UniformAndLimits) {
  Vec3d gradient;
  EXPECT_NEAR(MatrixFisherLogNormaliser(Vec3d::Zero(), &gradient), 0.0, 1e-15);
  EXPECT_LT(gradient.norm(), 1e-15);  // E[Q_ii] = 0 up to rounding
  // Near uniform, log c = |s|^2 / 6 + O(|s|^3) (E[Q_ii Q_jj] = delta_ij / 3
  // under the uniform distribution), so d log c / ds = s / 3 + O(|s|^2);
  // at |s| ~ 1e-6 the remainders are ~1e-18 and ~1e-12.
  const Vec3d small(2e-6, 1e-6, -5e-7);
  EXPECT_NEAR(MatrixFisherLogNormaliser(small, &gradient),
              small.squaredNorm() / 6, 1e-15);
  EXPECT_LT((gradient - small / 3).cwiseAbs().maxCoeff(), 1e-11);
  // Very peaked: Q = Exp(v) with v_i ~ N(0, 1 / k_i) about the mode,
  // k = (s2 + s3, s1 + s3, s1 + s2), so d log c / ds_i = E[Q_ii] tends to
  // 1 - sum_{j != i} 1 / (2 k_j) (Laplace's method; error O(1 / k^2)).
  const Vec3d peaked(20000, 15000, 10000);
  const Vec3d k(peaked(1) + peaked(2), peaked(0) + peaked(2),
                peaked(0) + peaked(1));
  MatrixFisherLogNormaliser(peaked, &gradient);
  for (int i = 0; i < 3; ++i) {
    double expected = 1;
    for (int j = 0; j < 3; ++j) {
      if (j != i) expected -= 0.5 / k(j);
    }
    EXPECT_NEAR(gradient(i), expected, 1e-8) << i;
  }
  EXPECT_TRUE(std::isfinite(MatrixFisherLogNormaliser(Vec3d(1e7, 1e7, 1e7))));
}

TEST(MatrixFisherNormaliserTest, GradientMatchesCentralDifferences) {
  for (const Vec3d& s :
       {Vec3d(0.3, 0.2, 0.1), Vec3d(2, 1, -0.5), Vec3d(5, 5, 5),
        Vec3d(10, 3, 0), Vec3d(40, 30, -20), Vec3d(300, 100, 50)}) {
    SCOPED_TRACE(::testing::Message() << "s = " << s.transpose());
    Vec3d gradient;
    MatrixFisherLogNormaliser(s, &gradient);
    for (int i = 0; i < 3; ++i) {
      const double h = 1e-5 * (1 + s.cwiseAbs().maxCoeff());
      Vec3d plus = s, minus = s;
      plus(i) += h;
      minus(i) -= h;
      // Steps may leave the proper order (5, 5, 5): the normaliser
      // accepts any s.
      const double numeric =
          (MatrixFisherLogNormaliser(plus) - MatrixFisherLogNormaliser(minus)) /
          (2 * h);
      EXPECT_NEAR(gradient(i), numeric, 1e-7) << i;
    }
  }
}

// d NLL / dA against central differences on A itself (the SVD is taken
// again at every perturbed A), including the degenerate cases: A near 0
// (uniform), repeated singular values, det A < 0, s3 = 0, and a peaked A.
TEST(MatrixFisherNllTest, GradientMatchesCentralDifferences) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> normal;
  const Mat3d R0 = RandomRotation(rng), R1 = RandomRotation(rng);
  Mat3d general;
  for (int i = 0; i < 9; ++i) general(i / 3, i % 3) = 3 * normal(rng);
  Mat3d reflected = general;
  reflected.col(0) *= -1;  // det < 0
  Mat3d rank_two = R0 * Vec3d(8, 3, 0).asDiagonal() * R1.transpose();
  std::vector<Mat3d> cases = {
      general,
      reflected,
      1e-6 * general,                               // near uniform
      Mat3d::Zero(),                                // uniform
      5 * R0,                                       // s1 = s2 = s3
      R0 * Vec3d(6, 6, 2).asDiagonal() * R1,        // s1 = s2
      R0 * Vec3d(6, 2, -2).asDiagonal() * R1,       // s2 = -s3
      rank_two,                                     // s3 = 0
      R0 * Vec3d(400, 300, 250).asDiagonal() * R1,  // peaked
  };
  for (size_t c = 0; c < cases.size(); ++c) {
    SCOPED_TRACE(::testing::Message() << "case " << c);
    const Mat3d& A = cases[c];
    const Mat3d R = RandomRotation(rng);
    Mat3d gradient;
    const double nll = MatrixFisherNegativeLogLikelihood(A, R, &gradient);
    EXPECT_NEAR(nll, -MatrixFisherLogDensity(A, R),
                1e-12 * (1 + std::abs(nll)));
    const double h = 1e-6 * (1 + A.cwiseAbs().maxCoeff());
    for (int i = 0; i < 9; ++i) {
      Mat3d plus = A, minus = A;
      plus(i / 3, i % 3) += h;
      minus(i / 3, i % 3) -= h;
      const double numeric = (MatrixFisherNegativeLogLikelihood(plus, R) -
                              MatrixFisherNegativeLogLikelihood(minus, R)) /
                             (2 * h);
      EXPECT_NEAR(gradient(i / 3, i % 3), numeric,
                  1e-6 * (1 + std::abs(numeric)))
          << "entry " << i;
    }
  }
}

// E[U^T R V] = diag(d log c / ds) under p(R | A): the sampler's first
// moments against the normaliser's gradient (itself checked against the
// SO(3) integration above), within 5 standard errors of the Monte Carlo
// mean; and every draw is a rotation.
TEST(MatrixFisherSamplerTest, MomentsMatchTheNormaliserGradient) {
  std::mt19937_64 rng(3);
  const Mat3d U = RandomRotation(rng), V = RandomRotation(rng);
  for (const Vec3d& s :
       {Vec3d::Zero().eval(), Vec3d(0.5, 0.2, -0.1), Vec3d(4, 2, 1),
        Vec3d(30, 30, -30), Vec3d(100, 60, 20), Vec3d(2000, 1500, 1000)}) {
    SCOPED_TRACE(::testing::Message() << "s = " << s.transpose());
    const Mat3d A = U * s.asDiagonal() * V.transpose();
    const MatrixFisherSampler sampler(A);
    Vec3d expected;
    MatrixFisherLogNormaliser(sampler.svd().s, &expected);
    const int n = 20000;
    util::Random generator(17);
    Vec3d sum = Vec3d::Zero(), sum_sq = Vec3d::Zero();
    for (int i = 0; i < n; ++i) {
      const Mat3d R = sampler.Draw(&generator);
      ASSERT_TRUE(IsRotation(R, 1e-9));
      const Mat3d Q = sampler.svd().U.transpose() * R * sampler.svd().V;
      const Vec3d d = Q.diagonal();
      sum += d;
      sum_sq += d.cwiseAbs2();
    }
    const Vec3d mean = sum / n;
    for (int i = 0; i < 3; ++i) {
      const double sd =
          std::sqrt(std::max(sum_sq(i) / n - mean(i) * mean(i), 0.0) / n);
      EXPECT_NEAR(mean(i), expected(i), 5 * sd + 1e-12) << i;
    }
  }
}

}  // namespace
}  // namespace posereg::so3
