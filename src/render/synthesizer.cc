#include "src/render/synthesizer.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <sstream>

namespace posereg::render {
namespace {

constexpr double kDegree = 3.14159265358979323846 / 180.0;

// HSV (h in degrees, s and v in [0, 1]) to RGB in [0, 1].
Eigen::Vector3f Hsv(double h, double s, double v) {
  h = std::fmod(std::fmod(h, 360.0) + 360.0, 360.0) / 60.0;
  const int i = static_cast<int>(h) % 6;
  const double f = h - std::floor(h);
  const double p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  double r = v, g = t, b = p;
  switch (i) {
    case 0:
      r = v;
      g = t;
      b = p;
      break;
    case 1:
      r = q;
      g = v;
      b = p;
      break;
    case 2:
      r = p;
      g = v;
      b = t;
      break;
    case 3:
      r = p;
      g = q;
      b = v;
      break;
    case 4:
      r = t;
      g = p;
      b = v;
      break;
    default:
      r = v;
      g = p;
      b = q;
      break;
  }
  return Eigen::Vector3f(r, g, b);
}

Eigen::Vector3d RandomUnit(util::Random* rng) {
  for (;;) {
    Eigen::Vector3d v(rng->Uniform(-1, 1), rng->Uniform(-1, 1),
                      rng->Uniform(-1, 1));
    const double n = v.norm();
    if (n > 1e-3 && n <= 1) return v / n;
  }
}

// Buffers reused across the images a thread renders (fresh memory is slow
// to touch on the target machines).
struct Workspace {
  Rasterizer rasterizer;
  cv::Mat colour, coverage, composite, occluder_mask;
};

Workspace& ThreadWorkspace() {
  thread_local Workspace workspace;
  return workspace;
}

// An occluder: a filled shape around a point inside the object's box.
void DrawOccluder(cv::Mat* mask, util::Random* rng,
                  const std::array<double, 4>& box) {
  const double bw = box[2] - box[0] + 1, bh = box[3] - box[1] + 1;
  const cv::Point centre(static_cast<int>(box[0] - 1 + rng->Uniform() * bw),
                         static_cast<int>(box[1] - 1 + rng->Uniform() * bh));
  const double size = std::max(bw, bh) * rng->Uniform(0.15, 0.4);
  const cv::Scalar white(255);
  switch (rng->Int(3)) {
    case 0: {
      const cv::Point half(static_cast<int>(size * rng->Uniform(0.4, 1.2)),
                           static_cast<int>(size * rng->Uniform(0.4, 1.2)));
      cv::rectangle(*mask, centre - half, centre + half, white, cv::FILLED);
      break;
    }
    case 1:
      cv::ellipse(*mask, centre,
                  cv::Size(static_cast<int>(size * rng->Uniform(0.4, 1.2)),
                           static_cast<int>(size * rng->Uniform(0.4, 1.2))),
                  rng->Uniform(0, 180), 0, 360, white, cv::FILLED);
      break;
    default: {
      std::vector<cv::Point> polygon;
      const int n = rng->Int(3, 6);
      for (int k = 0; k < n; ++k) {
        const double a = 6.283185307179586 * (k + rng->Uniform(0, 0.7)) / n;
        const double r = size * rng->Uniform(0.5, 1.3);
        polygon.emplace_back(centre.x + static_cast<int>(r * std::cos(a)),
                             centre.y + static_cast<int>(r * std::sin(a)));
      }
      cv::fillPoly(*mask, std::vector<std::vector<cv::Point>>{polygon}, white);
      break;
    }
  }
}

}  // namespace

util::OptionError SynthOptions::Check() const {
  // {field, " must be in <range>, got <value>"}.
  auto outside = [](const char* field, const char* range, double value) {
    std::ostringstream s;
    s << " must be in " << range << ", got " << value;
    return util::OptionError{field, s.str()};
  };
  if (width < 16 || width > 4096) return outside("width", "[16, 4096]", width);
  if (height < 16 || height > 4096)
    return outside("height", "[16, 4096]", height);
  if (supersample < 1 || supersample > 4)
    return outside("supersample", "[1, 4]", supersample);
  if (!(viewport > 0)) return {"viewport", " must be > 0"};
  if (!(fill_max > 0 && fill_max <= 2))
    return outside("fill_max", "(0, 2]", fill_max);
  if (!(fill_min > 0 && fill_min <= fill_max))
    return outside("fill_min", "(0, fill_max]", fill_min);
  if (!(truncation_probability >= 0 && truncation_probability <= 1))
    return outside("truncation_probability", "[0, 1]", truncation_probability);
  if (!(occlusion_probability >= 0 && occlusion_probability <= 1))
    return outside("occlusion_probability", "[0, 1]", occlusion_probability);
  if (!(occlusion_flag_fraction > 0 && occlusion_flag_fraction <= 1))
    return outside("occlusion_flag_fraction", "(0, 1]",
                   occlusion_flag_fraction);
  if (!(noise_sigma >= 0 && noise_sigma < 1))
    return outside("noise_sigma", "[0, 1)", noise_sigma);
  return {};
}

Synthesizer::Synthesizer(std::vector<std::vector<Mesh>> cad,
                         const BackgroundSource* backgrounds,
                         SynthOptions options)
    : cad_(std::move(cad)), backgrounds_(backgrounds), options_(options) {}

RenderView Synthesizer::ViewFromAnnotation(const data::Viewpoint& viewpoint,
                                           int width, int height) {
  RenderView view;
  view.angles = {viewpoint.azimuth * kDegree, viewpoint.elevation * kDegree,
                 viewpoint.theta * kDegree};
  view.camera.distance = viewpoint.distance;
  view.camera.focal = viewpoint.focal;
  view.camera.viewport = viewpoint.viewport;
  view.camera.px = viewpoint.px;
  view.camera.py = viewpoint.py;
  view.width = width;
  view.height = height;
  return view;
}

ShadingModel Synthesizer::RandomShading(int class_id, const Mesh& mesh,
                                        util::Random* rng) const {
  ShadingModel s;
  const size_t parts = mesh.parts.size();
  s.part_albedo.resize(parts);
  s.part_texture_amount.resize(parts);
  s.part_texture_frequency.resize(parts);
  s.part_specular.resize(parts);
  s.part_material.resize(parts);
  // One paint and one trim colour per instance, shared by the parts.
  Eigen::Vector3f paint;
  if (rng->Bernoulli(class_id == 5 ? 0.4 : 0.15)) {
    paint = Eigen::Vector3f::Constant(
        static_cast<float>(rng->Bernoulli(0.5) ? rng->Uniform(0.05, 0.25)
                                               : rng->Uniform(0.6, 0.95)));
  } else {
    paint = Hsv(rng->Uniform(0, 360), rng->Uniform(0.3, 0.9),
                rng->Uniform(0.35, 0.95));
  }
  const Eigen::Vector3f trim =
      Hsv(rng->Uniform(0, 360), rng->Uniform(0, 0.5), rng->Uniform(0.1, 0.9));
  const Eigen::Vector3f fabric = Hsv(
      rng->Uniform(0, 360), rng->Uniform(0.1, 0.6), rng->Uniform(0.3, 0.85));
  const Eigen::Vector3f wood = Hsv(
      rng->Uniform(18, 40), rng->Uniform(0.4, 0.75), rng->Uniform(0.3, 0.75));
  Eigen::Vector3f glass = Hsv(rng->Uniform(190, 230), rng->Uniform(0.2, 0.5),
                              rng->Uniform(0.12, 0.3));
  if (class_id == 3) {  // bottles: green, brown or clear-ish glass
    const int kind = rng->Int(3);
    glass = kind == 0 ? Hsv(rng->Uniform(90, 150), 0.7, rng->Uniform(0.25, 0.5))
            : kind == 1
                ? Hsv(rng->Uniform(20, 35), 0.8, rng->Uniform(0.25, 0.45))
                : Hsv(rng->Uniform(180, 220), 0.15, rng->Uniform(0.6, 0.85));
  }
  for (size_t p = 0; p < parts; ++p) {
    const Material m = mesh.parts[p].material;
    s.part_material[p] = m;
    float amount = static_cast<float>(rng->Uniform(0.05, 0.2));
    float frequency = static_cast<float>(rng->Uniform(3, 12));
    float specular = 0.15f;
    Eigen::Vector3f albedo = paint;
    switch (m) {
      case Material::kPaint:
        specular = static_cast<float>(rng->Uniform(0.1, 0.5));
        break;
      case Material::kTrim:
        albedo = trim;
        break;
      case Material::kGlass:
        albedo = glass;
        specular = 0.8f;
        amount = 0.05f;
        break;
      case Material::kRubber:
        albedo = Eigen::Vector3f::Constant(
            static_cast<float>(rng->Uniform(0.04, 0.1)));
        specular = 0.05f;
        break;
      case Material::kMetal:
        albedo = Eigen::Vector3f::Constant(
            static_cast<float>(rng->Uniform(0.45, 0.8)));
        specular = 0.6f;
        break;
      case Material::kWood:
        albedo = wood;
        amount = static_cast<float>(rng->Uniform(0.15, 0.35));
        frequency = static_cast<float>(rng->Uniform(4, 10));
        break;
      case Material::kFabric:
        albedo = fabric;
        specular = 0.02f;
        frequency = static_cast<float>(rng->Uniform(15, 40));
        break;
      case Material::kLight:
        albedo = Eigen::Vector3f(0.95f, 0.95f, 0.85f);
        amount = 0;
        break;
      case Material::kRedLight:
        albedo = Eigen::Vector3f(0.85f, 0.08f, 0.06f);
        amount = 0;
        break;
      default:
        break;
    }
    s.part_albedo[p] = albedo;
    s.part_texture_amount[p] = amount;
    s.part_texture_frequency[p] = frequency;
    s.part_specular[p] = specular;
  }
  const float ambient = static_cast<float>(rng->Uniform(0.2, 0.45));
  s.ambient = Eigen::Vector3f::Constant(ambient);
  s.shininess = static_cast<float>(rng->Uniform(10, 60));
  s.texture_seed = static_cast<uint32_t>(rng->Next());
  return s;
}

SynthSample Synthesizer::Render(int class_id, const PoseDegrees& pose,
                                uint64_t sample_seed) const {
  util::Random rng(sample_seed);
  const std::vector<Mesh>& instances = cad_.at(class_id);
  const int cad_index = rng.Int(static_cast<int>(instances.size()));
  const Mesh& mesh = instances[cad_index];
  const int w = options_.width, h = options_.height;
  double radius = 0;
  for (const auto& v : mesh.vertices) radius = std::max(radius, v.norm());

  Workspace& ws = ThreadWorkspace();
  const double fill = rng.Uniform(options_.fill_min, options_.fill_max);
  const double jitter_x = rng.Uniform(-1, 1), jitter_y = rng.Uniform(-1, 1);
  const bool truncate = rng.Bernoulli(options_.truncation_probability);
  const double shift_angle = rng.Uniform(0, 6.283185307179586);
  double shift = truncate ? rng.Uniform(0.3, 0.55) * std::min(w, h) : 0.0;

  RenderView view;
  view.width = w;
  view.height = h;
  view.angles = {pose.azimuth * kDegree, pose.elevation * kDegree,
                 pose.theta * kDegree};
  view.camera.focal = 1;
  view.camera.viewport = options_.viewport;
  // The bounding sphere's image diameter is about 2 M r / d pixels.
  view.camera.distance = std::max(
      2 * options_.viewport * radius / (fill * std::min(w, h)), 2.5 * radius);
  cv::Mat mask;
  // A shift that moves the whole object out is halved until some of it
  // stays in the image (the result still depends only on the seed).
  for (int attempt = 0; attempt < 6; ++attempt) {
    view.camera.px = (w + 1) / 2.0 + options_.centre_jitter * w * jitter_x +
                     shift * std::cos(shift_angle);
    view.camera.py = (h + 1) / 2.0 + options_.centre_jitter * h * jitter_y +
                     shift * std::sin(shift_angle);
    // The mask is the pixel-centre silhouette (one sample per pixel, the
    // same as RenderMask); the anti-aliased pass below only shades.
    ws.rasterizer.Rasterize(mesh, view, 1);
    mask = ws.rasterizer.Mask();
    if (cv::countNonZero(mask) >= 0.02 * w * h || shift == 0) break;
    shift *= 0.5;
  }
  ShadingModel shading = RandomShading(class_id, mesh, &rng);
  // Lights: a key light roughly from the camera's side and above, and 0-2
  // weaker fill lights from anywhere.
  {
    const Eigen::Vector3d towards_camera =
        so3::CameraCentre(view.angles.azimuth, view.angles.elevation, 1.0);
    ShadingModel& sh = shading;
    const Eigen::Vector3d key = (RandomUnit(&rng) + 0.9 * towards_camera +
                                 0.7 * Eigen::Vector3d::UnitZ())
                                    .normalized();
    const float key_intensity = static_cast<float>(rng.Uniform(0.6, 1.0));
    const Eigen::Vector3f tint(static_cast<float>(rng.Uniform(0.9, 1.1)), 1.0f,
                               static_cast<float>(rng.Uniform(0.9, 1.1)));
    sh.lights.push_back({key, key_intensity * tint});
    const int fills = rng.Int(0, 2);
    for (int k = 0; k < fills; ++k) {
      sh.lights.push_back(
          {RandomUnit(&rng), Eigen::Vector3f::Constant(
                                 static_cast<float>(rng.Uniform(0.1, 0.35)))});
    }
  }
  ws.rasterizer.Rasterize(mesh, view, options_.supersample);
  ws.rasterizer.Shade(mesh, view, shading, &ws.colour, &ws.coverage);
  const cv::Mat background = backgrounds_->Make(w, h, &rng);

  SynthSample sample;
  data::Object& object = sample.object;
  object.class_name = data::Pascal3dClasses()[class_id];
  object.cad_index = cad_index + 1;
  MaskBox(mask, &object.bbox);
  // Truncated exactly when the silhouette (union of the triangles, hence
  // inside the hull of their vertices) leaves the image [0.5, W + 0.5].
  {
    Eigen::Matrix3Xd points(3, mesh.vertices.size());
    for (size_t i = 0; i < mesh.vertices.size(); ++i)
      points.col(i) = mesh.vertices[i];
    const Eigen::Matrix2Xd uv =
        so3::ProjectPoints(points, view.angles, view.camera);
    for (Eigen::Index i = 0; i < uv.cols(); ++i) {
      if (!(uv(0, i) >= 0.5 && uv(0, i) <= w + 0.5 && uv(1, i) >= 0.5 &&
            uv(1, i) <= h + 0.5)) {
        object.truncated = true;
        break;
      }
    }
  }
  // Composite: premultiplied object colour over the background.
  ws.composite.create(h, w, CV_32FC3);
  for (int i = 0; i < h; ++i) {
    const cv::Vec3f* c = ws.colour.ptr<cv::Vec3f>(i);
    const float* a = ws.coverage.ptr<float>(i);
    const cv::Vec3f* b = background.ptr<cv::Vec3f>(i);
    cv::Vec3f* out = ws.composite.ptr<cv::Vec3f>(i);
    for (int j = 0; j < w; ++j) out[j] = c[j] + (1 - a[j]) * b[j];
  }
  // Occluders: patches textured with another background, over the object.
  sample.mask = mask.clone();
  const bool occlude = rng.Bernoulli(options_.occlusion_probability);
  if (occlude && object.bbox[2] >= object.bbox[0]) {
    ws.occluder_mask.create(h, w, CV_8UC1);
    ws.occluder_mask.setTo(0);
    const int count = rng.Int(1, 3);
    for (int k = 0; k < count; ++k)
      DrawOccluder(&ws.occluder_mask, &rng, object.bbox);
    const cv::Mat texture = backgrounds_->Make(w, h, &rng);
    const float shade = static_cast<float>(rng.Uniform(0.6, 1.1));
    int covered = 0, total = 0;
    for (int i = 0; i < h; ++i) {
      const uint8_t* o = ws.occluder_mask.ptr<uint8_t>(i);
      const cv::Vec3f* t = texture.ptr<cv::Vec3f>(i);
      cv::Vec3f* out = ws.composite.ptr<cv::Vec3f>(i);
      uint8_t* m = sample.mask.ptr<uint8_t>(i);
      for (int j = 0; j < w; ++j) {
        if (m[j]) ++total;
        if (!o[j]) continue;
        out[j] = t[j] * shade;
        if (m[j]) {
          ++covered;
          m[j] = 128;
        }
      }
    }
    sample.occluded_fraction =
        total > 0 ? static_cast<double>(covered) / total : 0;
    object.occluded =
        sample.occluded_fraction >= options_.occlusion_flag_fraction;
  }
  // Sensor noise (triangular, from the sample's generator) and 8-bit BGR.
  sample.image.create(h, w, CV_8UC3);
  const float sigma = static_cast<float>(options_.noise_sigma) * 255.0f;
  for (int i = 0; i < h; ++i) {
    const cv::Vec3f* in = ws.composite.ptr<cv::Vec3f>(i);
    cv::Vec3b* out = sample.image.ptr<cv::Vec3b>(i);
    for (int j = 0; j < w; ++j) {
      const uint64_t bits = rng.Next();
      for (int c = 0; c < 3; ++c) {
        const float u1 = ((bits >> (c * 20)) & 0x3FF) * (1.0f / 1024.0f);
        const float u2 = ((bits >> (c * 20 + 10)) & 0x3FF) * (1.0f / 1024.0f);
        const float noise = sigma * 1.2247f * (u1 + u2 - 1.0f);
        const float v = in[j][2 - c] * 255.0f + noise;  // RGB -> BGR
        out[j][c] = static_cast<uint8_t>(std::clamp(v + 0.5f, 0.0f, 255.0f));
      }
    }
  }
  data::Viewpoint vp;
  vp.azimuth = pose.azimuth;
  vp.elevation = pose.elevation;
  vp.theta = pose.theta;
  vp.distance = view.camera.distance;
  vp.focal = view.camera.focal;
  vp.viewport = view.camera.viewport;
  vp.px = view.camera.px;
  vp.py = view.camera.py;
  vp.azimuth_coarse = pose.azimuth;
  vp.elevation_coarse = pose.elevation;
  vp.has_fine = true;
  vp.has_coarse = true;
  object.viewpoint = vp;
  return sample;
}

bool MaskBox(const cv::Mat& mask, std::array<double, 4>* box) {
  int x0 = mask.cols, y0 = mask.rows, x1 = -1, y1 = -1;
  for (int i = 0; i < mask.rows; ++i) {
    const uint8_t* row = mask.ptr<uint8_t>(i);
    for (int j = 0; j < mask.cols; ++j) {
      if (!row[j]) continue;
      x0 = std::min(x0, j);
      x1 = std::max(x1, j);
      y0 = std::min(y0, i);
      y1 = std::max(y1, i);
    }
  }
  if (x1 < 0) {
    *box = {0, 0, -1, -1};
    return false;
  }
  *box = {x0 + 1.0, y0 + 1.0, x1 + 1.0, y1 + 1.0};
  return true;
}

}  // namespace posereg::render
