#include "src/augment/jitter.h"

#include <cmath>
#include <cstdlib>
#include <map>
#include <opencv2/calib3d.hpp>
#include <sstream>

#include "src/so3/pascal3d_camera.h"

namespace posereg::augment {
namespace {

constexpr double kDegree = so3::kPi / 180.0;

std::string Trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  const size_t e = s.find_last_not_of(" \t");
  return s.substr(b, e - b + 1);
}

std::vector<std::string> Split(const std::string& s, char separator) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    const size_t end = s.find(separator, start);
    parts.push_back(s.substr(start, end - start));
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return parts;
}

bool ParseNumber(const std::string& text, double* value) {
  const std::string t = Trim(text);
  if (t.empty()) return false;
  char* end = nullptr;
  const double v = std::strtod(t.c_str(), &end);
  if (end != t.c_str() + t.size() || !std::isfinite(v)) return false;
  *value = v;
  return true;
}

// "min:max:step" or "value".
bool ParseRange(const std::string& text, JitterRange* range) {
  const std::vector<std::string> parts = Split(text, ':');
  JitterRange r;
  if (parts.size() == 1) {
    if (!ParseNumber(parts[0], &r.min)) return false;
    r.max = r.min;
    r.step = 1;
  } else if (parts.size() == 3) {
    if (!ParseNumber(parts[0], &r.min) || !ParseNumber(parts[1], &r.max) ||
        !ParseNumber(parts[2], &r.step)) {
      return false;
    }
  } else {
    return false;
  }
  *range = r;
  return true;
}

std::string RangeText(const JitterRange& r) {
  std::ostringstream s;
  s.precision(12);
  s << r.min << ":" << r.max << ":" << r.step;
  return s.str();
}

// {name, " range ... <why>"} when the range is not usable, else ok.
util::OptionError CheckRange(const char* name, const JitterRange& r) {
  std::ostringstream s;
  s << " range " << RangeText(r);
  if (!std::isfinite(r.min) || !std::isfinite(r.max) ||
      !std::isfinite(r.step)) {
    s << " is not finite";
  } else if (r.min > r.max) {
    s << " has min > max";
  } else if (r.step <= 0) {
    s << " needs step > 0";
  } else if (std::abs(r.min) > 180 || std::abs(r.max) > 180) {
    s << " leaves [-180, 180] degrees";
  } else if ((r.max - r.min) / r.step + 1 > kMaxJitterSamples) {
    s << " has more than " << kMaxJitterSamples << " values";
  } else {
    return {};
  }
  return {name, s.str()};
}

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

}  // namespace

double WrapAzimuthDegrees(double a) {
  double w = std::fmod(a, 360.0);
  if (w < 0) w += 360.0;
  if (w >= 360.0) w -= 360.0;  // -tiny + 360 rounds to 360
  return w;
}

double WrapThetaDegrees(double t) {
  double w = std::fmod(t, 360.0);  // (-360, 360)
  if (w > 180.0) w -= 360.0;
  if (w <= -180.0) w += 360.0;
  return w;
}

std::vector<double> JitterRange::Values() const {
  std::vector<double> values;
  if (!(step > 0) || !(min <= max)) return values;
  // Multiples of step from min (no accumulated rounding), inclusive of max.
  const int n = static_cast<int>(std::floor((max - min) / step + 1e-9)) + 1;
  values.reserve(n);
  for (int k = 0; k < n; ++k) values.push_back(min + k * step);
  return values;
}

util::OptionError JitterOptions::Check() const {
  util::OptionError problem = CheckRange("tilt", tilt);
  if (problem.ok()) problem = CheckRange("azimuth", azimuth);
  if (problem.ok() && SampleCount() > kMaxJitterSamples) {
    std::ostringstream s;
    s << "grid " << ToString() << " has " << SampleCount()
      << " samples, more than " << kMaxJitterSamples;
    problem = {"", s.str()};
  }
  return problem;
}

std::string JitterOptions::ToString() const {
  return "tilt=" + RangeText(tilt) + ",azimuth=" + RangeText(azimuth) +
         ",flip=" + (flip ? "1" : "0");
}

int JitterOptions::SampleCount() const {
  const double n = static_cast<double>(tilt.Values().size()) *
                   static_cast<double>(azimuth.Values().size()) *
                   (flip ? 2.0 : 1.0);
  return n > 2e9 ? 2000000000 : static_cast<int>(n);
}

