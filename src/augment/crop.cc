#include "src/augment/crop.h"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace posereg::augment {
namespace {

std::string BoxText(const Box& box) {
  std::ostringstream s;
  s.precision(10);
  s << "[" << box[0] << " " << box[1] << " " << box[2] << " " << box[3] << "]";
  return s.str();
}

// True when the 3x3 matrix is affine (last row exactly 0 0 1 up to scale).
bool IsAffine(const Eigen::Matrix3d& m) {
  return m(2, 0) == 0 && m(2, 1) == 0 && m(2, 2) != 0;
}

}  // namespace

util::OptionError CropOptions::Check() const {
  std::ostringstream s;
  if (output_size < 1 || output_size > 16384) {
    s << " must be in [1, 16384], got " << output_size;
    return {"output_size", s.str()};
  }
  if (!std::isfinite(context_padding) || context_padding < 0 ||
      context_padding > 10) {
    s << " must be in [0, 10], got " << context_padding;
    return {"context_padding", s.str()};
  }
  if (interpolation != cv::INTER_NEAREST && interpolation != cv::INTER_LINEAR &&
      interpolation != cv::INTER_CUBIC && interpolation != cv::INTER_LANCZOS4) {
    s << " must be INTER_NEAREST, INTER_LINEAR, INTER_CUBIC or INTER_LANCZOS4, "
         "got "
      << interpolation;
    return {"interpolation", s.str()};
  }
  return {};
}

bool ParseResizeMode(const std::string& name, ResizeMode* mode) {
  if (name == "warp") {
    *mode = ResizeMode::kWarp;
  } else if (name == "keep_aspect_pad") {
    *mode = ResizeMode::kKeepAspectPad;
  } else if (name == "keep_aspect_context") {
    *mode = ResizeMode::kKeepAspectContext;
  } else {
    return false;
  }
  return true;
}

bool ParseBorderMode(const std::string& name, BorderMode* mode) {
  if (name == "replicate") {
    *mode = BorderMode::kReplicate;
  } else if (name == "constant") {
    *mode = BorderMode::kConstant;
  } else {
    return false;
  }
  return true;
}

const char* ResizeModeName(ResizeMode mode) {
  switch (mode) {
    case ResizeMode::kWarp:
      return "warp";
    case ResizeMode::kKeepAspectPad:
      return "keep_aspect_pad";
    case ResizeMode::kKeepAspectContext:
      return "keep_aspect_context";
  }
  return "?";
}

const char* BorderModeName(BorderMode mode) {
  return mode == BorderMode::kReplicate ? "replicate" : "constant";
}

std::string CheckBox(const Box& box) {
  for (double v : box) {
    if (!std::isfinite(v)) return "box " + BoxText(box) + " is not finite";
  }
  if (box[2] < box[0]) {
    return "box " + BoxText(box) +
           " is degenerate: x2 < x1 (a one-based inclusive box needs "
           "x2 >= x1)";
  }
  if (box[3] < box[1]) {
    return "box " + BoxText(box) +
           " is degenerate: y2 < y1 (a one-based inclusive box needs "
           "y2 >= y1)";
  }
  return "";
}

std::string CheckBoxOverlapsImage(const Box& box, int width, int height) {
  // The box covers [x1 - 0.5, x2 + 0.5] (one-based), the image
  // [0.5, width + 0.5].
  if (box[2] <= 0 || box[3] <= 0 || box[0] >= width + 1 ||
      box[1] >= height + 1) {
    std::ostringstream s;
    s << "box " << BoxText(box) << " lies entirely outside the " << width
      << " x " << height << " image";
    return s.str();
  }
  return "";
}

Eigen::Vector2d BoxCentre(const Box& box) {
  return Eigen::Vector2d(0.5 * (box[0] + box[2]) - 1.0,
                         0.5 * (box[1] + box[3]) - 1.0);
}

Eigen::Vector2d BoxSize(const Box& box) {
  return Eigen::Vector2d(box[2] - box[0] + 1.0, box[3] - box[1] + 1.0);
}

