// 3D pose jittering (Mahendran, Ali, Vidal 2017, section 4): every training
// object becomes a grid of samples with exactly known rotations,
//   camera-tilt shift d_t : in-plane rotation of the image,
//   azimuth shift d_a     : homography fitted to the projected CAD vertices,
//   flip                  : horizontal mirror of the crop,
// combined as a PRODUCT grid (every tilt with every azimuth, each with and
// without the flip: 9 x 9 x 2 = 162 samples with the defaults, the count the
// paper gives), and composed with the box crop of crop.h into ONE 3 x 3
// image-to-crop transform per sample.
//
// Labels. Sample (d_a, d_t, flip) of an object annotated (a, e, t) is
// labelled R(a + d_a, e, t + d_t) = Rz(t + d_t) Rx(e - pi/2) Rz(-(a + d_a)),
// and FlipRotation of that, which is R(-(a + d_a), e, -(t + d_t)), when
// flipped.
//
// Tilt sign, derived from the projection of src/so3/pascal3d_camera.h. With
// (u0, v0) the camera-frame (y up) projection at theta = 0, the conventions
// give [u1 v1] = Rot2d(t) [u0 v0], u = u1 + px, v = -v1 + py. In image
// coordinates (y down) relative to the principal point, q = (u - px, v - py)
// and q0 = (u0, -v0), this is
//   q = [cos t  sin t; -sin t  cos t] q0,
// so raising theta by d maps image point q to [cos d sin d; -sin d cos d] q:
// on screen (y down) the image content turns COUNTER-CLOCKWISE by d. This
// is exactly cv::getRotationMatrix2D(centre, +d degrees, 1) (OpenCV: positive
// angle = counter-clockwise with the origin at the top-left). It holds about
// the principal point; the crop rotates about the box centre instead, which
// differs by a translation only, and the crop discards translation.
//
// Azimuth. The object origin projects to the same pixel for every azimuth
// (Rz(-a) C(a) does not depend on a), so the box centre stays put to first
// order; the crop is re-centred on H(box centre) all the same.
//
// Composition, in 0-based image pixel coordinates (crop.h):
//   W = F * K(c') * T(c', d_t) * H(d_a),   c' = H(c)
// H(d_a): the fitted homography (identity for d_a = 0); T(c', d_t): rotation
// by d_t about c' as above; K(c'): the box crop (crop.h) of the box of the
// same size centred at c'; F: x -> S - 1 - x when flipped. Tilt after
// azimuth: H is fitted between the poses (a, e, t) and (a + d_a, e, t), and
// the tilt then takes (a + d_a, e, t) to (a + d_a, e, t + d_t) exactly.
#ifndef POSEREG_SRC_AUGMENT_JITTER_H_
#define POSEREG_SRC_AUGMENT_JITTER_H_

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "src/augment/crop.h"
#include "src/data/pascal3d_types.h"
#include "src/util/option_error.h"

namespace posereg::augment {

// Values min, min + step, ..., up to max (inclusive, within 1e-9 step), in
// degrees; a single value when min == max.
struct JitterRange {
  double min = 0;
  double max = 0;
  double step = 1;
  std::vector<double> Values() const;
};

struct JitterOptions {
  JitterRange tilt{-4, 4, 1};       // camera tilt d_t (theta), degrees
  JitterRange azimuth{-2, 2, 0.5};  // d_a, degrees
  bool flip = true;                 // also every sample mirrored