bool ParseJitterOptions(const std::string& text, JitterOptions* options,
                        std::string* error) {
  const std::string all = Trim(text);
  JitterOptions parsed;
  if (all == "none") {
    parsed.tilt = {0, 0, 1};
    parsed.azimuth = {0, 0, 1};
    parsed.flip = false;
    *options = parsed;
    return true;
  }
  if (all.empty() || all == "default") {
    *options = parsed;
    return true;
  }
  bool seen_tilt = false, seen_azimuth = false, seen_flip = false;
  for (const std::string& item : Split(all, ',')) {
    const size_t eq = item.find('=');
    if (eq == std::string::npos) {
      return Fail(error, "jitter '" + all + "': item '" + Trim(item) +
                             "' is not key=value (keys: tilt, azimuth, flip)");
    }
    const std::string key = Trim(item.substr(0, eq));
    const std::string value = Trim(item.substr(eq + 1));
    bool* seen = key == "tilt"      ? &seen_tilt
                 : key == "azimuth" ? &seen_azimuth
                 : key == "flip"    ? &seen_flip
                                    : nullptr;
    if (seen == nullptr) {
      return Fail(error, "jitter '" + all + "': unknown key '" + key +
                             "' (keys: tilt, azimuth, flip)");
    }
    if (*seen) {
      return Fail(error, "jitter '" + all + "': key '" + key + "' repeated");
    }
    *seen = true;
    if (key == "flip") {
      if (value == "1" || value == "true") {
        parsed.flip = true;
      } else if (value == "0" || value == "false") {
        parsed.flip = false;
      } else {
        return Fail(error, "jitter '" + all + "': flip value '" + value +
                               "' is not 0, 1, true or false");
      }
      continue;
    }
    JitterRange* range = key == "tilt" ? &parsed.tilt : &parsed.azimuth;
    if (!ParseRange(value, range)) {
      return Fail(error, "jitter '" + all + "': " + key + " value '" + value +
                             "' is not min:max:step or a number");
    }
  }
  const util::OptionError problem = util::InField("jitter", parsed.Check());
  if (!problem.ok()) return Fail(error, problem.Message());
  *options = parsed;
  return true;
}

std::vector<JitterShift> EnumerateJitter(const JitterOptions& options) {
  std::vector<JitterShift> shifts;
  const std::vector<double> tilts = options.tilt.Values();
  const std::vector<double> azimuths = options.azimuth.Values();
  for (int f = 0; f < (options.flip ? 2 : 1); ++f) {
    for (double d_azimuth : azimuths) {
      for (double d_theta : tilts) {
        shifts.push_back({d_azimuth, d_theta, f == 1});
      }
    }
  }
  return shifts;
}

JitterSample JitterLabel(const data::Viewpoint& viewpoint,
                         const JitterShift& shift) {
  JitterSample sample;
  sample.shift = shift;
  sample.viewpoint = viewpoint;
  const double a = viewpoint.azimuth + shift.d_azimuth;
  const double e = viewpoint.elevation;
  const double t = viewpoint.theta + shift.d_theta;
  sample.rotation =
      so3::ViewpointToRotation(a * kDegree, e * kDegree, t * kDegree);
  if (shift.flip) {
    sample.rotation = so3::FlipRotation(sample.rotation);
    sample.viewpoint.azimuth = WrapAzimuthDegrees(-a);
    sample.viewpoint.theta = WrapThetaDegrees(-t);
  } else {
    sample.viewpoint.azimuth = WrapAzimuthDegrees(a);
    sample.viewpoint.theta = WrapThetaDegrees(t);
  }
  sample.viewpoint.elevation = e;
  return sample;
}

std::vector<JitterSample> EnumerateJitter(const JitterOptions& options,
                                          const data::Viewpoint& viewpoint) {
  std::vector<JitterSample> samples;
  for (const JitterShift& shift : EnumerateJitter(options)) {
    samples.push_back(JitterLabel(viewpoint, shift));
  }
  return samples;
}

Eigen::Matrix3d TiltTransform(const Eigen::Vector2d& centre, double d_theta) {
  const double c = std::cos(d_theta * kDegree), s = std::sin(d_theta * kDegree);
  Eigen::Matrix2d rotation;
  rotation << c, s, -s, c;
  Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
  m.topLeftCorner<2, 2>() = rotation;
  m.topRightCorner<2, 1>() = centre - rotation * centre;
  return m;
}

