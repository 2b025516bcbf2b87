// Tests of src/augment/crop.h: box edges land on crop edges, the crop is the
// image's box region at scale 1, bilinear resampling of a coordinate ramp
// gives back the inverse transform, borders for boxes partly outside the
// image, the keep-aspect modes, and degenerate boxes are rejected.
#include "src/augment/crop.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <cmath>
#include <random>

namespace posereg::augment {
namespace {

// CV_32FC2 image whose pixel (j, i) holds its own 0-based coordinates.
// Bilinear interpolation reproduces a linear function exactly, so a crop of
// it holds, at each crop pixel, the source point the warp sampled.
cv::Mat CoordinateRamp(int width, int height) {
  cv::Mat ramp(height, width, CV_32FC2);
  for (int i = 0; i < height; ++i) {
    for (int j = 0; j < width; ++j)
      ramp.at<cv::Vec2f>(i, j) = {1.f * j, 1.f * i};
  }
  return ramp;
}

Eigen::Vector2d Apply(const Eigen::Matrix3d& m, double x, double y) {
  const Eigen::Vector3d p = m * Eigen::Vector3d(x, y, 1);
  return p.head<2>() / p.z();
}

TEST(CropWarpTest, PaddedBoxEdgesMapToCropEdges) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> corner(-50, 400), extent(1, 300);
  std::uniform_real_distribution<double> padding(0, 0.5);
  for (ResizeMode mode : {ResizeMode::kWarp, ResizeMode::kKeepAspectPad,
                          ResizeMode::kKeepAspectContext}) {
    for (int trial = 0; trial < 200; ++trial) {
      const double x1 = corner(rng), y1 = corner(rng);
      const Box box = {x1, y1, x1 + extent(rng), y1 + extent(rng)};
      CropOptions options;
      options.output_size = 17 + trial;
      options.context_padding = padding(rng);
      options.resize = mode;
      CropWarp warp;
      std::string error;
      ASSERT_TRUE(BoxCropWarp(box, options, &warp, &error)) << error;
      const double p = options.context_padding;
      const double w = box[2] - box[0] + 1, h = box[3] - box[1] + 1;
      // Outer edges of the padded box, one-based, then 0-based (-1).
      const double left = box[0] - 0.5 - p * w - 1,
                   right = box[2] + 0.5 + p * w - 1;
      const double top = box[1] - 0.5 - p * h - 1,
                   bottom = box[3] + 0.5 + p * h - 1;
      const double s = options.output_size;
      const Eigen::Vector2d tl = Apply(warp.image_to_crop, left, top);
      const Eigen::Vector2d br = Apply(warp.image_to_crop, right, bottom);
      if (mode == ResizeMode::kWarp) {
        EXPECT_NEAR(tl.x(), -0.5, 1e-9);
        EXPECT_NEAR(tl.y(), -0.5, 1e-9);
        EXPECT_NEAR(br.x(), s - 0.5, 1e-9);
        EXPECT_NEAR(br.y(), s - 0.5, 1e-9);
      } else {
        // Uniform scale: the longer side spans the crop, both centred.
        const double scale = s / std::max(w, h) / (1 + 2 * p);
        EXPECT_NEAR(br.x() - tl.x(), scale * w * (1 + 2 * p), 1e-9);
        EXPECT_NEAR(br.y() - tl.y(), scale * h * (1 + 2 * p), 1e-9);
        EXPECT_NEAR(std::max(br.x() - tl.x(), br.y() - tl.y()), s, 1e-9);
        EXPECT_NEAR(0.5 * (tl.x() + br.x()), 0.5 * (s - 1), 1e-9);
        EXPECT_NEAR(0.5 * (tl.y() + br.y()), 0.5 * (s - 1), 1e-9);
      }
    }
  }
}

TEST(CropBoxTest, ScaleOneCropIsTheBoxRegionExactly) {
  std::mt19937 rng(7);
  cv::Mat image(120, 160, CV_8UC3);
  cv::randu(image, 0, 256);
  CropOptions options;
  options.output_size = 40;
  // A 40 x 40 box (one-based [31, 21] .. [70, 60]) is the 0-based region
  // x 30..69, y 20..59 at scale 1.
  cv::Mat crop;
  std::string error;
  ASSERT_TRUE(CropBox(image, {31, 21, 70, 60}, options, &crop, &error))
      << error;
  ASSERT_EQ(crop.size(), cv::Size(40, 40));
  EXPECT_EQ(cv::norm(crop, image(cv::Rect(30, 20, 40, 40)), cv::NORM_INF), 0);
  // With padding 0.5 a 20 x 20 box grows to 40 x 40 about its centre.
  options.context_padding = 0.5;
  ASSERT_TRUE(CropBox(image, {41, 31, 60, 50}, options, &crop, &error))
      << error;
  EXPECT_EQ(cv::norm(crop, image(cv::Rect(30, 20, 40, 40)), cv::NORM_INF), 0);
  // A shifted box gives a different region (the test can fail).
  ASSERT_TRUE(CropBox(image, {42, 31, 61, 50}, options, &crop, &error));
  EXPECT_GT(cv::norm(crop, image(cv::Rect(30, 20, 40, 40)), cv::NORM_INF), 0);
}

TEST(CropBoxTest, ResampledRampEqualsInverseTransform) {
  const cv::Mat ramp = CoordinateRamp(300, 200);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> x(2, 150), y(2, 100), size(3, 140);
  for (int trial = 0; trial < 50; ++trial) {
    const double x1 = x(rng), y1 = y(rng);
    const Box box = {x1, y1, std::min(298.0, x1 + size(rng)),
                     std::min(198.0, y1 + size(rng))};
    CropOptions options;
    options.output_size = 32 + trial;
    CropWarp warp;
    std::string error;
    ASSERT_TRUE(BoxCropWarp(box, options, &warp, &error)) << error;
    cv::Mat crop;
    ApplyCropWarp(ramp, warp, options, &crop);
    const Eigen::Matrix3d inverse = warp.image_to_crop.inverse();
    double worst = 0;
    for (int i = 0; i < crop.rows; ++i) {
      for (int j = 0; j < crop.cols; ++j) {
        const Eigen::Vector2d source = Apply(inverse, j, i);
        const cv::Vec2f v = crop.at<cv::Vec2f>(i, j);
        worst = std::max(
            {worst, std::abs(v[0] - source.x()), std::abs(v[1] - source.y())});
      }
    }
    // OpenCV's bilinear weights are quantised to 1/32 pixel.
    EXPECT_LT(worst, 1.0 / 32 + 1e-3) << "trial " << trial;
  }
}

TEST(CropBoxTest, BoxPartlyOutsideTheImage) {
  const cv::Mat ramp = CoordinateRamp(100, 80);
  // Box hangs over the left and top edges: one-based [-29, -9] .. [30, 50].
  const Box box = {-29, -9, 30, 50};
  for (BorderMode border : {BorderMode::kReplicate, BorderMode::kConstant}) {
    CropOptions options;
    options.output_size = 60;  // scale 1
    options.border = border;
    options.border_value = cv::Scalar(-7, -9);
    cv::Mat crop;
    std::string error;
    ASSERT_TRUE(CropBox(ramp, box, options, &crop, &error)) << error;
    int inside = 0, outside = 0;
    for (int i = 0; i < 60; ++i) {
      for (int j = 0; j < 60; ++j) {
        // Crop pixel (j, i) is image pixel (j - 30, i - 10).
        const int sx = j - 30, sy = i - 10;
        const cv::Vec2f v = crop.at<cv::Vec2f>(i, j);
        if (sx >= 0 && sy >= 0) {
          ++inside;
          EXPECT_FLOAT_EQ(v[0], sx);
          EXPECT_FLOAT_EQ(v[1], sy);
        } else if (border == BorderMode::kReplicate) {
          ++outside;
          EXPECT_FLOAT_EQ(v[0], std::max(sx, 0));
          EXPECT_FLOAT_EQ(v[1], std::max(sy, 0));
        } else {
          ++outside;
          EXPECT_FLOAT_EQ(v[0], -7);
          EXPECT_FLOAT_EQ(v[1], -9);
        }
      }
    }
    EXPECT_EQ(inside, 30 * 50);
    EXPECT_EQ(outside, 60 * 60 - 30 * 50);
  }
}

TEST(CropBoxTest, KeepAspectPadFillsOutsideTheScaledBox) {
  const cv::Mat ramp = CoordinateRamp(200, 200);
  // 80 x 20 box -> 40 x 10 in a 40 x 40 crop, rows 15..24 show the box.
  const Box box = {61, 91, 140, 110};
  CropOptions options;
  options.output_size = 40;
  options.resize = ResizeMode::kKeepAspectPad;
  options.border_value = cv::Scalar(-1, -2);
  cv::Mat crop;
  std::string error;
  ASSERT_TRUE(CropBox(ramp, box, options, &crop, &error)) << error;
  CropWarp warp;
  ASSERT_TRUE(BoxCropWarp(box, options, &warp, &error));
  EXPECT_EQ(warp.content, cv::Rect(0, 15, 40, 10));
  for (int i = 0; i < 40; ++i) {
    const cv::Vec2f v = crop.at<cv::Vec2f>(i, 20);
    if (i >= 15 && i < 25) {
      // Scale 0.5: crop row i samples image y = 99.5 + 2 (i - 19.5).
      EXPECT_NEAR(v[1], 99.5 + 2 * (i - 19.5), 0.1) << i;
    } else {
      EXPECT_EQ(v[0], -1) << i;
      EXPECT_EQ(v[1], -2) << i;
    }
  }
  // Context mode: the same scale, but the image continues above and below.
  options.resize = ResizeMode::kKeepAspectContext;
  ASSERT_TRUE(CropBox(ramp, box, options, &crop, &error));
  for (int i = 0; i < 40; ++i) {
    EXPECT_NEAR(crop.at<cv::Vec2f>(i, 20)[1], 99.5 + 2 * (i - 19.5), 0.1);
  }
}

TEST(CropBoxTest, ReusesTheOutputBuffer) {
  cv::Mat image(50, 50, CV_8UC3, cv::Scalar(1, 2, 3));
  CropOptions options;
  options.output_size = 32;
  cv::Mat crop;
  std::string error;
  ASSERT_TRUE(CropBox(image, {5, 5, 30, 40}, options, &crop, &error));
  const uchar* data = crop.data;
  ASSERT_TRUE(CropBox(image, {10, 2, 45, 20}, options, &crop, &error));
  EXPECT_EQ(crop.data, data);
}

TEST(CropBoxTest, RejectsDegenerateBoxesAndBadOptions) {
  cv::Mat image(50, 50, CV_8UC3, cv::Scalar::all(0));
  CropOptions options;
  cv::Mat crop;
  std::string error;
  EXPECT_FALSE(CropBox(image, {20, 10, 19, 30}, options, &crop, &error));
  EXPECT_NE(error.find("x2 < x1"), std::string::npos) << error;
  EXPECT_NE(error.find("[20 10 19 30]"), std::string::npos) << error;
  EXPECT_FALSE(CropBox(image, {20, 10, 30, 9.5}, options, &crop, &error));
  EXPECT_NE(error.find("y2 < y1"), std::string::npos) << error;
  EXPECT_FALSE(CropBox(image, {NAN, 10, 30, 20}, options, &crop, &error));
  EXPECT_NE(error.find("not finite"), std::string::npos) << error;
  EXPECT_TRUE(crop.empty());  // nothing written on failure
  // A one-pixel box (x1 == x2) is a valid inclusive box.
  EXPECT_TRUE(CropBox(image, {20, 10, 20, 10}, options, &crop, &error))
      << error;
  // Entirely outside the image.
  cv::Mat other;
  EXPECT_FALSE(CropBox(image, {51, 10, 60, 20}, options, &other, &error));
  EXPECT_NE(error.find("entirely outside"), std::string::npos) << error;
  EXPECT_FALSE(CropBox(image, {-20, 10, 0, 20}, options, &other, &error));
  EXPECT_TRUE(CropBox(image, {-20, 10, 1, 20}, options, &other, &error));
  EXPECT_FALSE(CropBox(cv::Mat(), {1, 1, 5, 5}, options, &other, &error));
  // Options.
  options.output_size = 0;
  EXPECT_EQ(options.Check().field, "output_size");
  EXPECT_FALSE(CropBox(image, {1, 1, 5, 5}, options, &other, &error));
  options.output_size = 224;
  options.context_padding = -0.1;
  EXPECT_EQ(options.Check().field, "context_padding");
  options.context_padding = 0.1;
  EXPECT_TRUE(options.Check().ok()) << options.Check().Message();
}

TEST(CropOptionsTest, ParsesModeNames) {
  for (ResizeMode m : {ResizeMode::kWarp, ResizeMode::kKeepAspectPad,
                       ResizeMode::kKeepAspectContext}) {
    ResizeMode parsed;
    ASSERT_TRUE(ParseResizeMode(ResizeModeName(m), &parsed));
    EXPECT_EQ(parsed, m);
  }
  for (BorderMode m : {BorderMode::kReplicate, BorderMode::kConstant}) {
    BorderMode parsed;
    ASSERT_TRUE(ParseBorderMode(BorderModeName(m), &parsed));
    EXPECT_EQ(parsed, m);
  }
  ResizeMode r;
  BorderMode b;
  EXPECT_FALSE(ParseResizeMode("stretch", &r));
  EXPECT_FALSE(ParseBorderMode("mirror", &b));
}

}  // namespace
}  // namespace posereg::augment