  // Names the offending range and its value ({"tilt", " range 3:1:1 has
  // min > max"}; no field for the grid's size). Ranges need finite values,
  // min <= max, step > 0, |values| <= 180, and the grid at most
  // kMaxJitterSamples samples.
  util::OptionError Check() const;
  // The string form ParseJitterOptions reads, e.g.
  // "tilt=-4:4:1,azimuth=-2:2:0.5,flip=1".
  std::string ToString() const;
  // Number of samples of the product grid.
  int SampleCount() const;
};

constexpr int kMaxJitterSamples = 100000;

// Parses a comma-separated list of key=value, keys `tilt`, `azimuth` (value
// "min:max:step" or one number) and `flip` (0/1/true/false); keys not given
// keep the defaults of JitterOptions. "none" means no jitter (one sample,
// no flip); "" and "default" the defaults. False with *error naming the key
// and value; *options is left unchanged then.
bool ParseJitterOptions(const std::string& text, JitterOptions* options,
                        std::string* error);

// One point of the grid, degrees.
struct JitterShift {
  double d_azimuth = 0;
  double d_theta = 0;
  bool flip = false;
};

// The product grid in a fixed order: flip (false first), then azimuth
// ascending, then tilt ascending. The unjittered sample (0, 0, no flip) is
// in it when both ranges contain 0.
std::vector<JitterShift> EnumerateJitter(const JitterOptions& options);

// A grid point with its label for one object.
struct JitterSample {
  JitterShift shift;
  // The label's viewpoint: azimuth in [0, 360), theta in (-180, 180],
  // degrees. For flips (-(a + d_a), e, -(t + d_t)). The camera fields
  // (distance, focal, viewport, px, py, coarse angles) are copied from the
  // source annotation unchanged: they describe the source image, not the
  // crop.
  data::Viewpoint viewpoint;
  // World-to-camera rotation of the label, R(a + d_a, e, t + d_t) or its
  // FlipRotation.
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
};

// The label of `shift` for an object annotated `viewpoint` (its azimuth,
// elevation and theta fields, degrees, used as given: fill them from the
// coarse fields first when only a coarse view exists).
JitterSample JitterLabel(const data::Viewpoint& viewpoint,
                         const JitterShift& shift);

// EnumerateJitter(options) with labels.
std::vector<JitterSample> EnumerateJitter(const JitterOptions& options,
                                          const data::Viewpoint& viewpoint);

// Rotation about `centre` (0-based image coordinates) that an increase of
// theta by d_theta degrees makes in the image (see the derivation above):
//   x -> [cos d  sin d; -sin d  cos d] (x - centre) + centre.
Eigen::Matrix3d TiltTransform(const Eigen::Vector2d& centre, double d_theta);

// Projects CAD vertices (object frame) to 0-based image pixel coordinates
// with so3::ProjectPoints (angles in degrees in `view`; camera fields from
// `viewpoint`). Vertices behind the camera come out as NaN.
Eigen::Matrix2Xd ProjectCadPixels(const Eigen::Matrix3Xd& vertices,
                                  const data::Viewpoint& viewpoint,
                                  double azimuth_deg, double elevation_deg,
                                  double theta_deg);

// The homography (0-based image pixels -> 0-based image pixels) fitted by
// least squares (cv::findHomography, method 0) from the projections of the
// CAD vertices under (a, e, t) to those under (a + d_azimuth, e, t), same
// distance, focal, viewport and principal point; normalised to H(2, 2) = 1.
// Identity for d_azimuth == 0. False with *error when the viewpoint has no
// usable camera (distance <= 0, i.e. only a coarse view), fewer than 4
// vertices are in front of the camera in both poses, or the fit fails.
bool AzimuthHomography(const data::Viewpoint& viewpoint,
                       const data::CadModel& cad, double d_azimuth,
                       Eigen::Matrix3d* homography, std::string* error);

// W of the header comment for a box and an already fitted H(d_a)
// (`azimuth_homography`, identity when shift.d_azimuth == 0).
bool JitterCropWarp(const Box& box, const Eigen::Matrix3d& azimuth_homography,
                    const JitterShift& shift, const CropOptions& options,
                    CropWarp* warp, std::string* error);

// The 3 x 3 image-to-crop transform of one sample of one object (fits H when
// d_azimuth != 0). Needs object.viewpoint when d_azimuth != 0.
bool AugmentedCropTransform(const data::Object& object,
                            const data::CadModel& cad, const JitterShift& shift,
                            const CropOptions& options, CropWarp* warp,
                            std::string* error);

// Renders one augmented crop into *out (reused when it has the size and
// type). The crop's label is JitterLabel(*object.viewpoint, shift).
bool RenderAugmentedCrop(const cv::Mat& image, const data::Object& object,
                         const data::CadModel& cad, const JitterShift& shift,
                         const CropOptions& options, cv::Mat* out,
                         std::string* error);
inline bool RenderAugmentedCrop(const cv::Mat& image,
                                const data::Object& object,
                                const data::CadModel& cad,
                                const JitterSample& sample,
                                const CropOptions& options, cv::Mat* out,
                                std::string* error) {
  return RenderAugmentedCrop(image, object, cad, sample.shift, options, out,
                             error);
}

// For `posereg cache`: one object at a time, all of its samples. Reset()
// validates the object and fits the homography of every azimuth shift of
// the grid once (so a 162-sample grid costs 8 fits, not 162); Render() is
// then one warp per sample.
//
//   AugmentedCropper cropper(jitter, crop);           // options checked
//   for each object:
//     if (!cropper.Reset(image, object, cad, &error)) { report; skip; }
//     for (int k = 0; k < cropper.size(); ++k) {
//       cropper.Render(k, &crop_image);               // buffer reused
//       label = cropper.sample(k).rotation;
//     }
class AugmentedCropper {
 public:
  // Options must pass Check(); use Error() to see why not.
  AugmentedCropper(const JitterOptions& jitter, const CropOptions& crop);
  // Empty when both option sets are valid.
  const std::string& Error() const { return options_error_; }

  // The image is referenced, not copied: it must outlive the Render calls.
  // The object needs a viewpoint; with azimuth shifts also a camera
  // (distance > 0) and a CAD model with >= 4 vertices in view. False with
  // *error (one line) otherwise; the cropper is then empty.
  bool Reset(const cv::Mat& image, const data::Object& object,
             const data::CadModel& cad, std::string* error);

  int size() const { return static_cast<int>(samples_.size()); }
  const JitterSample& sample(int k) const { return samples_[k]; }
  const CropWarp& warp(int k) const { return warps_[k]; }
  void Render(int k, cv::Mat* out) const;

 private:
  JitterOptions jitter_;
  CropOptions crop_;
  std::string options_error_;
  std::vector<JitterShift> shifts_;
  cv::Mat image_;
  std::vector<JitterSample> samples_;
  std::vector<CropWarp> warps_;
};

// Angle wrapping (degrees): [0, 360) and (-180, 180].
double WrapAzimuthDegrees(double a);
double WrapThetaDegrees(double t);

}  // namespace posereg::augment

#endif  // POSEREG_SRC_AUGMENT_JITTER_H_