Eigen::Matrix2Xd ProjectCadPixels(const Eigen::Matrix3Xd& vertices,
                                  const data::Viewpoint& viewpoint,
                                  double azimuth_deg, double elevation_deg,
                                  double theta_deg) {
  so3::Pascal3dCamera camera;
  camera.distance = viewpoint.distance;
  camera.focal = viewpoint.focal;
  camera.viewport = viewpoint.viewport;
  camera.px = viewpoint.px;
  camera.py = viewpoint.py;
  const so3::ViewAngles<double> view{
      azimuth_deg * kDegree, elevation_deg * kDegree, theta_deg * kDegree};
  Eigen::Matrix2Xd pixels = so3::ProjectPoints(vertices, view, camera);
  pixels.array() -= 1.0;  // one-based pixel coordinates to 0-based
  return pixels;
}

bool AzimuthHomography(const data::Viewpoint& viewpoint,
                       const data::CadModel& cad, double d_azimuth,
                       Eigen::Matrix3d* homography, std::string* error) {
  if (d_azimuth == 0) {
    homography->setIdentity();
    return true;
  }
  std::ostringstream where;
  where << "azimuth homography (azimuth " << viewpoint.azimuth << ", elevation "
        << viewpoint.elevation << ", theta " << viewpoint.theta << ", shift "
        << d_azimuth << " degrees): ";
  if (!(viewpoint.distance > 0) || !std::isfinite(viewpoint.distance)) {
    return Fail(error, where.str() + "viewpoint distance " +
                           std::to_string(viewpoint.distance) +
                           " is not a usable camera (coarse-only view?)");
  }
  if (!(viewpoint.viewport * viewpoint.focal > 0)) {
    return Fail(error, where.str() + "viewport * focal must be > 0");
  }
  const Eigen::Matrix2Xd from =
      ProjectCadPixels(cad.vertices, viewpoint, viewpoint.azimuth,
                       viewpoint.elevation, viewpoint.theta);
  const Eigen::Matrix2Xd to =
      ProjectCadPixels(cad.vertices, viewpoint, viewpoint.azimuth + d_azimuth,
                       viewpoint.elevation, viewpoint.theta);
  std::vector<cv::Point2d> src, dst;
  src.reserve(from.cols());
  dst.reserve(from.cols());
  for (Eigen::Index i = 0; i < from.cols(); ++i) {
    if (!from.col(i).allFinite() || !to.col(i).allFinite()) continue;
    src.emplace_back(from(0, i), from(1, i));
    dst.emplace_back(to(0, i), to(1, i));
  }
  if (src.size() < 4) {
    return Fail(error, where.str() + "only " + std::to_string(src.size()) +
                           " of " + std::to_string(from.cols()) +
                           " CAD vertices are in front of the camera in both "
                           "poses (need 4)");
  }
  // Method 0: all points, least squares (normalised DLT, then
  // Levenberg-Marquardt on the reprojection error).
  const cv::Mat h = cv::findHomography(src, dst, 0);
  if (h.empty() || h.rows != 3 || h.cols != 3) {
    return Fail(error, where.str() +
                           "cv::findHomography failed (degenerate CAD "
                           "projection?)");
  }
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) (*homography)(r, c) = h.at<double>(r, c);
  }
  if (!homography->allFinite() || (*homography)(2, 2) == 0) {
    return Fail(error, where.str() + "fitted homography is not finite");
  }
  *homography /= (*homography)(2, 2);
  return true;
}

bool JitterCropWarp(const Box& box, const Eigen::Matrix3d& azimuth_homography,
                    const JitterShift& shift, const CropOptions& options,
                    CropWarp* warp, std::string* error) {
  const std::string problem = CheckCrop(options, box);
  if (!problem.empty()) return Fail(error, problem);
  if (!std::isfinite(shift.d_azimuth) || !std::isfinite(shift.d_theta)) {
    return Fail(error, "jitter shift is not finite");
  }
  const Eigen::Vector2d centre = BoxCentre(box);
  const Eigen::Vector3d moved =
      azimuth_homography * Eigen::Vector3d(centre.x(), centre.y(), 1.0);
  if (!(std::abs(moved.z()) > 0) || !moved.allFinite()) {
    return Fail(error, "azimuth homography sends the box centre to infinity");
  }
  const Eigen::Vector2d new_centre = moved.head<2>() / moved.z();
  *warp = CropWarpAt(new_centre, BoxSize(box), options);
  Eigen::Matrix3d m = warp->image_to_crop *
                      TiltTransform(new_centre, shift.d_theta) *
                      azimuth_homography;
  if (shift.flip) {
    // x -> S - 1 - x: the mirror about the crop's vertical centre line.
    Eigen::Matrix3d mirror = Eigen::Matrix3d::Identity();
    mirror(0, 0) = -1;
    mirror(0, 2) = options.output_size - 1.0;
    m = mirror * m;
    // The content rectangle is centred, so it is its own mirror image up to
    // the rounding of its edges; mirror it exactly.
    cv::Rect& c = warp->content;
    c.x = options.output_size - c.x - c.width;
  }
  warp->image_to_crop = m;
  return true;
}

