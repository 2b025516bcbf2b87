// Homography quality on rendered data (src/render: procedural CAD and the
// software rasteriser). For objects of every class at random viewpoints,
// the crop warped by the fitted azimuth homography for d_a = +2 degrees is
// compared with the crop of the object re-rendered at a + 2 (same camera,
// same crop window): it must be closer (mean absolute error over the object
// mask) than the unwarped crop, and the homography for the wrong direction
// (d_a = -2) must be farther.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "src/augment/crop.h"
#include "src/augment/jitter.h"
#include "src/render/procedural_cad.h"
#include "src/render/rasterizer.h"
#include "src/util/random.h"

namespace posereg::augment {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;
constexpr int kImageSide = 256;
constexpr int kCropSide = 128;

render::ShadingModel TestShading(const render::Mesh& mesh, util::Random* rng) {
  render::ShadingModel s;
  for (size_t part = 0; part < mesh.parts.size(); ++part) {
    // One draw per statement: argument evaluation order is unspecified.
    Eigen::Vector3f albedo;
    for (int c = 0; c < 3; ++c) albedo[c] = rng->Uniform(0.2, 0.9);
    s.part_albedo.push_back(albedo);
    // Textured surfaces, so the interior of the object has structure that a
    // wrong warp displaces.
    s.part_texture_amount.push_back(0.6f);
    s.part_texture_frequency.push_back(6.0f);
    s.part_specular.push_back(0.0f);
    s.part_material.push_back(render::Material::kPaint);
  }
  s.ambient = Eigen::Vector3f(0.35f, 0.35f, 0.35f);
  s.lights.push_back(
      {Eigen::Vector3d(0.4, -0.6, 0.7).normalized(), {0.7f, 0.7f, 0.7f}});
  s.texture_seed = static_cast<uint32_t>(rng->Next());
  return s;
}

struct Rendering {
  cv::Mat colour;    // CV_32FC3, black background
  cv::Mat coverage;  // CV_32FC1
};

Rendering Render(const render::Mesh& mesh, const render::RenderView& view,
                 const render::ShadingModel& shading) {
  render::Rasterizer rasterizer;
  rasterizer.Rasterize(mesh, view, 2);
  Rendering r;
  rasterizer.Shade(mesh, view, shading, &r.colour, &r.coverage);
  return r;
}

double MaskedMae(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  const cv::Scalar mean = cv::mean(diff, mask);
  return (mean[0] + mean[1] + mean[2]) / 3;
}

TEST(AzimuthHomographyRenderTest, WarpedCropIsCloserToTheReRenderedCrop) {
  constexpr int kObjects = 24;  // two of each of the 12 classes
  util::Random rng(20261213);
  CropOptions crop;
  crop.output_size = kCropSide;
  crop.context_padding = 0.1;
  crop.border = BorderMode::kConstant;
  crop.border_value = cv::Scalar::all(0);
  double sum_warped = 0, sum_plain = 0, sum_wrong = 0;
  int improved = 0;
  for (int object = 0; object < kObjects; ++object) {
    const int class_id = object % 12;
    const render::Mesh mesh =
        render::MakeProceduralCad(class_id, object / 12, 7);
    const data::CadModel cad = mesh.ToCadModel();
    data::Viewpoint v;
    v.azimuth = rng.Uniform(0, 360);
    v.elevation = rng.Uniform(0, 35);
    v.theta = rng.Uniform(-10, 10);
    // Largest side 1: about 150 pixels at distance 20 (M f = 3000).
    v.distance = rng.Uniform(18, 24);
    v.px = kImageSide / 2 + rng.Uniform(-10, 10);
    v.py = kImageSide / 2 + rng.Uniform(-10, 10);
    v.has_fine = true;
    render::RenderView view;
    view.angles = {v.azimuth * kDeg, v.elevation * kDeg, v.theta * kDeg};
    view.camera.distance = v.distance;
    view.camera.px = v.px;
    view.camera.py = v.py;
    view.width = view.height = kImageSide;
    render::RenderView shifted = view;
    shifted.angles.azimuth += 2 * kDeg;
    const render::ShadingModel shading = TestShading(mesh, &rng);
    const Rendering original = Render(mesh, view, shading);
    const Rendering target = Render(mesh, shifted, shading);

    // The object's box from its mask, one-based inclusive.
    cv::Mat mask = original.coverage >= 0.5f;
    const cv::Rect r = cv::boundingRect(mask);
    ASSERT_GT(r.area(), 100) << "object " << object << " not in view";
    data::Object obj;
    obj.class_name = data::Pascal3dClasses()[class_id];
    obj.bbox = {r.x + 1.0, r.y + 1.0, 1.0 * (r.x + r.width),
                1.0 * (r.y + r.height)};
    obj.viewpoint = v;

    // Augmented crop (homography, re-centred window) and the same window
    // without the homography, on the original and the re-rendered image.
    std::string error;
    CropWarp warped, wrong;
    ASSERT_TRUE(
        AugmentedCropTransform(obj, cad, {2, 0, false}, crop, &warped, &error))
        << error;
    ASSERT_TRUE(
        AugmentedCropTransform(obj, cad, {-2, 0, false}, crop, &wrong, &error))
        << error;
    Eigen::Matrix3d h;
    ASSERT_TRUE(AzimuthHomography(v, cad, 2, &h, &error)) << error;
    const Eigen::Vector3d c = h * BoxCentre(obj.bbox).homogeneous();
    const CropWarp window =
        CropWarpAt(c.head<2>() / c.z(), BoxSize(obj.bbox), crop);

    cv::Mat a, w, u, b, mask_a, mask_w, mask_u, mask_b;
    ApplyCropWarp(original.colour, warped, crop, &a);
    ApplyCropWarp(original.colour, wrong, crop, &w);
    ApplyCropWarp(original.colour, window, crop, &u);
    ApplyCropWarp(target.colour, window, crop, &b);
    ApplyCropWarp(original.coverage, warped, crop, &mask_a);
    ApplyCropWarp(original.coverage, wrong, crop, &mask_w);
    ApplyCropWarp(original.coverage, window, crop, &mask_u);
    ApplyCropWarp(target.coverage, window, crop, &mask_b);
    // The union of the object's masks in all four crops.
    cv::Mat union_mask = (mask_a >= 0.5f) | (mask_w >= 0.5f) |
                         (mask_u >= 0.5f) | (mask_b >= 0.5f);
    const double mae_warped = MaskedMae(a, b, union_mask);
    const double mae_plain = MaskedMae(u, b, union_mask);
    const double mae_wrong = MaskedMae(w, b, union_mask);
    std::printf(
        "%-12s az %6.1f el %5.1f: MAE warped %.4f, unwarped %.4f, "
        "wrong-sign %.4f\n",
        obj.class_name.c_str(), v.azimuth, v.elevation, mae_warped, mae_plain,
        mae_wrong);
    sum_warped += mae_warped;
    sum_plain += mae_plain;
    sum_wrong += mae_wrong;
    if (mae_warped < mae_plain) ++improved;
  }
  std::printf(
      "mean MAE: warped %.4f, unwarped %.4f, wrong-sign %.4f; "
      "improved %d of %d\n",
      sum_warped / kObjects, sum_plain / kObjects, sum_wrong / kObjects,
      improved, kObjects);
  // The homography removes a clear part of the appearance change (measured:
  // mean 0.0182 against 0.0299 unwarped), on most objects (18 of 24; the
  // others are near ties on nearly symmetric or small-texture views).
  EXPECT_LT(sum_warped, 0.8 * sum_plain);
  EXPECT_GT(sum_wrong, sum_plain);
  EXPECT_GT(improved, kObjects / 2);
}

}  // namespace
}  // namespace posereg::augment
