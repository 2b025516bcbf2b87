// Box crops: one PASCAL box, padded with context, resized to the square
// network input, as ONE image-to-crop transform applied with a single
// cv::warpAffine / cv::warpPerspective (so the pose jitter of jitter.h
// composes into the same warp, and the image is resampled exactly once).
//
// Coordinates. PASCAL boxes [x1 y1 x2 y2] are one-based inclusive pixels
// (MATLAB): the pixel in 0-based column j covers [j + 0.5, j + 1.5) in
// one-based coordinates, so the box covers the continuous one-based extent
// [x1 - 0.5, x2 + 0.5] and is w = x2 - x1 + 1 pixels wide (ImageNet boxes may
// be non-integer; the same formulas apply). Every transform here maps
// 0-based OpenCV pixel coordinates of the source image (pixel (j, i) has its
// centre at (j, i)) to 0-based pixel coordinates of the crop; the crop's
// continuous extent is [-0.5, S - 0.5]^2 for output side S.
//
// Box to crop. With context padding p the padded box is w' = w (1 + 2 p) by
// h' = h (1 + 2 p) around the box centre c = ((x1 + x2) / 2 - 1,
// (y1 + y2) / 2 - 1) (0-based), and
//   x_crop = sx (x - cx) + (S - 1) / 2,   y_crop = sy (y - cy) + (S - 1) / 2
// with sx = S / w', sy = S / h' (kWarp, R-CNN's anisotropic warp) or
// sx = sy = S / max(w', h') (keep-aspect modes). So the padded box's outer
// edges land exactly on the crop's outer edges.
#ifndef POSEREG_SRC_AUGMENT_CROP_H_
#define POSEREG_SRC_AUGMENT_CROP_H_

#include <Eigen/Core>
#include <array>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "src/util/option_error.h"

namespace posereg::augment {

// [x1 y1 x2 y2], one-based inclusive pixels, as data::Object::bbox.
using Box = std::array<double, 4>;

enum class ResizeMode {
  // Stretch the padded box to the S x S square (R-CNN "warp"; the default).
  kWarp,
  // Uniform scale so the longer side of the padded box fits; the crop pixels
  // outside the scaled box are set to border_value (letterbox).
  kKeepAspectPad,
  // Uniform scale as above, but the rest of the square shows the image
  // around the box (R-CNN "tightest square with context").
  kKeepAspectContext,
};

enum class BorderMode {
  kReplicate,  // pixels outside the image repeat the nearest edge pixel
  kConstant,   // pixels outside the image are border_value
};

struct CropOptions {
  int output_size = 224;  // S: the crop is S x S
  // Fraction of the box width (height) added on EACH side, before resizing
  // (R-CNN's 16 pixels of context around a 227 x 227 warp is 16 / 195 =
  // 0.082 of the box per side; 0 crops the box tightly).
  double context_padding = 0;
  ResizeMode resize = ResizeMode::kWarp;
  BorderMode border = BorderMode::kReplicate;
  // Constant border and kKeepAspectPad fill, in the image's channel order.
  // The default is the Caffe ImageNet mean in BGR order, so that after mean
  // subtraction the filled pixels are zero.
  cv::Scalar border_value = cv::Scalar(104.0, 117.0, 123.0);
  int interpolation = cv::INTER_LINEAR;

  // Names the offending field and its value, e.g. {"output_size", " must be
  // in [1, 16384], got 0"}.
  util::OptionError Check() const;
};

// "warp" | "keep_aspect_pad" | "keep_aspect_context"; false otherwise.
bool ParseResizeMode(const std::string& name, ResizeMode* mode);
// "replicate" | "constant"; false otherwise.
bool ParseBorderMode(const std::string& name, BorderMode* mode);
const char* ResizeModeName(ResizeMode mode);
const char* BorderModeName(BorderMode mode);

// Empty when the box is usable (all four finite, x2 >= x1, y2 >= y1, i.e.
// at least one pixel each way), else one line naming the box and why.
std::string CheckBox(const Box& box);
// Empty when the options (Check()) and the box (CheckBox) can make a crop,
// else one line: "crop 'output_size' must be in [1, 16384], got 0" or
// CheckBox's.
std::string CheckCrop(const CropOptions& options, const Box& box);

// A ready-to-apply crop: the transform and where its content is.
struct CropWarp {
  // 0-based image pixel coordinates -> 0-based crop pixel coordinates
  // (homogeneous; last row (0, 0, 1) unless an azimuth homography is in it).
  Eigen::Matrix3d image_to_crop = Eigen::Matrix3d::Identity();
  // Crop pixels that show the padded box. For kKeepAspectPad the pixels
  // outside it are set to border_value; for the other modes it is the whole
  // crop.
  cv::Rect content;
};

// The box's centre in 0-based image coordinates, and its size in pixels
// (x2 - x1 + 1, y2 - y1 + 1). The box must pass CheckBox.
Eigen::Vector2d BoxCentre(const Box& box);
Eigen::Vector2d BoxSize(const Box& box);

// The crop of a box of `size` pixels centred at `centre` (0-based image
// coordinates), with the options' padding and resize mode. Options and size
// must be valid (Check, CheckBox).
CropWarp CropWarpAt(const Eigen::Vector2d& centre, const Eigen::Vector2d& size,
                    const CropOptions& options);

// The crop of `box`; false with *error for a bad box or bad options.
bool BoxCropWarp(const Box& box, const CropOptions& options, CropWarp* warp,
                 std::string* error);

// Resamples `image` (any depth, 1-4 channels) into *out (S x S, same type),
// with one warpAffine (affine transform) or warpPerspective (otherwise),
// the options' interpolation and border, then the kKeepAspectPad fill.
// *out is reused when it already has the right size and type (and is not
// `image` itself: the warps cannot work in place).
void ApplyCropWarp(const cv::Mat& image, const CropWarp& warp,
                   const CropOptions& options, cv::Mat* out);

// BoxCropWarp + ApplyCropWarp. Also rejects a box that does not overlap the
// image at all.
bool CropBox(const cv::Mat& image, const Box& box, const CropOptions& options,
             cv::Mat* out, std::string* error);

// Empty when some pixel of the box lies inside a width x height image.
std::string CheckBoxOverlapsImage(const Box& box, int width, int height);

}  // namespace posereg::augment

#endif  // POSEREG_SRC_AUGMENT_CROP_H_