bool AugmentedCropTransform(const data::Object& object,
                            const data::CadModel& cad, const JitterShift& shift,
                            const CropOptions& options, CropWarp* warp,
                            std::string* error) {
  Eigen::Matrix3d homography = Eigen::Matrix3d::Identity();
  if (shift.d_azimuth != 0) {
    if (!object.viewpoint) {
      return Fail(error, "object of class '" + object.class_name +
                             "' has no viewpoint (needed for azimuth jitter)");
    }
    if (!AzimuthHomography(*object.viewpoint, cad, shift.d_azimuth, &homography,
                           error)) {
      return false;
    }
  }
  return JitterCropWarp(object.bbox, homography, shift, options, warp, error);
}

bool RenderAugmentedCrop(const cv::Mat& image, const data::Object& object,
                         const data::CadModel& cad, const JitterShift& shift,
                         const CropOptions& options, cv::Mat* out,
                         std::string* error) {
  if (image.empty()) return Fail(error, "image is empty");
  const std::string outside =
      CheckBoxOverlapsImage(object.bbox, image.cols, image.rows);
  CropWarp warp;
  if (!AugmentedCropTransform(object, cad, shift, options, &warp, error)) {
    return false;
  }
  if (!outside.empty()) return Fail(error, outside);
  ApplyCropWarp(image, warp, options, out);
  return true;
}

AugmentedCropper::AugmentedCropper(const JitterOptions& jitter,
                                   const CropOptions& crop)
    : jitter_(jitter), crop_(crop) {
  util::OptionError problem = util::InField("jitter", jitter_.Check());
  if (problem.ok()) problem = util::InField("crop", crop_.Check());
  options_error_ = problem.Message();
  if (options_error_.empty()) shifts_ = EnumerateJitter(jitter_);
}

bool AugmentedCropper::Reset(const cv::Mat& image, const data::Object& object,
                             const data::CadModel& cad, std::string* error) {
  image_ = cv::Mat();
  samples_.clear();
  warps_.clear();
  if (!options_error_.empty()) return Fail(error, options_error_);
  if (image.empty()) return Fail(error, "image is empty");
  std::string problem = CheckBox(object.bbox);
  if (problem.empty()) {
    problem = CheckBoxOverlapsImage(object.bbox, image.cols, image.rows);
  }
  if (!problem.empty()) return Fail(error, problem);
  if (!object.viewpoint) {
    return Fail(error, "object of class '" + object.class_name +
                           "' has no viewpoint to label its samples with");
  }
  std::map<double, Eigen::Matrix3d> homographies;
  std::vector<CropWarp> warps;
  warps.reserve(shifts_.size());
  for (const JitterShift& shift : shifts_) {
    auto it = homographies.find(shift.d_azimuth);
    if (it == homographies.end()) {
      Eigen::Matrix3d h;
      if (!AzimuthHomography(*object.viewpoint, cad, shift.d_azimuth, &h,
                             error)) {
        return false;
      }
      it = homographies.emplace(shift.d_azimuth, h).first;
    }
    CropWarp warp;
    if (!JitterCropWarp(object.bbox, it->second, shift, crop_, &warp, error)) {
      return false;
    }
    warps.push_back(warp);
  }
  samples_ = EnumerateJitter(jitter_, *object.viewpoint);
  warps_ = std::move(warps);
  image_ = image;
  return true;
}

void AugmentedCropper::Render(int k, cv::Mat* out) const {
  ApplyCropWarp(image_, warps_[k], crop_, out);
}

}  // namespace posereg::augment