CropWarp CropWarpAt(const Eigen::Vector2d& centre, const Eigen::Vector2d& size,
                    const CropOptions& options) {
  const double side = options.output_size;
  const Eigen::Vector2d padded = size * (1.0 + 2.0 * options.context_padding);
  double sx = side / padded.x(), sy = side / padded.y();
  if (options.resize != ResizeMode::kWarp) sx = sy = std::min(sx, sy);
  const double mid = 0.5 * (side - 1.0);
  CropWarp warp;
  warp.image_to_crop << sx, 0, mid - sx * centre.x(),  //
      0, sy, mid - sy * centre.y(),                    //
      0, 0, 1;
  warp.content = cv::Rect(0, 0, options.output_size, options.output_size);
  if (options.resize == ResizeMode::kKeepAspectPad) {
    // Crop pixel j shows the padded box when its centre lies within half
    // the scaled box of the crop centre: |j - mid| <= sx w' / 2.
    const double half_w = 0.5 * sx * padded.x(), half_h = 0.5 * sy * padded.y();
    constexpr double kSlack = 1e-9;
    const int x0 =
        std::max(0, static_cast<int>(std::ceil(mid - half_w - kSlack)));
    const int y0 =
        std::max(0, static_cast<int>(std::ceil(mid - half_h - kSlack)));
    const int x1 =
        std::min(options.output_size - 1,
                 static_cast<int>(std::floor(mid + half_w + kSlack)));
    const int y1 =
        std::min(options.output_size - 1,
                 static_cast<int>(std::floor(mid + half_h + kSlack)));
    warp.content =
        cv::Rect(x0, y0, std::max(0, x1 - x0 + 1), std::max(0, y1 - y0 + 1));
  }
  return warp;
}

std::string CheckCrop(const CropOptions& options, const Box& box) {
  const util::OptionError problem = util::InField("crop", options.Check());
  return problem.ok() ? CheckBox(box) : problem.Message();
}

bool BoxCropWarp(const Box& box, const CropOptions& options, CropWarp* warp,
                 std::string* error) {
  const std::string problem = CheckCrop(options, box);
  if (!problem.empty()) {
    if (error) *error = problem;
    return false;
  }
  *warp = CropWarpAt(BoxCentre(box), BoxSize(box), options);
  return true;
}

void ApplyCropWarp(const cv::Mat& image, const CropWarp& warp,
                   const CropOptions& options, cv::Mat* out) {
  const cv::Size size(options.output_size, options.output_size);
  // The warps cannot work in place; a crop written over its own source gets
  // a fresh buffer.
  if (out->data != nullptr && out->data == image.data) *out = cv::Mat();
  out->create(size, image.type());  // no-op when already this size and type
  const int border = options.border == BorderMode::kReplicate
                         ? cv::BORDER_REPLICATE
                         : cv::BORDER_CONSTANT;
  const Eigen::Matrix3d& m = warp.image_to_crop;
  // OpenCV's warps take the forward map (source -> destination) and invert
  // it themselves unless WARP_INVERSE_MAP is given.
  if (IsAffine(m)) {
    const double w = m(2, 2);
    const cv::Matx23d affine(m(0, 0) / w, m(0, 1) / w, m(0, 2) / w, m(1, 0) / w,
                             m(1, 1) / w, m(1, 2) / w);
    cv::warpAffine(image, *out, affine, size, options.interpolation, border,
                   options.border_value);
  } else {
    const cv::Matx33d h(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2),
                        m(2, 0), m(2, 1), m(2, 2));
    cv::warpPerspective(image, *out, h, size, options.interpolation, border,
                        options.border_value);
  }
  if (options.resize == ResizeMode::kKeepAspectPad) {
    const cv::Rect& c = warp.content;
    const int s = options.output_size;
    const cv::Scalar& fill = options.border_value;
    if (c.y > 0) (*out)(cv::Rect(0, 0, s, c.y)).setTo(fill);
    if (c.y + c.height < s) {
      (*out)(cv::Rect(0, c.y + c.height, s, s - c.y - c.height)).setTo(fill);
    }
    if (c.x > 0) (*out)(cv::Rect(0, c.y, c.x, c.height)).setTo(fill);
    if (c.x + c.width < s) {
      (*out)(cv::Rect(c.x + c.width, c.y, s - c.x - c.width, c.height))
          .setTo(fill);
    }
  }
}

bool CropBox(const cv::Mat& image, const Box& box, const CropOptions& options,
             cv::Mat* out, std::string* error) {
  if (image.empty()) {
    if (error) *error = "image is empty";
    return false;
  }
  CropWarp warp;
  if (!BoxCropWarp(box, options, &warp, error)) return false;
  const std::string outside =
      CheckBoxOverlapsImage(box, image.cols, image.rows);
  if (!outside.empty()) {
    if (error) *error = outside;
    return false;
  }
  ApplyCropWarp(image, warp, options, out);
  return true;
}

}  // namespace posereg::augment
