#include "src/eval/metrics.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"

namespace posereg::eval {
namespace {

using so3::DegToRad;
using so3::Mat3;

Mat3<double> ViewDeg(double a, double e, double t) {
  return so3::ViewpointToRotation(DegToRad(a), DegToRad(e), DegToRad(t));
}

TEST(MedianTest, OddCountIsTheMiddleValue) {
  EXPECT_DOUBLE_EQ(Median({5.0, 1.0, 3.0}), 3.0);
  EXPECT_DOUBLE_EQ(Median({9.0}), 9.0);
  EXPECT_DOUBLE_EQ(Median({7.0, 2.0, 40.0, 1.0, 3.0}), 3.0);
}

TEST(MedianTest, EvenCountIsTheMeanOfTheTwoMiddleValues) {
  EXPECT_DOUBLE_EQ(Median({4.0, 1.0}), 2.5);
  // Sorted: 1 2 | 10 100 -> (2 + 10) / 2.
  EXPECT_DOUBLE_EQ(Median({100.0, 2.0, 10.0, 1.0}), 6.0);
  // Repeated middle values.
  EXPECT_DOUBLE_EQ(Median({3.0, 3.0, 1.0, 8.0, 3.0, 9.0}), 3.0);
}

TEST(MedianTest, EmptyIsNaN) { EXPECT_TRUE(std::isnan(Median({}))); }

TEST(ErrorsByCategoryTest, GroupsByClassInGroundTruthOrder) {
  EvalReport report;
  report.samples = {
      {"a", 2, 5.0}, {"b", 0, 1.0}, {"c", 2, 7.0}, {"d", 11, 3.0}};
  const std::vector<std::vector<double>> errors = ErrorsByCategory(report);
  ASSERT_EQ(errors.size(), static_cast<size_t>(kNumCategories));
  EXPECT_EQ(errors[0], std::vector<double>({1.0}));
  EXPECT_EQ(errors[2], std::vector<double>({5.0, 7.0}));
  EXPECT_EQ(errors[11], std::vector<double>({3.0}));
  EXPECT_TRUE(errors[1].empty());
  // The mean of the present categories' medians, as the report's own.
  EXPECT_DOUBLE_EQ(MeanMedianError(errors), (1.0 + 6.0 + 3.0) / 3);
}

TEST(CategoryMetricsTest, HandComputedAccuracyWithBoundaryAtThirty) {
  // 30 counts as correct (<=), 30.0001 does not.
  const CategoryMetrics m =
      ComputeCategoryMetrics({30.0, 29.0, 30.0001, 90.0, 1.0});
  EXPECT_EQ(m.count, 5);
  EXPECT_DOUBLE_EQ(m.median_error_deg, 30.0);
  EXPECT_DOUBLE_EQ(m.accuracy, 3.0 / 5.0);
}

TEST(CategoryMetricsTest, HandComputedFineAccuracyWithBoundaryAtTen) {
  // 10 counts (<=), 10.0001 does not.
  const CategoryMetrics m =
      ComputeCategoryMetrics({10.0, 9.0, 10.0001, 90.0, 1.0, 25.0});
  EXPECT_DOUBLE_EQ(m.accuracy_pi18, 3.0 / 6.0);
  EXPECT_DOUBLE_EQ(m.accuracy, 5.0 / 6.0);
}

TEST(CategoryMetricsTest, EvenCount) {
  const CategoryMetrics m = ComputeCategoryMetrics({10.0, 50.0, 20.0, 31.0});
  EXPECT_EQ(m.count, 4);
  EXPECT_DOUBLE_EQ(m.median_error_deg, 25.5);
  EXPECT_DOUBLE_EQ(m.accuracy, 0.5);
}

TEST(GeodesicErrorTest, AzimuthDifferenceAtZeroElevationIsThatAngle) {
  // With e = 0 and t = 0, R = Rx(-pi/2) Rz(-a): R1^T R2 = Rz(a1 - a2), a
  // rotation by |a1 - a2| about z.
  EXPECT_NEAR(GeodesicErrorDegrees(ViewDeg(10, 0, 0), ViewDeg(55, 0, 0)), 45.0,
              1e-12);
  // Theta alone: R1^T R2 = Rz(-a)^T Rx^T Rz(t2 - t1) Rx Rz(-a), angle |dt|.
  EXPECT_NEAR(GeodesicErrorDegrees(ViewDeg(70, 20, -5), ViewDeg(70, 20, 15)),
              20.0, 1e-12);
  // Elevation alone, at a = 0: angle |de|.
  EXPECT_NEAR(GeodesicErrorDegrees(ViewDeg(0, -10, 0), ViewDeg(0, 25, 0)), 35.0,
              1e-12);
  // Opposite azimuths: 180 degrees.
  EXPECT_NEAR(GeodesicErrorDegrees(ViewDeg(0, 0, 0), ViewDeg(180, 0, 0)), 180.0,
              1e-9);
}

TEST(GeodesicErrorTest, MatchesTheFrobeniusFormulaNotTheTwoNorm) {
  // ||log(R1^T R2)||_F / sqrt(2): for a rotation by 40 degrees the log is
  // the skew matrix of a 40-degree axis-angle vector, whose Frobenius norm is
  // sqrt(2) * 40 degrees (in radians). The 2-norm variant would report
  // 40 / sqrt(2).
  const Mat3<double> R1 = ViewDeg(123, 17, -33);
  const Mat3<double> R2 =
      R1 * so3::Exp(so3::Vec3<double>(so3::Vec3<double>(1, 2, 2).normalized() *
                                      DegToRad(40)));
  EXPECT_NEAR(GeodesicErrorDegrees(R1, R2), 40.0, 1e-10);
}

TEST(GeodesicErrorTest, ExactThirtyDegreeViewpointsCountAsCorrect) {
  // Whole-degree viewpoints 30 degrees apart: the computed error is 30 up to
  // rounding and must land on the correct side of the threshold.
  for (double a : {0.0, 17.0, 200.0, 330.0}) {
    const double err =
        GeodesicErrorDegrees(ViewDeg(a, 0, 0), ViewDeg(a + 30, 0, 0));
    EXPECT_NEAR(err, 30.0, 1e-10);
    EXPECT_TRUE(WithinAccuracyThreshold(err)) << err;
  }
  EXPECT_FALSE(WithinAccuracyThreshold(30.0 + 1e-6));
  EXPECT_TRUE(WithinAccuracyThreshold(30.0));
}

PoseGroundTruth Gt(const std::string& id, int cls, const Mat3<double>& R) {
  PoseGroundTruth g;
  g.sample_id = id;
  g.class_id = cls;
  g.rotation = R;
  return g;
}

PosePrediction Pred(const std::string& id, int cls, const Mat3<double>& R) {
  PosePrediction p;
  p.sample_id = id;
  p.class_id = cls;
  p.rotation = R;
  return p;
}

TEST(EvaluatePredictionsTest, HandComputedPerCategoryAndMeans) {
  // Class 0: errors 10, 20, 40 (azimuth offsets) -> MedErr 20, Acc 2/3.
  // Class 5: errors 5, 35 -> MedErr 20, Acc 1/2.
  // Class 11: error 30 exactly -> MedErr 30, Acc 1.
  std::vector<PoseGroundTruth> gt = {
      Gt("a", 0, ViewDeg(0, 0, 0)),   Gt("b", 0, ViewDeg(100, 0, 0)),
      Gt("c", 0, ViewDeg(200, 0, 0)), Gt("d", 5, ViewDeg(10, 0, 0)),
      Gt("e", 5, ViewDeg(300, 0, 0)), Gt("f", 11, ViewDeg(40, 0, 0))};
  // Stored in another order than the ground truth: matched by id.
  std::vector<PosePrediction> pred = {
      Pred("f", 11, ViewDeg(70, 0, 0)), Pred("c", 0, ViewDeg(240, 0, 0)),
      Pred("a", 0, ViewDeg(10, 0, 0)),  Pred("b", 0, ViewDeg(80, 0, 0)),
      Pred("e", 5, ViewDeg(265, 0, 0)), Pred("d", 5, ViewDeg(15, 0, 0))};
  ASSERT_FALSE(CheckPredictionsMatch(pred, gt).has_value());
  const EvalReport report = EvaluatePredictions(pred, gt);
  ASSERT_EQ(report.samples.size(), 6u);
  EXPECT_EQ(report.samples[0].sample_id, "a");
  EXPECT_NEAR(report.samples[0].error_deg, 10.0, 1e-9);
  EXPECT_NEAR(report.samples[1].error_deg, 20.0, 1e-9);
  EXPECT_NEAR(report.samples[2].error_deg, 40.0, 1e-9);
  EXPECT_NEAR(report.samples[4].error_deg, 35.0, 1e-9);

  EXPECT_EQ(report.num_categories_present, 3);
  EXPECT_FALSE(report.AllCategoriesPresent());
  ASSERT_TRUE(report.categories[0].has_value());
  EXPECT_EQ(report.categories[0]->count, 3);
  EXPECT_NEAR(report.categories[0]->median_error_deg, 20.0, 1e-9);
  EXPECT_DOUBLE_EQ(report.categories[0]->accuracy, 2.0 / 3.0);
  EXPECT_NEAR(report.categories[5]->median_error_deg, 20.0, 1e-9);
  EXPECT_DOUBLE_EQ(report.categories[5]->accuracy, 0.5);
  EXPECT_NEAR(report.categories[11]->median_error_deg, 30.0, 1e-9);
  EXPECT_DOUBLE_EQ(report.categories[11]->accuracy, 1.0);
  EXPECT_FALSE(report.categories[1].has_value());
  EXPECT_NEAR(report.mean_median_error_deg, (20.0 + 20.0 + 30.0) / 3, 1e-9);
  EXPECT_NEAR(report.mean_accuracy, (2.0 / 3 + 0.5 + 1.0) / 3, 1e-12);
}

TEST(EvaluatePredictionsTest, HeadlineIsTheMeanOverAllTwelveCategories) {
  std::vector<PoseGroundTruth> gt;
  std::vector<PosePrediction> pred;
  double sum = 0;
  for (int c = 0; c < kNumCategories; ++c) {
    const std::string id = "s" + std::to_string(c);
    gt.push_back(Gt(id, c, ViewDeg(0, 0, 0)));
    pred.push_back(Pred(id, c, ViewDeg(c * 5.0, 0, 0)));
    sum += c * 5.0;
  }
  const EvalReport report = EvaluatePredictions(pred, gt);
  EXPECT_TRUE(report.AllCategoriesPresent());
  EXPECT_NEAR(report.mean_median_error_deg, sum / 12, 1e-9);
  // Errors 0..55 in steps of 5: 0..30 are correct (7 of 12).
  EXPECT_NEAR(report.mean_accuracy, 7.0 / 12.0, 1e-12);
}

TEST(CheckPredictionsMatchTest, ReportsEachKindOfMismatch) {
  const Mat3<double> I = Mat3<double>::Identity();
  std::vector<PoseGroundTruth> gt = {Gt("a", 0, I), Gt("b", 1, I)};
  gt[0].source = {"gt.csv", 2};
  gt[1].source = {"gt.csv", 3};

  std::vector<PosePrediction> missing = {Pred("a", 0, I)};
  auto problem = CheckPredictionsMatch(missing, gt);
  ASSERT_TRUE(problem.has_value());
  EXPECT_THAT(*problem, testing::HasSubstr("gt.csv:3"));
  EXPECT_THAT(*problem, testing::HasSubstr("'b' has no prediction"));

  std::vector<PosePrediction> unknown = {Pred("a", 0, I), Pred("b", 1, I),
                                         Pred("zz", 1, I)};
  unknown[2].source = {"p.csv", 4};
  problem = CheckPredictionsMatch(unknown, gt);
  ASSERT_TRUE(problem.has_value());
  EXPECT_THAT(*problem, testing::HasSubstr("p.csv:4"));
  EXPECT_THAT(*problem, testing::HasSubstr("'zz' which is not in the ground"));

  std::vector<PosePrediction> wrong_class = {Pred("a", 0, I), Pred("b", 2, I)};
  wrong_class[1].source = {"p.csv", 3};
  problem = CheckPredictionsMatch(wrong_class, gt);
  ASSERT_TRUE(problem.has_value());
  EXPECT_THAT(*problem, testing::HasSubstr("p.csv:3: field 'class'"));

  std::vector<PosePrediction> duplicate = {Pred("a", 0, I), Pred("b", 1, I),
                                           Pred("a", 0, I)};
  problem = CheckPredictionsMatch(duplicate, gt);
  ASSERT_TRUE(problem.has_value());
  EXPECT_THAT(*problem, testing::HasSubstr("duplicate sample 'a'"));

  std::vector<PosePrediction> ok = {Pred("b", 1, I), Pred("a", 0, I)};
  EXPECT_FALSE(CheckPredictionsMatch(ok, gt).has_value());
}

// Errors of `categories` categories with n objects each, uniform in
// [0, 60) degrees.
std::vector<std::vector<double>> RandomErrors(int categories, int n,
                                              std::mt19937_64* rng) {
  std::uniform_real_distribution<double> error(0, 60);
  std::vector<std::vector<double>> out(categories);
  for (auto& c : out) {
    for (int i = 0; i < n; ++i) c.push_back(error(*rng));
  }
  return out;
}

TEST(PairedImprovementTest, ExactForIdenticalAndUniformlyShiftedErrors) {
  std::mt19937_64 rng(3);
  const auto before = RandomErrors(3, 41, &rng);
  EXPECT_DOUBLE_EQ(
      MeanMedianError(before),
      (Median(before[0]) + Median(before[1]) + Median(before[2])) / 3);
  const PairedImprovement same = PairedMedianErrorImprovement(before, before);
  EXPECT_EQ(same.improvement, 0.0);
  EXPECT_EQ(same.standard_error, 0.0);
  // Every error 2 degrees lower: every draw's medians drop by exactly 2.
  auto after = before;
  for (auto& c : after) {
    for (double& e : c) e -= 2.0;
  }
  const PairedImprovement shifted = PairedMedianErrorImprovement(before, after);
  EXPECT_NEAR(shifted.improvement, 2.0, 1e-12);
  EXPECT_NEAR(shifted.standard_error, 0.0, 1e-12);
}

TEST(PairedImprovementTest, StandardErrorShrinksLikeOneOverRootN) {
  // `after` is `before` plus independent noise: no real improvement, a
  // standard error that falls by about half when the objects quadruple.
  std::mt19937_64 rng(4);
  std::normal_distribution<double> noise(0, 5);
  auto se_for = [&](int n) {
    const auto before = RandomErrors(4, n, &rng);
    auto after = before;
    for (auto& c : after) {
      for (double& e : c) e += noise(rng);
    }
    const PairedImprovement gain =
        PairedMedianErrorImprovement(before, after, 400, 7);
    // Deterministic for a seed.
    const PairedImprovement again =
        PairedMedianErrorImprovement(before, after, 400, 7);
    EXPECT_EQ(gain.standard_error, again.standard_error);
    EXPECT_GT(gain.standard_error, 0.0);
    return gain.standard_error;
  };
  const double small = se_for(50), large = se_for(800);
  EXPECT_GT(small / large, 2.5);  // sqrt(16) = 4 in expectation
  EXPECT_LT(small / large, 6.5);
}

}  // namespace
}  // namespace posereg::eval
