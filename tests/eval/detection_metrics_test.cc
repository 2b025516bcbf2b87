// Detection metrics on hand-made cases; every expected number is worked out
// in the comments from the rules in detection_metrics.h.
#include "src/eval/detection_metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

namespace posereg::eval {
namespace {

TEST(BoxIoUTest, PlusOneWidths) {
  const Box a{1, 1, 10, 10};  // 10 x 10 pixels
  EXPECT_DOUBLE_EQ(BoxIoU(a, a), 1.0);
  // Overlap x 6..10 (5 columns) x 10 rows = 50; union 100 + 100 - 50.
  EXPECT_DOUBLE_EQ(BoxIoU(a, Box{6, 1, 15, 10}), 50.0 / 150.0);
  // Sharing one pixel column: 10 / 190.
  EXPECT_DOUBLE_EQ(BoxIoU(a, Box{10, 1, 19, 10}), 10.0 / 190.0);
  // Adjacent, no shared pixel.
  EXPECT_DOUBLE_EQ(BoxIoU(a, Box{11, 1, 20, 10}), 0.0);
  EXPECT_DOUBLE_EQ(BoxIoU(a, Box{30, 30, 40, 40}), 0.0);
  // Contained: 100 / 200 = 0.5 exactly.
  EXPECT_DOUBLE_EQ(BoxIoU(a, Box{1, 1, 20, 10}), 0.5);
  // Single-pixel boxes have area 1.
  EXPECT_DOUBLE_EQ(BoxIoU(Box{5, 5, 5, 5}, Box{5, 5, 5, 5}), 1.0);
}

TEST(VocApTest, AllPointInterpolation) {
  // mrec = [0 .5 .5 1 1], mpre = [0 1 .5 2/3 0] -> envelope [1 1 2/3 2/3 0];
  // recall steps at 0 -> .5 (precision 1) and .5 -> 1 (precision 2/3).
  EXPECT_NEAR(VocAveragePrecision({0.5, 0.5, 1.0}, {1.0, 0.5, 2.0 / 3.0}),
              0.5 + 0.5 * 2.0 / 3.0, 1e-15);
  // Perfect detector.
  EXPECT_DOUBLE_EQ(VocAveragePrecision({0.5, 1.0}, {1.0, 1.0}), 1.0);
  // A later higher precision lifts the earlier recall range (the envelope):
  // rec [.25 .5], prec [.5 1] -> .5 * 1.
  EXPECT_DOUBLE_EQ(VocAveragePrecision({0.25, 0.5}, {0.5, 1.0}), 0.5);
  // No detections: 0.
  EXPECT_DOUBLE_EQ(VocAveragePrecision({}, {}), 0.0);
}

TEST(AzimuthBinTest, BinEdges) {
  // N = 4: width 90, bin 0 = [315, 360) u [0, 45).
  EXPECT_EQ(AzimuthBin(0, 4), 0);
  EXPECT_EQ(AzimuthBin(44.999, 4), 0);
  EXPECT_EQ(AzimuthBin(45, 4), 1);
  EXPECT_EQ(AzimuthBin(134.999, 4), 1);
  EXPECT_EQ(AzimuthBin(180, 4), 2);
  EXPECT_EQ(AzimuthBin(314.999, 4), 3);
  EXPECT_EQ(AzimuthBin(315, 4), 0);
  EXPECT_EQ(AzimuthBin(359.999, 4), 0);
  EXPECT_EQ(AzimuthBin(-10, 4), 0);  // = 350
  EXPECT_EQ(AzimuthBin(-46, 4), 3);  // = 314
  EXPECT_EQ(AzimuthBin(405, 4), 1);  // = 45
  // N = 8: width 45, bin 0 = [337.5, 22.5).
  EXPECT_EQ(AzimuthBin(22.4, 8), 0);
  EXPECT_EQ(AzimuthBin(22.5, 8), 1);
  EXPECT_EQ(AzimuthBin(337.5, 8), 0);
  EXPECT_EQ(AzimuthBin(337.4, 8), 7);
  // N = 16: width 22.5, bin 0 = [348.75, 11.25).
  EXPECT_EQ(AzimuthBin(11.25, 16), 1);
  EXPECT_EQ(AzimuthBin(348.75, 16), 0);
  EXPECT_EQ(AzimuthBin(348.7, 16), 15);
  // N = 24: width 15, bin 0 = [352.5, 7.5), bin 12 centred at 180.
  EXPECT_EQ(AzimuthBin(7.4, 24), 0);
  EXPECT_EQ(AzimuthBin(7.5, 24), 1);
  EXPECT_EQ(AzimuthBin(180, 24), 12);
  EXPECT_EQ(AzimuthBin(352.5, 24), 0);
  EXPECT_EQ(AzimuthBin(352.49, 24), 23);
}

DetectionGroundTruth Gt(const std::string& image, Box box, double azimuth,
                        bool difficult = false, int cls = 5) {
  DetectionGroundTruth g;
  g.image_id = image;
  g.class_id = cls;
  g.box = box;
  g.difficult = difficult;
  g.azimuth_deg = azimuth;
  return g;
}

Detection Det(const std::string& image, Box box, double score, double azimuth,
              int cls = 5) {
  Detection d;
  d.image_id = image;
  d.class_id = cls;
  d.box = box;
  d.score = score;
  d.azimuth_deg = azimuth;
  return d;
}

// Image A: g1 (az 10) and a difficult g2; image B: g3 (az 100); image C: none.
// Detections (stored order):
//   d1 A on g1, score .9, az 20   -> TP, same bin (N = 4: both bin 0)
//   d2 A on g1, score .8          -> FP (g1 already matched)
//   d3 A on g2, score .7          -> FP (difficult removed)
//   d4 B on g3, score .6, az 200  -> TP, wrong bin (2 vs 1)
//   d5 C,       score .95         -> FP (no ground truth in C)
//   a bus detection on g1 (other class) is ignored.
// Score order d5 d1 d2 d3 d4: TP 0 1 1 1 2, view 0 1 1 1 1, N_gt = 2.
//   prec = 0 1/2 1/3 1/4 2/5, rec = 0 .5 .5 .5 1, acc = 0 1/2 1/3 1/4 1/5.
// AP: envelope at the recall steps 0->.5 : 1/2, .5->1 : 2/5 -> .25 + .2 = .45.
// AVP4: 0->.5 : 1/2, .5->1 : 1/5 -> .25 + .1 = .35.
class DetectionScenario : public testing::Test {
 protected:
  const Box g1_box{10, 10, 59, 49};
  const Box g2_box{100, 100, 149, 139};
  const Box g3_box{20, 30, 119, 99};
  std::vector<DetectionGroundTruth> gt = {
      Gt("A", g1_box, 10), Gt("A", g2_box, 50, /*difficult=*/true),
      Gt("B", g3_box, 100)};
  std::vector<Detection> detections = {
      Det("A", g1_box, 0.9, 20),  Det("A", Box{11, 10, 60, 49}, 0.8, 10),
      Det("A", g2_box, 0.7, 50),  Det("A", g1_box, 0.99, 10, /*cls=*/4),
      Det("B", g3_box, 0.6, 200), Det("C", g1_box, 0.95, 10)};
};

TEST_F(DetectionScenario, CurvesAndAveragePrecisions) {
  const DetectionCurves curves =
      ComputeDetectionCurves(detections, gt, 5, ViewCriterion::AzimuthBins(4));
  EXPECT_EQ(curves.num_ground_truth, 2);
  ASSERT_EQ(curves.scores.size(), 5u);
  EXPECT_EQ(curves.scores, (std::vector<double>{0.95, 0.9, 0.8, 0.7, 0.6}));
  EXPECT_EQ(curves.true_positive,
            (std::vector<bool>{false, true, false, false, true}));
  EXPECT_EQ(curves.correct_view,
            (std::vector<bool>{false, true, false, false, false}));
  const std::vector<double> prec = {0, 0.5, 1.0 / 3, 0.25, 0.4};
  const std::vector<double> rec = {0, 0.5, 0.5, 0.5, 1.0};
  const std::vector<double> acc = {0, 0.5, 1.0 / 3, 0.25, 0.2};
  for (int i = 0; i < 5; ++i) {
    EXPECT_DOUBLE_EQ(curves.precision[i], prec[i]) << i;
    EXPECT_DOUBLE_EQ(curves.recall[i], rec[i]) << i;
    EXPECT_DOUBLE_EQ(curves.view_accuracy[i], acc[i]) << i;
  }
  const DetectionMetrics m =
      EvaluateDetections(detections, gt, 5, ViewCriterion::AzimuthBins(4));
  EXPECT_EQ(m.num_ground_truth, 2);
  EXPECT_EQ(m.num_detections, 5);
  EXPECT_EQ(m.num_true_positives, 2);
  EXPECT_NEAR(m.average_precision, 0.45, 1e-15);
  EXPECT_NEAR(m.view_average_precision, 0.35, 1e-15);
}

TEST_F(DetectionScenario, FinerBinsAndGeodesicCriterion) {
  // d1: az 20 vs 10. N = 24 (width 15): bins 1 and 1 -> correct; with
  // az 25 instead, bins 2 vs 1 -> wrong and AVP24 drops to 0 (no correct
  // view at all).
  EXPECT_NEAR(
      EvaluateDetections(detections, gt, 5, ViewCriterion::AzimuthBins(24))
          .view_average_precision,
      0.35, 1e-15);
  detections[0].azimuth_deg = 25;
  EXPECT_DOUBLE_EQ(
      EvaluateDetections(detections, gt, 5, ViewCriterion::AzimuthBins(24))
          .view_average_precision,
      0.0);
  // Geodesic, e = t = 0 everywhere: d1 error 15 < 30 -> correct; d4 error
  // 100 -> wrong. ARP = AVP4 of the scenario = .35.
  EXPECT_NEAR(EvaluateDetections(detections, gt, 5, ViewCriterion::Geodesic(30))
                  .view_average_precision,
              0.35, 1e-15);
  // Exactly 30 degrees is not below 30 (strict).
  detections[0].azimuth_deg = 40;
  EXPECT_DOUBLE_EQ(
      EvaluateDetections(detections, gt, 5, ViewCriterion::Geodesic(30))
          .view_average_precision,
      0.0);
  detections[0].azimuth_deg = 39.9;
  EXPECT_NEAR(EvaluateDetections(detections, gt, 5, ViewCriterion::Geodesic(30))
                  .view_average_precision,
              0.35, 1e-15);
  // The geodesic criterion sees elevation and theta, the bins do not.
  detections[0].azimuth_deg = 10;
  detections[0].theta_deg = 45;
  EXPECT_DOUBLE_EQ(
      EvaluateDetections(detections, gt, 5, ViewCriterion::Geodesic(30))
          .view_average_precision,
      0.0);
  EXPECT_NEAR(
      EvaluateDetections(detections, gt, 5, ViewCriterion::AzimuthBins(24))
          .view_average_precision,
      0.35, 1e-15);
}

TEST(DetectionMatchingTest, StoredOrderNotScoreOrderDecidesTheMatch) {
  // One object; the low-score detection is stored first and takes it, the
  // high-score one becomes a false positive. Score order: FP, TP ->
  // prec 0 1/2, rec 0 1 -> AP = 1 * 1/2. (Matching in score order, as the
  // VOC devkit does, would give AP = 1.)
  const std::vector<DetectionGroundTruth> gt = {
      Gt("D", Box{1, 1, 100, 100}, 0)};
  const std::vector<Detection> dets = {Det("D", Box{1, 1, 100, 95}, 0.3, 0),
                                       Det("D", Box{1, 1, 100, 90}, 0.9, 0)};
  const DetectionMetrics m =
      EvaluateDetections(dets, gt, 5, ViewCriterion::AzimuthBins(8));
  EXPECT_EQ(m.num_true_positives, 1);
  EXPECT_DOUBLE_EQ(m.average_precision, 0.5);
  EXPECT_DOUBLE_EQ(m.view_average_precision, 0.5);
}

TEST(DetectionMatchingTest, BestOverlapAlreadyMatchedIsAFalsePositive) {
  // g5 and g6 overlap; the second detection's best box is g5 (IoU 1), taken,
  // so it is a false positive even though its IoU with g6 is 90/110 >= .5.
  const std::vector<DetectionGroundTruth> gt = {Gt("E", Box{1, 1, 10, 10}, 0),
                                                Gt("E", Box{2, 1, 11, 10}, 0)};
  const std::vector<Detection> dets = {Det("E", Box{1, 1, 10, 10}, 0.9, 0),
                                       Det("E", Box{1, 1, 10, 10}, 0.8, 0)};
  const DetectionCurves curves =
      ComputeDetectionCurves(dets, gt, 5, ViewCriterion::AzimuthBins(8));
  EXPECT_EQ(curves.true_positive, (std::vector<bool>{true, false}));
  // prec 1 1/2, rec 1/2 1/2 -> AP = .5 * 1.
  EXPECT_DOUBLE_EQ(
      EvaluateDetections(dets, gt, 5, ViewCriterion::AzimuthBins(8))
          .average_precision,
      0.5);
}

TEST(DetectionMatchingTest, IoUThresholdIsInclusive) {
  const std::vector<DetectionGroundTruth> gt = {Gt("F", Box{1, 1, 10, 10}, 0)};
  // IoU exactly .5 (100 / 200) -> TP; IoU 50/150 -> FP.
  EXPECT_EQ(EvaluateDetections({Det("F", Box{1, 1, 20, 10}, 1, 0)}, gt, 5,
                               ViewCriterion::AzimuthBins(4))
                .num_true_positives,
            1);
  EXPECT_EQ(EvaluateDetections({Det("F", Box{6, 1, 15, 10}, 1, 0)}, gt, 5,
                               ViewCriterion::AzimuthBins(4))
                .num_true_positives,
            0);
}

TEST(DetectionMatchingTest, TiesInScoreKeepStoredOrder) {
  // Two images, equal scores: stored order FP (image G has no object), TP.
  // prec 0 1/2, rec 0 1 -> AP .5. Reversed storage: prec 1 1/2, rec 1 1 ->
  // AP 1.
  const std::vector<DetectionGroundTruth> gt = {Gt("H", Box{1, 1, 10, 10}, 0)};
  std::vector<Detection> dets = {Det("G", Box{1, 1, 10, 10}, 0.5, 0),
                                 Det("H", Box{1, 1, 10, 10}, 0.5, 0)};
  EXPECT_DOUBLE_EQ(
      EvaluateDetections(dets, gt, 5, ViewCriterion::AzimuthBins(4))
          .average_precision,
      0.5);
  std::swap(dets[0], dets[1]);
  EXPECT_DOUBLE_EQ(
      EvaluateDetections(dets, gt, 5, ViewCriterion::AzimuthBins(4))
          .average_precision,
      1.0);
}

TEST(DetectionMatchingTest, NoGroundTruthGivesNaN) {
  const DetectionMetrics m = EvaluateDetections(
      {Det("A", Box{1, 1, 5, 5}, 1, 0)}, {}, 5, ViewCriterion::AzimuthBins(4));
  EXPECT_EQ(m.num_ground_truth, 0);
  EXPECT_TRUE(std::isnan(m.average_precision));
}

TEST(DetectionMatchingTest, NoDetectionsGivesZero) {
  const DetectionMetrics m = EvaluateDetections(
      {}, {Gt("A", Box{1, 1, 5, 5}, 0)}, 5, ViewCriterion::AzimuthBins(4));
  EXPECT_DOUBLE_EQ(m.average_precision, 0.0);
  EXPECT_DOUBLE_EQ(m.view_average_precision, 0.0);
}

TEST(ViewCriterionTest, Names) {
  EXPECT_EQ(ViewCriterion::AzimuthBins(16).Name(), "AVP16");
  EXPECT_EQ(ViewCriterion::Geodesic(30).Name(), "ARP30");
}

TEST(ViewCriterionTest, GroundTruthWithoutViewpointIsNeverCorrect) {
  DetectionGroundTruth g = Gt("A", Box{1, 1, 10, 10}, 10);
  const Detection d = Det("A", Box{1, 1, 10, 10}, 1, 10);
  EXPECT_TRUE(ViewCriterion::AzimuthBins(4).Correct(d, g));
  EXPECT_TRUE(ViewCriterion::Geodesic(30).Correct(d, g));
  g.has_viewpoint = false;
  EXPECT_FALSE(ViewCriterion::AzimuthBins(4).Correct(d, g));
  EXPECT_FALSE(ViewCriterion::Geodesic(30).Correct(d, g));
  // It is still a ground-truth object: found, AP 1; its view never counts.
  const DetectionMetrics m =
      EvaluateDetections({d}, {g}, 5, ViewCriterion::Geodesic(30));
  EXPECT_EQ(m.num_ground_truth, 1);
  EXPECT_DOUBLE_EQ(m.average_precision, 1.0);
  EXPECT_DOUBLE_EQ(m.view_average_precision, 0.0);
}

// Detected-box errors (e = t = 0, so errors are azimuth differences):
//   image A: g1 (az 10) overlapped by a detection of IoU .9 (score .9,
//            az 10) stored first and one of IoU 1 (score .1, az 20): the
//            larger IoU wins whatever the score -> 10, not 0;
//   image A: g2 difficult -> no error, not counted;
//   image B: g3 (az 100) overlapped by d3 and d4 with the same IoU (1):
//            d4 has the higher score (az 130) -> 30, though stored later;
//   image B: g4 (az 0) with two detections of equal IoU and score: the
//            earlier (az 5) -> 5;
//   image C: g5 only touched by a detection of another class, and by a
//            detection of its class with IoU 0 -> no detection;
//   image D: g6 without a viewpoint -> neither error nor no detection;
//   image E: g7 with a detection whose IoU is tiny (1/199) -> it counts
//            (no IoU threshold): error |50 - 290| = 120.
TEST(DetectedBoxErrorsTest, LargestIoUThenScoreThenStoredOrder) {
  std::vector<DetectionGroundTruth> gt = {
      Gt("A", Box{1, 1, 10, 10}, 10),
      Gt("A", Box{50, 50, 60, 60}, 10, /*difficult=*/true),
      Gt("B", Box{1, 1, 10, 10}, 100),
      Gt("B", Box{100, 100, 109, 109}, 0),
      Gt("C", Box{1, 1, 10, 10}, 0),
      Gt("D", Box{1, 1, 10, 10}, 0),
      Gt("E", Box{1, 1, 10, 10}, 50)};
  gt[5].has_viewpoint = false;
  const std::vector<Detection> dets = {
      Det("A", Box{2, 1, 10, 10}, 0.9, 10),  // IoU 90/100
      Det("A", Box{1, 1, 10, 10}, 0.1, 20),  // IoU 1
      Det("A", Box{50, 50, 60, 60}, 0.9, 10),
      Det("B", Box{1, 1, 10, 10}, 0.2, 100),
      Det("B", Box{1, 1, 10, 10}, 0.8, 130),
      Det("B", Box{100, 100, 109, 109}, 0.5, 5),
      Det("B", Box{100, 100, 109, 109}, 0.5, 45),
      Det("C", Box{1, 1, 10, 10}, 0.9, 0, /*cls=*/4),
      Det("C", Box{11, 1, 20, 10}, 0.9, 0),
      Det("D", Box{1, 1, 10, 10}, 0.9, 0),
      Det("E", Box{10, 10, 19, 19}, 0.9, 290)};
  const DetectedBoxErrors e = ComputeDetectedBoxErrors(dets, gt, 5);
  ASSERT_EQ(e.errors_deg.size(), 4u);
  EXPECT_NEAR(e.errors_deg[0], 10, 1e-9);
  EXPECT_NEAR(e.errors_deg[1], 30, 1e-9);
  EXPECT_NEAR(e.errors_deg[2], 5, 1e-9);
  EXPECT_NEAR(e.errors_deg[3], 120, 1e-9);
  EXPECT_EQ(e.num_no_detection, 1);
}

// EvaluateDetectionRun on the scenario above (car) plus one chair: every
// number per category, and the means over the two categories present.
TEST_F(DetectionScenario, RunReportsEveryMetricPerCategoryAndTheirMeans) {
  gt.push_back(Gt("A", Box{200, 200, 249, 249}, 90, false, /*cls=*/6));
  gt.push_back(Gt("B", Box{200, 200, 249, 249}, 90, false, /*cls=*/6));
  // The chair in A is found with theta 40 (error 40: ARP wrong, every AVP
  // right); the chair in B is missed (no detection), so chair AP = .5.
  Detection chair = Det("A", Box{200, 200, 249, 249}, 0.5, 90, /*cls=*/6);
  chair.theta_deg = 40;
  detections.push_back(chair);
  detections.push_back(Det("A", Box{1, 1, 5, 5}, 0.5, 0, /*cls=*/9));  // sofa
  const DetectionReport r = EvaluateDetectionRun(detections, gt);
  EXPECT_EQ(r.num_categories_present, 2);
  EXPECT_EQ(r.num_categories_with_errors, 2);
  EXPECT_FALSE(r.AllCategoriesPresent());
  EXPECT_EQ(r.num_unevaluated_detections, 2);  // the sofa and the bus
  ASSERT_TRUE(r.categories[5].has_value());
  ASSERT_TRUE(r.categories[6].has_value());
  EXPECT_FALSE(r.categories[4].has_value());  // bus: no ground truth
  const CategoryDetectionMetrics& car = *r.categories[5];
  EXPECT_EQ(car.num_ground_truth, 2);
  EXPECT_EQ(car.num_difficult, 1);
  EXPECT_EQ(car.num_detections, 5);
  EXPECT_EQ(car.num_true_positives, 2);
  EXPECT_NEAR(car.average_precision, 0.45, 1e-15);
  // AVP4 .35 (above); AVP8 (width 45): d1 20 vs 10 bin 0 = 0 -> .35;
  // AVP16 (width 22.5): 20 -> bin 1, 10 -> bin 0 -> 0; AVP24 .35 (above).
  EXPECT_NEAR(car.view_average_precision[0], 0.35, 1e-15);
  EXPECT_NEAR(car.view_average_precision[1], 0.35, 1e-15);
  EXPECT_NEAR(car.view_average_precision[2], 0.0, 1e-15);
  EXPECT_NEAR(car.view_average_precision[3], 0.35, 1e-15);
  EXPECT_NEAR(car.arp, 0.35, 1e-15);
  // Detected boxes: g1 -> d1 (IoU 1, az 20; d2 has IoU 490/510) error 10;
  // g3 -> d4 (az 200) error 100; median 55.
  EXPECT_EQ(car.num_errors, 2);
  EXPECT_NEAR(car.median_error_deg, 55, 1e-9);
  EXPECT_EQ(car.num_no_detection, 0);
  const CategoryDetectionMetrics& chair_m = *r.categories[6];
  EXPECT_EQ(chair_m.num_ground_truth, 2);
  EXPECT_DOUBLE_EQ(chair_m.average_precision, 0.5);
  for (double avp : chair_m.view_average_precision) EXPECT_DOUBLE_EQ(avp, 0.5);
  EXPECT_DOUBLE_EQ(chair_m.arp, 0.0);
  EXPECT_NEAR(chair_m.median_error_deg, 40, 1e-9);
  EXPECT_EQ(chair_m.num_no_detection, 1);
  EXPECT_NEAR(r.mean_average_precision, (0.45 + 0.5) / 2, 1e-15);
  EXPECT_NEAR(r.mean_view_average_precision[2], 0.25, 1e-15);
  EXPECT_NEAR(r.mean_arp, 0.35 / 2, 1e-15);
  EXPECT_NEAR(r.mean_median_error_deg, (55 + 40) / 2.0, 1e-9);
  EXPECT_EQ(r.num_ground_truth, 4);
  EXPECT_EQ(r.num_detections, 6);
  EXPECT_EQ(r.num_no_detection, 1);
}

TEST(DetectionRunTest, CategoryWithoutErrorsLeavesTheMedErrMean) {
  // A car found with pose, a chair never detected: chair AP 0 (present),
  // chair MedErr NaN (absent from the MedErr mean).
  const std::vector<DetectionGroundTruth> gt = {
      Gt("A", Box{1, 1, 10, 10}, 0, false, 5),
      Gt("A", Box{50, 50, 60, 60}, 0, false, 6)};
  const DetectionReport r =
      EvaluateDetectionRun({Det("A", Box{1, 1, 10, 10}, 1, 12, 5)}, gt);
  EXPECT_EQ(r.num_categories_present, 2);
  EXPECT_EQ(r.num_categories_with_errors, 1);
  EXPECT_DOUBLE_EQ(r.categories[6]->average_precision, 0.0);
  EXPECT_TRUE(std::isnan(r.categories[6]->median_error_deg));
  EXPECT_NEAR(r.mean_median_error_deg, 12, 1e-9);
  EXPECT_DOUBLE_EQ(r.mean_average_precision, 0.5);
}

}  // namespace
}  // namespace posereg::eval
