// Tests of src/augment/jitter.h:
// - the grid (162 samples by default, order, parsing),
// - every label equals the analytic rotation of the jittered angles, written
//   out independently here, for many random objects,
// - the tilt sign: rotating the projection by TiltTransform equals
//   projecting with theta + d (and the opposite sign does not),
// - each sample's warp agrees with its label: the CAD projections mapped by
//   the sample's 3 x 3 warp equal the projections under the label's
//   viewpoint up to the crop's scale and a translation (exactly for tilt and
//   flip; for azimuth shifts much closer than without the homography).
#include "src/augment/jitter.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>
#include <set>
#include <tuple>

#include "src/so3/pascal3d_camera.h"

namespace posereg::augment {
namespace {

constexpr double kDeg = so3::kPi / 180.0;

// The rotation of the conventions doc, R = Rz(t) Rx(e - 90) Rz(-a), written
// out entry by entry (angles in degrees), independent of so3::.
Eigen::Matrix3d ReferenceRotation(double a, double e, double t) {
  const double ca = std::cos(a * kDeg), sa = std::sin(a * kDeg);
  const double ce = std::cos((e - 90) * kDeg), se = std::sin((e - 90) * kDeg);
  const double ct = std::cos(t * kDeg), st = std::sin(t * kDeg);
  Eigen::Matrix3d rz_t, rx_e, rz_a;
  rz_t << ct, -st, 0, st, ct, 0, 0, 0, 1;
  rx_e << 1, 0, 0, 0, ce, -se, 0, se, ce;
  rz_a << ca, sa, 0, -sa, ca, 0, 0, 0, 1;  // Rz(-a)
  return rz_t * rx_e * rz_a;
}

data::Viewpoint RandomViewpoint(std::mt19937_64* rng) {
  std::uniform_real_distribution<double> azimuth(0, 360), elevation(-60, 80),
      theta(-30, 30), distance(4, 20), principal(100, 400);
  data::Viewpoint v;
  v.azimuth = azimuth(*rng);
  v.elevation = elevation(*rng);
  v.theta = theta(*rng);
  v.distance = distance(*rng);
  v.px = principal(*rng);
  v.py = principal(*rng);
  v.has_fine = true;
  return v;
}

// A random 3D point cloud in the unit cube (an asymmetric "CAD model").
data::CadModel RandomCad(std::mt19937_64* rng, int n) {
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  data::CadModel cad;
  cad.vertices.resize(3, n);
  for (int i = 0; i < n; ++i) {
    cad.vertices.col(i) =
        Eigen::Vector3d(u(*rng), 0.6 * u(*rng), 0.8 * u(*rng));
  }
  return cad;
}

TEST(JitterGridTest, DefaultGridIs9x9x2InDocumentedOrder) {
  const JitterOptions options;
  EXPECT_TRUE(options.Check().ok()) << options.Check().Message();
  const std::vector<JitterShift> shifts = EnumerateJitter(options);
  ASSERT_EQ(shifts.size(), 162u);
  EXPECT_EQ(options.SampleCount(), 162);
  std::set<std::tuple<double, double, bool>> distinct;
  for (const JitterShift& s : shifts) {
    distinct.insert({s.d_azimuth, s.d_theta, s.flip});
    EXPECT_GE(s.d_theta, -4);
    EXPECT_LE(s.d_theta, 4);
    EXPECT_GE(s.d_azimuth, -2);
    EXPECT_LE(s.d_azimuth, 2);
  }
  EXPECT_EQ(distinct.size(), 162u);
  // Order: flip, then azimuth, then tilt.
  EXPECT_EQ(shifts[0].d_azimuth, -2);
  EXPECT_EQ(shifts[0].d_theta, -4);
  EXPECT_FALSE(shifts[0].flip);
  EXPECT_EQ(shifts[1].d_theta, -3);
  EXPECT_EQ(shifts[9].d_azimuth, -1.5);
  EXPECT_TRUE(shifts[81].flip);
  EXPECT_EQ(shifts[40].d_azimuth, 0);  // the unjittered sample
  EXPECT_EQ(shifts[40].d_theta, 0);
}

TEST(JitterGridTest, RangeValuesIncludeTheEndWithoutDrift) {
  const std::vector<double> v = JitterRange{-2, 2, 0.1}.Values();
  ASSERT_EQ(v.size(), 41u);
  EXPECT_DOUBLE_EQ(v.back(), 2.0);
  EXPECT_NEAR(v[20], 0.0, 1e-15);
  EXPECT_EQ((JitterRange{-4, 4, 3}.Values()), (std::vector<double>{-4, -1, 2}));
  EXPECT_EQ((JitterRange{1.5, 1.5, 1}.Values()), (std::vector<double>{1.5}));
}

TEST(JitterParseTest, ParsesTheStringForm) {
  JitterOptions options;
  std::string error;
  ASSERT_TRUE(ParseJitterOptions("tilt=-4:4:1,azimuth=-2:2:0.5,flip=1",
                                 &options, &error))
      << error;
  EXPECT_EQ(options.SampleCount(), 162);
  ASSERT_TRUE(ParseJitterOptions(" tilt = -10:10:5 , flip=0", &options, &error))
      << error;
  EXPECT_EQ(options.tilt.Values(), (std::vector<double>{-10, -5, 0, 5, 10}));
  EXPECT_EQ(options.azimuth.Values().size(), 9u);  // default kept
  EXPECT_FALSE(options.flip);
  EXPECT_EQ(options.SampleCount(), 45);
  // Round trip through ToString.
  JitterOptions again;
  ASSERT_TRUE(ParseJitterOptions(options.ToString(), &again, &error)) << error;
  EXPECT_EQ(again.ToString(), options.ToString());
  ASSERT_TRUE(ParseJitterOptions("none", &options, &error));
  EXPECT_EQ(options.SampleCount(), 1);
  ASSERT_TRUE(ParseJitterOptions("azimuth=3", &options, &error));
  EXPECT_EQ(options.azimuth.Values(), (std::vector<double>{3}));
  ASSERT_TRUE(ParseJitterOptions("", &options, &error));
  EXPECT_EQ(options.SampleCount(), 162);
}

TEST(JitterParseTest, RejectsBadStringsWithTheKeyNamed) {
  JitterOptions options;
  options.flip = false;
  std::string error;
  struct Case {
    const char* text;
    const char* expected;
  };
  for (const Case& c :
       {Case{"tilt=4:-4:1", "min > max"}, Case{"tilt=-4:4:0", "step > 0"},
        Case{"azimuth=-2:2", "azimuth value '-2:2'"},
        Case{"azimuth=a:2:1", "azimuth value"},
        Case{"roll=1", "unknown key 'roll'"},
        Case{"flip=yes", "flip value 'yes'"}, Case{"tilt=1,tilt=2", "repeated"},
        Case{"tilt", "not key=value"}, Case{"tilt=-200:0:1", "[-180, 180]"},
        Case{"tilt=-180:180:0.001", "more than"}}) {
    EXPECT_FALSE(ParseJitterOptions(c.text, &options, &error)) << c.text;
    EXPECT_NE(error.find(c.expected), std::string::npos)
        << c.text << " -> " << error;
    EXPECT_FALSE(options.flip) << "options changed on failure";
  }
}

TEST(JitterLabelTest, LabelsAreTheAnalyticJitteredRotations) {
  std::mt19937_64 rng(1);
  const JitterOptions options;
  double worst = 0, worst_angles = 0;
  int checked = 0;
  for (int object = 0; object < 300; ++object) {
    const data::Viewpoint v = RandomViewpoint(&rng);
    const std::vector<JitterSample> samples = EnumerateJitter(options, v);
    ASSERT_EQ(samples.size(), 162u);
    for (const JitterSample& s : samples) {
      const double a = v.azimuth + s.shift.d_azimuth;
      const double t = v.theta + s.shift.d_theta;
      const Eigen::Matrix3d unflipped = ReferenceRotation(a, v.elevation, t);
      // Flip: mirror the object and the image, F R F with F = diag(-1,1,1),
      // which is also R(-a, e, -t).
      const Eigen::Matrix3d F = Eigen::Vector3d(-1, 1, 1).asDiagonal();
      const Eigen::Matrix3d expected =
          s.shift.flip ? Eigen::Matrix3d(F * unflipped * F) : unflipped;
      worst = std::max(worst, (s.rotation - expected).cwiseAbs().maxCoeff());
      if (s.shift.flip) {
        worst = std::max(worst,
                         (s.rotation - ReferenceRotation(-a, v.elevation, -t))
                             .cwiseAbs()
                             .maxCoeff());
        worst = std::max(
            worst,
            (s.rotation - so3::FlipRotation(unflipped)).cwiseAbs().maxCoeff());
      }
      // The label's angles are in range and rebuild the label's rotation.
      EXPECT_GE(s.viewpoint.azimuth, 0);
      EXPECT_LT(s.viewpoint.azimuth, 360);
      EXPECT_GT(s.viewpoint.theta, -180);
      EXPECT_LE(s.viewpoint.theta, 180);
      EXPECT_EQ(s.viewpoint.elevation, v.elevation);
      EXPECT_EQ(s.viewpoint.distance, v.distance);
      worst_angles = std::max(
          worst_angles,
          (ReferenceRotation(s.viewpoint.azimuth, s.viewpoint.elevation,
                             s.viewpoint.theta) -
           expected)
              .cwiseAbs()
              .maxCoeff());
      ++checked;
    }
  }
  EXPECT_EQ(checked, 300 * 162);
  EXPECT_LT(worst, 1e-12);
  EXPECT_LT(worst_angles, 1e-12);
}

TEST(JitterLabelTest, WrapsAngles) {
  EXPECT_DOUBLE_EQ(WrapAzimuthDegrees(-1), 359);
  EXPECT_DOUBLE_EQ(WrapAzimuthDegrees(361.5), 1.5);
  EXPECT_EQ(WrapAzimuthDegrees(-1e-18), 0);
  EXPECT_DOUBLE_EQ(WrapThetaDegrees(181), -179);
  EXPECT_DOUBLE_EQ(WrapThetaDegrees(-180), 180);
  EXPECT_DOUBLE_EQ(WrapThetaDegrees(-181), 179);
  data::Viewpoint v;
  v.azimuth = 359;
  v.theta = 178;
  const JitterSample s = JitterLabel(v, {2, 4, false});
  EXPECT_DOUBLE_EQ(s.viewpoint.azimuth, 1);
  EXPECT_DOUBLE_EQ(s.viewpoint.theta, -178);
  const JitterSample f = JitterLabel(v, {2, 4, true});
  EXPECT_DOUBLE_EQ(f.viewpoint.azimuth, 359);
  EXPECT_DOUBLE_EQ(f.viewpoint.theta, 178);
}

// Rotating the projections of (a, e, t) about the principal point with
// TiltTransform(d) gives the projections of (a, e, t + d).
TEST(TiltSignTest, RotatingTheProjectionEqualsProjectingWithThetaPlusD) {
  std::mt19937_64 rng(2);
  double worst = 0, worst_wrong_sign = 1e300;
  for (int trial = 0; trial < 200; ++trial) {
    const data::Viewpoint v = RandomViewpoint(&rng);
    const data::CadModel cad = RandomCad(&rng, 50);
    const Eigen::Matrix2Xd p =
        ProjectCadPixels(cad.vertices, v, v.azimuth, v.elevation, v.theta);
    const Eigen::Vector2d principal(v.px - 1, v.py - 1);  // 0-based
    for (double d : {-4.0, -2.5, -1.0, 1.0, 3.0, 4.0, 30.0}) {
      const Eigen::Matrix2Xd target = ProjectCadPixels(
          cad.vertices, v, v.azimuth, v.elevation, v.theta + d);
      const Eigen::Matrix3d m = TiltTransform(principal, d);
      const Eigen::Matrix3d wrong = TiltTransform(principal, -d);
      double max_err = 0, max_wrong = 0;
      for (int i = 0; i < p.cols(); ++i) {
        const Eigen::Vector2d q =
            m.topLeftCorner<2, 2>() * p.col(i) + m.topRightCorner<2, 1>();
        const Eigen::Vector2d w = wrong.topLeftCorner<2, 2>() * p.col(i) +
                                  wrong.topRightCorner<2, 1>();
        max_err = std::max(max_err, (q - target.col(i)).norm());
        max_wrong = std::max(max_wrong, (w - target.col(i)).norm());
      }
      worst = std::max(worst, max_err);
      worst_wrong_sign = std::min(worst_wrong_sign, max_wrong);
    }
  }
  EXPECT_LT(worst, 1e-8);            // pixels
  EXPECT_GT(worst_wrong_sign, 0.5);  // the opposite sign is visibly wrong
}

TEST(TiltSignTest, MatchesOpenCvRotationMatrixWithPositiveAngle) {
  const Eigen::Matrix3d m = TiltTransform({30, 40}, 3.5);
  const cv::Mat cv_m = cv::getRotationMatrix2D(cv::Point2f(30, 40), 3.5, 1.0);
  for (int r = 0; r < 2; ++r) {
    for (int c = 0; c < 3; ++c) {
      EXPECT_NEAR(m(r, c), cv_m.at<double>(r, c), 1e-5);
    }
  }
}

// The sample's warp applied to the CAD projections at the source pose,
// compared with the projections at the label's pose mapped only by the
// crop's scale: their difference must be one constant translation (which
// the box crop discards). Returns the RMS of the difference about its mean.
double WarpLabelMismatch(const data::CadModel& cad, const data::Viewpoint& v,
                         const JitterSample& sample, const CropWarp& warp,
                         const Eigen::Vector2d& crop_scale) {
  const Eigen::Matrix2Xd source =
      ProjectCadPixels(cad.vertices, v, v.azimuth, v.elevation, v.theta);
  // The label's pose; for flips the mirrored object (x -> -x) seen at the
  // flipped viewpoint is the mirror image of the original.
  Eigen::Matrix3Xd label_vertices = cad.vertices;
  if (sample.shift.flip) label_vertices.row(0) *= -1;
  const Eigen::Matrix2Xd label =
      ProjectCadPixels(label_vertices, v, sample.viewpoint.azimuth,
                       sample.viewpoint.elevation, sample.viewpoint.theta);
  Eigen::Matrix2Xd difference(2, source.cols());
  for (int i = 0; i < source.cols(); ++i) {
    const Eigen::Vector3d q = warp.image_to_crop * source.col(i).homogeneous();
    difference.col(i) =
        q.head<2>() / q.z() - crop_scale.cwiseProduct(label.col(i));
  }
  const Eigen::Vector2d mean = difference.rowwise().mean();
  return std::sqrt((difference.colwise() - mean).squaredNorm() / source.cols());
}

// Points on a random plane through the object: a homography between two
// views of them is exact.
data::CadModel RandomPlanarCad(std::mt19937_64* rng, int n) {
  std::normal_distribution<double> g(0, 1);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  const Eigen::Vector3d e1 =
      Eigen::Vector3d(g(*rng), g(*rng), g(*rng)).normalized();
  const Eigen::Vector3d e2 =
      (Eigen::Vector3d(g(*rng), g(*rng), g(*rng)).cross(e1)).normalized();
  data::CadModel cad;
  cad.vertices.resize(3, n);
  for (int i = 0; i < n; ++i) cad.vertices.col(i) = u(*rng) * e1 + u(*rng) * e2;
  return cad;
}

struct WarpLabelStats {
  double worst_no_azimuth = 0;  // max mismatch over samples with d_a = 0
  double worst_with_h = 0;      // max over samples with d_a != 0
  double mean_with_h = 0;
  double mean_without_h = 0;  // the same samples, homography left out
  int azimuth_samples = 0;
};

// Runs every sample of the default grid for `objects` random objects and
// measures WarpLabelMismatch. Also checks that AugmentedCropper and the
// single-sample AugmentedCropTransform agree (on the first few objects).
WarpLabelStats CheckWarpsAgainstLabels(bool planar, int objects,
                                       uint64_t seed) {
  std::mt19937_64 rng(seed);
  const JitterOptions jitter;
  CropOptions crop;
  crop.output_size = 224;
  crop.context_padding = 0.1;
  WarpLabelStats stats;
  for (int object = 0; object < objects; ++object) {
    const data::Viewpoint v = RandomViewpoint(&rng);
    const data::CadModel cad =
        planar ? RandomPlanarCad(&rng, 100) : RandomCad(&rng, 200);
    const Eigen::Matrix2Xd p =
        ProjectCadPixels(cad.vertices, v, v.azimuth, v.elevation, v.theta);
    data::Object obj;
    obj.class_name = "car";
    obj.viewpoint = v;
    // The projected CAD's box, one-based.
    const Eigen::Vector2d lo = p.rowwise().minCoeff(),
                          hi = p.rowwise().maxCoeff();
    obj.bbox = {lo.x() + 1, lo.y() + 1, hi.x() + 1, hi.y() + 1};
    const Eigen::Vector2d size = BoxSize(obj.bbox) * (1 + 2 * 0.1);
    const Eigen::Vector2d scale(224 / size.x(), 224 / size.y());
    cv::Mat image(800, 800, CV_8UC3);
    AugmentedCropper cropper(jitter, crop);
    EXPECT_EQ(cropper.Error(), "");
    std::string error;
    EXPECT_TRUE(cropper.Reset(image, obj, cad, &error)) << error;
    EXPECT_EQ(cropper.size(), 162);
    for (int k = 0; k < cropper.size(); ++k) {
      const JitterSample& s = cropper.sample(k);
      const double mismatch =
          WarpLabelMismatch(cad, v, s, cropper.warp(k), scale);
      if (s.shift.d_azimuth == 0) {
        stats.worst_no_azimuth = std::max(stats.worst_no_azimuth, mismatch);
      } else {
        // The same sample without the homography.
        CropWarp plain;
        EXPECT_TRUE(JitterCropWarp(obj.bbox, Eigen::Matrix3d::Identity(),
                                   {0, s.shift.d_theta, s.shift.flip}, crop,
                                   &plain, &error));
        stats.worst_with_h = std::max(stats.worst_with_h, mismatch);
        stats.mean_with_h += mismatch;
        stats.mean_without_h += WarpLabelMismatch(cad, v, s, plain, scale);
        ++stats.azimuth_samples;
      }
      if (object < 3) {
        CropWarp single;
        EXPECT_TRUE(
            AugmentedCropTransform(obj, cad, s.shift, crop, &single, &error))
            << error;
        EXPECT_LT((single.image_to_crop - cropper.warp(k).image_to_crop)
                      .cwiseAbs()
                      .maxCoeff(),
                  1e-12);
      }
    }
  }
  stats.mean_with_h /= std::max(1, stats.azimuth_samples);
  stats.mean_without_h /= std::max(1, stats.azimuth_samples);
  return stats;
}

// Tilt and flip are exact image transforms of the label; for a 3D point
// cloud the azimuth homography can only approximate the parallax, but it
// must reduce the mismatch.
TEST(JitterWarpTest, EverySampleWarpAgreesWithItsLabel) {
  const WarpLabelStats stats = CheckWarpsAgainstLabels(false, 20, 3);
  std::printf(
      "3D cloud: d_a = 0 worst %.2e px; d_a != 0 mean %.4f px with H, %.4f "
      "without\n",
      stats.worst_no_azimuth, stats.mean_with_h, stats.mean_without_h);
  EXPECT_LT(stats.worst_no_azimuth, 1e-7);  // crop pixels
  ASSERT_EQ(stats.azimuth_samples, 20 * 8 * 9 * 2);
  EXPECT_LT(stats.mean_with_h, stats.mean_without_h);
}

// For a planar object the homography is exact, so every sample, azimuth
// shifts included, must reproduce its label's projection: this checks the
// direction of H and its composition with tilt, re-centring, crop and flip.
TEST(JitterWarpTest, PlanarObjectWarpsMatchLabelsExactly) {
  const WarpLabelStats stats = CheckWarpsAgainstLabels(true, 20, 8);
  std::printf(
      "plane: d_a = 0 worst %.2e px; d_a != 0 worst %.2e px with H, mean "
      "%.4f px without\n",
      stats.worst_no_azimuth, stats.worst_with_h, stats.mean_without_h);
  EXPECT_LT(stats.worst_no_azimuth, 1e-7);
  EXPECT_LT(stats.worst_with_h, 1e-5);
  EXPECT_GT(stats.mean_without_h, 0.1);  // so the check can fail
}

TEST(JitterWarpTest, AzimuthHomographyErrors) {
  std::mt19937_64 rng(4);
  data::Viewpoint v = RandomViewpoint(&rng);
  const data::CadModel cad = RandomCad(&rng, 30);
  Eigen::Matrix3d h;
  std::string error;
  ASSERT_TRUE(AzimuthHomography(v, cad, 0, &h, &error));
  EXPECT_TRUE(h.isIdentity());
  ASSERT_TRUE(AzimuthHomography(v, cad, 2, &h, &error)) << error;
  EXPECT_FALSE(h.isIdentity(1e-6));
  EXPECT_EQ(h(2, 2), 1);
  data::CadModel tiny;
  tiny.vertices = cad.vertices.leftCols(3);
  EXPECT_FALSE(AzimuthHomography(v, tiny, 2, &h, &error));
  EXPECT_NE(error.find("need 4"), std::string::npos) << error;
  v.distance = 0;
  EXPECT_FALSE(AzimuthHomography(v, cad, 2, &h, &error));
  EXPECT_NE(error.find("distance"), std::string::npos) << error;
  // Without a camera only the unshifted azimuth works.
  data::Object obj;
  obj.bbox = {10, 10, 50, 60};
  obj.viewpoint = v;
  cv::Mat image(100, 100, CV_8UC3, cv::Scalar::all(0)), out;
  EXPECT_TRUE(RenderAugmentedCrop(image, obj, cad, JitterShift{0, 3, true},
                                  CropOptions(), &out, &error))
      << error;
  EXPECT_FALSE(RenderAugmentedCrop(image, obj, cad, JitterShift{1, 0, false},
                                   CropOptions(), &out, &error));
  AugmentedCropper cropper{JitterOptions(), CropOptions()};
  EXPECT_FALSE(cropper.Reset(image, obj, cad, &error));
  EXPECT_EQ(cropper.size(), 0);
  JitterOptions no_azimuth;
  no_azimuth.azimuth = {0, 0, 1};
  AugmentedCropper tilt_only(no_azimuth, CropOptions());
  EXPECT_TRUE(tilt_only.Reset(image, obj, cad, &error)) << error;
  EXPECT_EQ(tilt_only.size(), 18);
  obj.viewpoint.reset();
  EXPECT_FALSE(tilt_only.Reset(image, obj, cad, &error));
  EXPECT_NE(error.find("no viewpoint"), std::string::npos) << error;
}

// A flipped crop is the mirror image of the unflipped one.
TEST(JitterWarpTest, FlippedCropIsTheMirroredCrop) {
  cv::Mat image(120, 160, CV_8UC3);
  cv::randu(image, 0, 256);
  data::Object obj;
  obj.bbox = {30.5, 20, 110, 90};
  data::Viewpoint v;
  v.azimuth = 30;
  obj.viewpoint = v;
  CropOptions crop;
  crop.output_size = 64;
  cv::Mat plain, flipped, mirrored;
  std::string error;
  const data::CadModel no_cad;
  ASSERT_TRUE(RenderAugmentedCrop(image, obj, no_cad, JitterShift{0, 2, false},
                                  crop, &plain, &error));
  ASSERT_TRUE(RenderAugmentedCrop(image, obj, no_cad, JitterShift{0, 2, true},
                                  crop, &flipped, &error));
  cv::flip(plain, mirrored, 1);
  // Equal up to OpenCV's 1/32-pixel coordinate quantisation.
  cv::Mat diff;
  cv::absdiff(flipped, mirrored, diff);
  EXPECT_LT(cv::mean(diff)[0], 2.0);
  cv::absdiff(flipped, plain, diff);
  EXPECT_GT(cv::mean(diff)[0], 20.0);  // and not the unflipped crop
}

}  // namespace
}  // namespace posereg::augment
