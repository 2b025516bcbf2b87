// The synthetic detector (src/eval/synthetic_detections.h) on a split built
// in memory: without noise it returns the ground truth (AP 1), its rates
// come out as asked over many objects, it is deterministic for a seed, and
// bad options are refused naming the field.
#include "src/eval/synthetic_detections.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <string>
#include <vector>

namespace posereg::eval {
namespace {

// `images` images of 200 x 160 pixels, each with a car and a chair (the
// chair difficult in every fifth image), away from the borders.
DetectionSplit MakeSplit(int images) {
  DetectionSplit split;
  split.split = "val";
  for (int i = 0; i < images; ++i) {
    const std::string id = "img" + std::to_string(1000 + i);
    split.images[id] = {"Images/x/" + id + ".jpg", 200, 160};
    DetectionGroundTruth car;
    car.image_id = id;
    car.class_id = 5;
    car.box = {41, 31, 100, 70};  // 60 x 40
    car.azimuth_deg = i;
    split.ground_truth.push_back(car);
    DetectionGroundTruth chair = car;
    chair.class_id = 6;
    chair.box = {121, 81, 160, 140};  // 40 x 60
    chair.difficult = i % 5 == 0;
    split.ground_truth.push_back(chair);
  }
  return split;
}

TEST(SyntheticDetectionsTest, WithoutNoiseItIsTheGroundTruth) {
  const DetectionSplit split = MakeSplit(10);
  SyntheticDetectorOptions o;
  o.miss_rate = 0;
  o.box_jitter = 0;
  o.duplicate_rate = 0;
  o.false_positives_per_image = 0;
  std::vector<DetectionRow> rows = SynthesizeDetections(split, o);
  ASSERT_EQ(rows.size(), 20u);  // difficult objects are detected too
  std::map<std::string, int> per_image;
  for (const DetectionRow& row : rows) {
    ++per_image[row.detection.image_id];
    EXPECT_EQ(row.image, "Images/x/" + row.detection.image_id + ".jpg");
    EXPECT_GE(row.detection.score, 0.3);
    EXPECT_LT(row.detection.score, 1.0);
    const Box& b = row.detection.box;
    const bool car = row.detection.class_id == 5;
    EXPECT_EQ(b.x1, car ? 41 : 121);
    EXPECT_EQ(b.y2, car ? 70 : 140);
  }
  EXPECT_EQ(per_image.size(), 10u);
  // Each image's detections by descending score.
  for (size_t i = 1; i < rows.size(); ++i) {
    if (rows[i].detection.image_id == rows[i - 1].detection.image_id) {
      EXPECT_LE(rows[i].detection.score, rows[i - 1].detection.score);
    }
  }
  // With the true angles, a perfect detector: every metric is 1 for cars
  // (chairs lose AP to the detections on difficult ones, FPs by the rules).
  std::vector<Detection> detections;
  for (DetectionRow& row : rows) {
    for (const DetectionGroundTruth& gt : split.ground_truth) {
      if (gt.image_id == row.detection.image_id &&
          gt.class_id == row.detection.class_id) {
        row.detection.azimuth_deg = gt.azimuth_deg;
      }
    }
    detections.push_back(row.detection);
  }
  const DetectionReport r =
      EvaluateDetectionRun(detections, split.ground_truth);
  ASSERT_TRUE(r.categories[5].has_value());
  EXPECT_DOUBLE_EQ(r.categories[5]->average_precision, 1.0);
  EXPECT_DOUBLE_EQ(r.categories[5]->arp, 1.0);
  EXPECT_DOUBLE_EQ(r.categories[5]->median_error_deg, 0.0);
  EXPECT_EQ(r.categories[6]->num_ground_truth, 8);
  EXPECT_EQ(r.categories[6]->num_detections, 10);
}

TEST(SyntheticDetectionsTest, RatesAndJitterComeOutAsAsked) {
  const DetectionSplit split = MakeSplit(1000);
  SyntheticDetectorOptions o;
  o.seed = 11;
  o.miss_rate = 0.3;
  o.box_jitter = 0.05;
  o.duplicate_rate = 0.2;
  o.false_positives_per_image = 1.5;
  const std::vector<DetectionRow> rows = SynthesizeDetections(split, o);
  // Classify each row by its IoU with the image's object of its class.
  int hits = 0, far = 0;
  double sum_dx = 0, sum_dx2 = 0;
  for (const DetectionRow& row : rows) {
    const Detection& d = row.detection;
    const DetectionGroundTruth* gt = nullptr;
    for (const DetectionGroundTruth& g : split.ground_truth) {
      if (g.image_id == d.image_id && g.class_id == d.class_id) gt = &g;
    }
    ASSERT_NE(gt, nullptr);
    const double iou = BoxIoU(d.box, gt->box);
    if (iou >= 0.3) {
      ++hits;
      const double dx = (d.box.x1 - gt->box.x1) / (gt->box.x2 - gt->box.x1 + 1);
      sum_dx += dx;
      sum_dx2 += dx * dx;
    } else {
      ++far;
    }
    EXPECT_GE(d.box.x1, 1);
    EXPECT_LE(d.box.x2, 200);
    EXPECT_GE(d.box.y1, 1);
    EXPECT_LE(d.box.y2, 160);
  }
  // Objects: 2000; detected 0.7 of them, and 0.2 of those twice:
  // 1400 * 1.2 = 1680 boxes on objects (sd about 25).
  EXPECT_NEAR(hits, 1680, 100);
  // False positives: Poisson(1.5) per image, 1500 (sd about 40), a few
  // lost to 20 failed placements.
  EXPECT_NEAR(far, 1500, 150);
  // x1 moved by N(0, 0.05 width): mean 0, sd 0.05.
  const double mean = sum_dx / hits;
  EXPECT_NEAR(mean, 0, 0.005);
  EXPECT_NEAR(std::sqrt(sum_dx2 / hits - mean * mean), 0.05, 0.005);

  // Deterministic for a seed, different for another.
  const std::vector<DetectionRow> again = SynthesizeDetections(split, o);
  ASSERT_EQ(again.size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    EXPECT_EQ(again[i].detection.box.x1, rows[i].detection.box.x1);
    EXPECT_EQ(again[i].detection.score, rows[i].detection.score);
  }
  o.seed = 12;
  const std::vector<DetectionRow> other = SynthesizeDetections(split, o);
  EXPECT_NE(other[0].detection.score, rows[0].detection.score);
}

TEST(SyntheticDetectionsTest, CheckNamesTheField) {
  SyntheticDetectorOptions o;
  EXPECT_TRUE(o.Check().ok());
  o.miss_rate = 1.5;
  EXPECT_EQ(o.Check().Message(), "miss_rate must be in [0, 1], got 1.5");
  o = SyntheticDetectorOptions();
  o.box_jitter = -1;
  EXPECT_EQ(o.Check().field, "box_jitter");
  o = SyntheticDetectorOptions();
  o.duplicate_rate = NAN;
  EXPECT_EQ(o.Check().field, "duplicate_rate");
  o = SyntheticDetectorOptions();
  o.false_positives_per_image = 1000;
  EXPECT_EQ(o.Check().field, "false_positives_per_image");
}

}  // namespace
}  // namespace posereg::eval
