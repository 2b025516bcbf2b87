// The pretraining targets (src/train/pretrain_target.h): class counts and
// bins, the factorised viewpoint loss against an independent log-sum-exp
// and its gradient against finite differences, and the labels of mirrored
// renders.
#include "src/train/pretrain_target.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "src/eval/detection_metrics.h"
#include "src/train/pretrain_renderer.h"
#include "src/train/pretrainer.h"

namespace posereg::train {
namespace {

PretrainOptions Viewpoint(int azimuth_bins, int elevation_bins,
                          int theta_bins) {
  PretrainOptions o;
  o.target = PretrainTarget::kViewpoint;
  o.view_bins = azimuth_bins;
  o.elevation_bins = elevation_bins;
  o.theta_bins = theta_bins;
  return o;
}

// -log softmax(z)[target] over z[0..size), in double, written out.
double CrossEntropy(const float* z, int size, int target) {
  double m = z[0];
  for (int k = 1; k < size; ++k) m = std::max(m, double(z[k]));
  double sum = 0;
  for (int k = 0; k < size; ++k) sum += std::exp(z[k] - m);
  return m + std::log(sum) - z[target];
}

TEST(PretrainTargetTest, ClassCountsOfEveryTarget) {
  PretrainOptions o;
  o.target = PretrainTarget::kInstanceView;
  o.cad_per_class = 3;
  o.view_bins = 8;
  EXPECT_EQ(PretrainClassesPerCategory(o), 24);
  EXPECT_EQ(PretrainNumClasses(o), 12 * 24);
  EXPECT_DOUBLE_EQ(PretrainChanceAccuracy(o), 1.0 / 288);
  o.target = PretrainTarget::kInstance;
  EXPECT_EQ(PretrainNumClasses(o), 36);
  o.target = PretrainTarget::kCategory;
  EXPECT_EQ(PretrainNumClasses(o), 12);
  const PretrainOptions v = Viewpoint(24, 8, 6);
  EXPECT_EQ(PretrainClassesPerCategory(v), 38);
  EXPECT_EQ(PretrainNumClasses(v), 12 + 12 * 38);
  EXPECT_DOUBLE_EQ(PretrainChanceAccuracy(v), 1.0 / 24);
  EXPECT_NEAR(PretrainUniformLoss(v), std::log(12.0 * 24 * 8 * 6), 1e-12);
  for (const char* name :
       {"instance", "category", "instance_view", "viewpoint"}) {
    PretrainTarget t;
    ASSERT_TRUE(ParsePretrainTarget(name, &t)) << name;
    EXPECT_STREQ(PretrainTargetName(t), name);
  }
  PretrainTarget t;
  EXPECT_FALSE(ParsePretrainTarget("pose", &t));
}

TEST(PretrainTargetTest, ElevationAndThetaBinsSplitTheirRangesEvenly) {
  // Elevation: 8 bins of 15 degrees from -30.
  EXPECT_EQ(PretrainElevationBin(-30, 8), 0);
  EXPECT_EQ(PretrainElevationBin(-15.01, 8), 0);
  EXPECT_EQ(PretrainElevationBin(-15, 8), 1);
  EXPECT_EQ(PretrainElevationBin(0, 8), 2);
  EXPECT_EQ(PretrainElevationBin(89.9, 8), 7);
  EXPECT_EQ(PretrainElevationBin(-80, 8), 0);  // outside: end bins
  EXPECT_EQ(PretrainElevationBin(90, 8), 7);
  EXPECT_EQ(PretrainElevationBin(NAN, 8), 0);
  // Theta: 6 bins of 10 degrees from -30, symmetric about 0.
  EXPECT_EQ(PretrainThetaBin(-0.5, 6), 2);
  EXPECT_EQ(PretrainThetaBin(0.5, 6), 3);
  EXPECT_EQ(PretrainThetaBin(29.9, 6), 5);
  EXPECT_EQ(PretrainThetaBin(45, 6), 5);
  EXPECT_EQ(PretrainThetaBin(-45, 6), 0);
}

TEST(PretrainTargetTest, ViewpointLabelPacksCategoryAndThreeBins) {
  const PretrainOptions v = Viewpoint(24, 8, 6);
  const render::PoseDegrees pose{100, 20, -12};
  const int label = PretrainLabel(v, /*class_id=*/5, /*instance=*/3, pose);
  const int a = eval::AzimuthBin(100, 24), e = PretrainElevationBin(20, 8),
            t = PretrainThetaBin(-12, 6);
  EXPECT_EQ(a, 7);  // bins of 15 degrees centred on 0: (100 + 7.5) / 15
  EXPECT_EQ(e, 3);  // (20 + 30) / 15
  EXPECT_EQ(t, 1);  // (-12 + 30) / 10
  EXPECT_EQ(label, ((5 * 24 + a) * 8 + e) * 6 + t);
  // The instance does not enter the viewpoint label.
  EXPECT_EQ(PretrainLabel(v, 5, 0, pose), label);
}

// The loss is the sum of four cross-entropies (category and the true
// category's three angles), its gradient matches central differences, and
// the other categories' angle logits get none.
TEST(PretrainTargetTest, ViewpointLossAndGradient) {
  const PretrainOptions v = Viewpoint(6, 4, 3);
  const int width = PretrainNumClasses(v), batch = 3;
  std::mt19937 rng(7);
  std::normal_distribution<float> normal(0, 1.5);
  std::vector<float> logits(batch * width), grad(batch * width);
  for (float& z : logits) z = normal(rng);
  const std::vector<int> categories = {0, 7, 11};
  std::vector<int> labels;
  for (int n = 0; n < batch; ++n) {
    labels.push_back(PretrainLabel(
        v, categories[n], 0, {60.0 * n + 10, 40.0 - 30 * n, 12.0 - 20 * n}));
  }
  const PretrainBatchScore score =
      ScorePretrainBatch(v, logits.data(), labels.data(), batch, grad.data());

  double expected = 0;
  const int angles = 6 + 4 + 3;
  for (int n = 0; n < batch; ++n) {
    const float* z = logits.data() + n * width;
    const int c = categories[n];
    const float* angle = z + 12 + c * angles;
    const int a = eval::AzimuthBin(60.0 * n + 10, 6);
    const int e = PretrainElevationBin(40.0 - 30 * n, 4);
    const int t = PretrainThetaBin(12.0 - 20 * n, 3);
    expected += CrossEntropy(z, 12, c) + CrossEntropy(angle, 6, a) +
                CrossEntropy(angle + 6, 4, e) + CrossEntropy(angle + 10, 3, t);
    for (int k = 0; k < width; ++k) {
      const bool used =
          k < 12 || (k >= 12 + c * angles && k < 12 + (c + 1) * angles);
      if (!used) {
        EXPECT_EQ(grad[n * width + k], 0.f) << n << " " << k;
      }
    }
  }
  EXPECT_NEAR(score.loss, expected / batch, 1e-5);

  const float h = 1e-2f;
  for (int i = 0; i < batch * width; ++i) {
    std::vector<float> plus = logits, minus = logits;
    plus[i] += h;
    minus[i] -= h;
    const double numeric =
        (ScorePretrainBatch(v, plus.data(), labels.data(), batch, nullptr)
             .loss -
         ScorePretrainBatch(v, minus.data(), labels.data(), batch, nullptr)
             .loss) /
        (2 * h);
    EXPECT_NEAR(grad[i], numeric, 2e-4) << "logit " << i;
  }
}

TEST(PretrainTargetTest, ViewpointAccuraciesCountTheArgmaxes) {
  const PretrainOptions v = Viewpoint(4, 2, 2);
  const int width = PretrainNumClasses(v), angles = 8;
  std::vector<float> logits(2 * width, 0.f);
  const int labels[2] = {PretrainLabel(v, 2, 0, {90, 0, 0}),
                         PretrainLabel(v, 9, 0, {180, 0, 0})};
  // Sample 0: category 2 and azimuth bin 1 (90 degrees) win.
  logits[2] = 5;
  logits[12 + 2 * angles + 1] = 5;
  // Sample 1: category 3 wins (wrong), azimuth bin 0 (wrong, truth 2).
  logits[width + 3] = 5;
  logits[width + 12 + 9 * angles + 0] = 5;
  const PretrainBatchScore score =
      ScorePretrainBatch(v, logits.data(), labels, 2, nullptr);
  EXPECT_EQ(score.correct, 1);
  EXPECT_EQ(score.category_correct, 1);
}

// A flipped crop of the same render is labelled with the mirrored pose
// (-azimuth, elevation, -theta): its azimuth bin is the mirrored bin and
// its theta bin the mirrored theta bin.
TEST(PretrainTargetTest, MirroredRendersGetTheMirroredViewpoint) {
  PretrainOptions plain = Viewpoint(8, 8, 6);
  plain.render_size = 48;
  plain.supersample = 1;
  plain.cad_per_class = 2;
  plain.flip_probability = 0;
  PretrainOptions flipped = plain;
  flipped.flip_probability = 1;
  const PretrainRenderer plain_renderer(plain, 32);
  const PretrainRenderer flipped_renderer(flipped, 32);
  int azimuth_changes = 0;
  for (uint64_t seed = 1; seed <= 24; ++seed) {
    cv::Mat crop;
    int a = plain_renderer.Render(seed, -1, true, &crop);
    int b = flipped_renderer.Render(seed, -1, true, &crop);
    const int ta = a % 6, tb = b % 6;
    a /= 6, b /= 6;
    const int ea = a % 8, eb = b % 8;
    a /= 8, b /= 8;
    const int aa = a % 8, ab = b % 8;
    EXPECT_EQ(a / 8, b / 8) << "category, seed " << seed;
    EXPECT_EQ(ea, eb) << "elevation bin, seed " << seed;
    // Bins symmetric about 0 (azimuth bin 0 centred on 0; theta bins split
    // at 0), so mirroring maps bin k to -k mod 8 and to 5 - k. A pose on a
    // bin edge would break this; random poses are not.
    EXPECT_EQ(ab, (8 - aa) % 8) << "azimuth bin, seed " << seed;
    EXPECT_EQ(tb, 5 - ta) << "theta bin, seed " << seed;
    azimuth_changes += aa != ab;
  }
  EXPECT_GT(azimuth_changes, 6);  // the flip did change labels
}

}  // namespace
}  // namespace posereg::train
