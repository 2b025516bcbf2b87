// The pose overlay of `posereg predict --draw` (src/render/pose_overlay.h):
// its scaled orthographic projection, fitted to the box, must put the CAD
// model where the renderer drew it. On rendered objects, the silhouette of
// the CAD model projected at the ANNOTATED rotation must overlap the
// rendered mask well, and clearly better than at a wrong rotation or with
// the image y axis not flipped (a sign error in the projection).
#include "src/render/pose_overlay.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "src/data/pascal3d_reader.h"
#include "src/data/pascal3d_types.h"
#include "src/render/dataset_generator.h"
#include "src/render/dataset_readback.h"
#include "src/so3/pascal3d_camera.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::render {
namespace {

namespace fs = std::filesystem;
constexpr double kDeg = 3.14159265358979323846 / 180.0;

// The filled silhouette of the CAD model's faces at `pixels`.
cv::Mat Silhouette(const Eigen::Matrix2Xd& pixels,
                   const Eigen::Matrix3Xi& faces, cv::Size size) {
  cv::Mat mask(size, CV_8UC1, cv::Scalar(0));
  for (Eigen::Index f = 0; f < faces.cols(); ++f) {
    cv::Point p[3];
    for (int k = 0; k < 3; ++k) {
      p[k] =
          cv::Point(static_cast<int>(std::lround(pixels(0, faces(k, f)) * 16)),
                    static_cast<int>(std::lround(pixels(1, faces(k, f)) * 16)));
    }
    cv::fillConvexPoly(mask, p, 3, cv::Scalar(255), cv::LINE_8, 4);
  }
  return mask;
}

double IoU(const cv::Mat& a, const cv::Mat& b) {
  const double inter = cv::countNonZero(a & b);
  const double uni = cv::countNonZero(a | b);
  return uni > 0 ? inter / uni : 0;
}

TEST(PoseOverlayTest, OrthographicFitToTheBoxMatchesTheRenderedSilhouette) {
  const test_util::ScopedTempDir temp_dir("posereg_pose_overlay");
  const std::string& dir = temp_dir.path();
  RenderDatasetOptions o;
  o.out_dir = dir;
  o.classes = {0, 5, 6, 11};  // aeroplane, car, chair, tvmonitor
  o.images_per_class = 3;
  o.split = "val";
  o.seed = 4;
  o.cad_per_class = 2;
  o.image_format = "png";
  o.show_progress = false;
  o.threads = 1;
  o.synth.width = o.synth.height = 160;
  RenderDatasetStats stats;
  std::string error;
  ASSERT_TRUE(RenderDataset(o, &stats, &error)) << error;

  double sum_true = 0, sum_wrong = 0, sum_unflipped = 0, worst_true = 1;
  int count = 0;
  for (int class_id : o.classes) {
    const std::string cls = data::Pascal3dClasses()[class_id];
    std::vector<data::CadModel> cads;
    ASSERT_TRUE(
        data::ReadCadMat(dir + "/CAD/" + cls + ".mat", cls, &cads, &error))
        << error;
    for (const auto& entry :
         fs::directory_iterator(dir + "/Annotations/" + cls + "_imagenet")) {
      data::Record record;
      ASSERT_TRUE(ReadRecordMat(entry.path().string(), &record, &error))
          << error;
      const data::Object& object = record.objects.at(0);
      ASSERT_TRUE(object.viewpoint.has_value());
      const data::Viewpoint& v = *object.viewpoint;
      const data::CadModel& cad = cads.at(object.cad_index - 1);
      const std::string stem = entry.path().stem().string();
      cv::Mat mask =
          cv::imread(dir + "/Masks/" + cls + "_imagenet/" + stem + ".png",
                     cv::IMREAD_GRAYSCALE);
      ASSERT_FALSE(mask.empty()) << stem;
      mask = mask > 0;
      const auto& b = object.bbox;
      const Eigen::Vector2d box_min(b[0] - 1.5, b[1] - 1.5),
          box_max(b[2] - 0.5, b[3] - 0.5);
      auto silhouette = [&](const Eigen::Matrix3d& R) {
        Eigen::Vector2d origin;
        double scale = 0;
        EXPECT_TRUE(FitOrthographicToBox(R, cad.vertices, box_min, box_max,
                                         &origin, &scale));
        const Eigen::Matrix2Xd px =
            ProjectOrthographic(R, cad.vertices, origin, scale);
        // Inside the box, as documented.
        EXPECT_GE(px.row(0).minCoeff(), box_min.x() - 1e-9);
        EXPECT_LE(px.row(0).maxCoeff(), box_max.x() + 1e-9);
        EXPECT_GE(px.row(1).minCoeff(), box_min.y() - 1e-9);
        EXPECT_LE(px.row(1).maxCoeff(), box_max.y() + 1e-9);
        return Silhouette(px, cad.faces, mask.size());
      };
      const Eigen::Matrix3d R = so3::ViewpointToRotation(
          v.azimuth * kDeg, v.elevation * kDeg, v.theta * kDeg);
      const double iou_true = IoU(silhouette(R), mask);
      // 50 degrees more azimuth, or the projection without the y flip
      // (mirror the silhouette about the box's horizontal centre line).
      const double iou_wrong =
          IoU(silhouette(so3::ViewpointToRotation(
                  (v.azimuth + 50) * kDeg, v.elevation * kDeg, v.theta * kDeg)),
              mask);
      cv::Mat unflipped;
      const cv::Mat s = silhouette(R);
      const double cy = 0.5 * (box_min.y() + box_max.y());
      const cv::Mat mirror = (cv::Mat_<double>(2, 3) << 1, 0, 0, 0, -1, 2 * cy);
      cv::warpAffine(s, unflipped, mirror, s.size(), cv::INTER_NEAREST);
      const double iou_unflipped = IoU(unflipped, mask);
      sum_true += iou_true;
      sum_wrong += iou_wrong;
      sum_unflipped += iou_unflipped;
      worst_true = std::min(worst_true, iou_true);
      ++count;
    }
  }
  ASSERT_EQ(count, 12);
  std::printf(
      "mean IoU: annotated %.3f, azimuth + 50 %.3f, y not flipped %.3f; worst "
      "%.3f\n",
      sum_true / count, sum_wrong / count, sum_unflipped / count, worst_true);
  // Measured: mean 0.933, worst 0.850 (a thin aeroplane); the wrong poses
  // below 0.5.
  EXPECT_GT(sum_true / count, 0.88);
  EXPECT_GT(worst_true, 0.75);
  EXPECT_GT(sum_true / count, sum_wrong / count + 0.1);
  EXPECT_GT(sum_true / count, sum_unflipped / count + 0.1);
}

TEST(PoseOverlayTest, DrawnImageIsEnlargedAndShowsTheAxesAndText) {
  const cv::Mat image(100, 150, CV_8UC3, cv::Scalar(128, 128, 128));
  PoseOverlay overlay;
  overlay.rotation = so3::ViewpointToRotation(30 * kDeg, 10 * kDeg, 0.0);
  overlay.box = {41, 21, 110, 80};
  overlay.text = {"car", "azimuth 30.00"};
  const cv::Mat drawn = DrawPoseOverlay(image, overlay, 480);
  // 150 px enlarged by ceil(480 / 150) = 4.
  EXPECT_EQ(drawn.cols, 600);
  EXPECT_EQ(drawn.rows, 400);
  // Dark text panel at the top left, the input's grey elsewhere far away.
  const cv::Vec3b corner = drawn.at<cv::Vec3b>(2, 2);
  EXPECT_LT(corner[0], 60);
  EXPECT_EQ(drawn.at<cv::Vec3b>(395, 595), cv::Vec3b(128, 128, 128));
  // The object z axis points up in the image at elevation 10: blue pixels
  // straight above the box centre.
  const double cx = 4 * (0.5 * (41 + 110) - 1) + 1.5,
               cy = 4 * (0.5 * (21 + 80) - 1) + 1.5;
  const double length = 0.4 * 4 * 60;
  const cv::Vec3b z_colour(255, 110, 30);
  int blue = 0;
  for (int y = static_cast<int>(cy - 0.8 * length); y < cy - 0.3 * length;
       ++y) {
    for (int dx = -2; dx <= 2; ++dx) {
      if (drawn.at<cv::Vec3b>(y, static_cast<int>(cx) + dx) == z_colour) ++blue;
    }
  }
  EXPECT_GT(blue, 20);
}

}  // namespace
}  // namespace posereg::render
