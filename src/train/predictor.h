// `posereg predict`: the rotation of one object from an image, its box and
// its class, through a feature network (model file) and the pose heads of
// `posereg fit` (heads file), both loaded once.
//
//   PredictorOptions o;
//   o.model = "model.h5"; o.heads = "heads.h5";
//   o.crop = ...;                      // the training cache's crop settings
//   auto predictor = Predictor::Create(o, &error);   // null: one line
//   Prediction p;
//   if (!predictor->Predict(image, box, "car", /*flip_tta=*/true, &p, &error))
//   ... p.rotation, p.azimuth_deg, p.elevation_deg, p.theta_deg
//
// The path is exactly that of `posereg cache` for an un-augmented sample
// (src/features/cache_builder.cc), so a prediction equals PredictRotations
// on the cached feature of the same object:
//   crop    augment::JitterCropWarp(box, H = I, shift (0, 0, no flip)) and
//           augment::ApplyCropWarp, with the cache's CropOptions (context
//           padding, resize mode, border; output side = the model's input;
//           a constant border / letterbox fill = the model's mean, as the
//           cache sets it);
//   input   features::NormalizeCrop with the model's /preprocessing;
//   feature the model cut after heads.feature_layer (network::LoadModel with
//           last_layer), run to its last layer;
//   head    PredictRotations with the class's head and heads.representation.
// The crop settings are not stored in the heads file: they must be the ones
// of the cache the heads were trained on (its /augmentation attribute, read
// by CropOptionsFromAugmentationJson).
//
// Flip test-time augmentation. The mirrored crop is the cache's flipped
// sample (the same warp composed with x -> S - 1 - x, jitter.h), which is
// cv::flip of the direct crop pixel for pixel (tested). Its prediction P' is in
// the mirror image's frame; FlipRotation(P') maps it back and FuseWithMirror
// (flip_tta.h) returns the geodesic midpoint of P and FlipRotation(P'). Both
// crops go through the network as one batch of two.
#ifndef POSEREG_SRC_TRAIN_PREDICTOR_H_
#define POSEREG_SRC_TRAIN_PREDICTOR_H_

#include <Eigen/Core>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "network/model_file.h"
#include "network/network.h"
#include "src/augment/crop.h"
#include "src/train/head_fitter.h"

namespace posereg::train {

// The crop settings stored by `posereg cache` in a cache's /augmentation
// attribute (features::SamplingOptions::ToJson): context_padding, resize,
// border, border_value_bgr (when present), interpolation, crop_size (into
// crop->output_size). Keys that are absent keep *crop's values. False with
// *error naming the key and value when the text is not such a JSON object.
bool CropOptionsFromAugmentationJson(const std::string& json_text,
                                     augment::CropOptions* crop,
                                     std::string* error);

struct PredictorOptions {
  std::string model;  // model file (network/model_file.h), with /preprocessing
  std::string heads;  // heads file (head_fitter.h SaveHeads)
  // Crop settings of the training cache. output_size is replaced by the
  // model's input side; border_value by the model's mean (BGR) when the
  // border is constant or the resize mode letterboxes, as the cache does.
  augment::CropOptions crop;
  int threads = 0;  // OpenMP threads of the forward pass (0: all)
};

struct Prediction {
  std::string class_name;
  // World-to-camera rotation R = Rz(t) Rx(e - pi/2) Rz(-a)
  // (../shared/docs/pascal3d_conventions.md); the fused one with flip TTA.
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  // so3::RotationToViewpoint(rotation) in degrees: azimuth [0, 360),
  // elevation [-90, 90], theta (-180, 180].
  double azimuth_deg = 0;
  double elevation_deg = 0;
  double theta_deg = 0;
  bool flip_tta = false;
  Eigen::Matrix3d direct = Eigen::Matrix3d::Identity();  // on the crop
  // On the mirrored crop, in the mirror image's frame (flip TTA only);
  // FlipRotation(mirrored) is its mapped-back prediction.
  Eigen::Matrix3d mirrored = Eigen::Matrix3d::Identity();
  // Matrix Fisher heads: the predicted distribution's parameter A (with flip
  // TTA the product of the two crops' distributions, A1 + FlipRotation(A2);
  // rotation is its mode), its proper singular values (the concentration;
  // so3::ComputeProperSvd) and the median angle of its draws about the mode
  // (eval::MedianSpreadDegrees).
  std::optional<Eigen::Matrix3d> fisher_parameter;
  Eigen::Vector3d concentration = Eigen::Vector3d::Zero();
  double spread_deg = 0;
};

class Predictor {
 public:
  // Loads the heads and the model cut after heads.feature_layer, and checks
  // them against each other: null with one line in *error for a missing or
  // unreadable file, a model without /preprocessing or with a non-square,
  // non-3-channel input, a feature layer the model lacks, or a feature
  // dimension that differs from the heads' feature_dim.
  static std::unique_ptr<Predictor> Create(const PredictorOptions& options,
                                           std::string* error);

  // Index into heads().class_names of the class's head; -1 with *error for
  // a name that is not a PASCAL3D+ class or a class the heads file has no
  // head for.
  int HeadIndex(const std::string& class_name, std::string* error) const;

  // The whole prediction. False with *error for an unknown class or a class
  // without head, a degenerate box or one entirely outside the image (a box
  // partly outside is cropped with the border mode, as in the cache), or an
  // image that is not 8-bit BGR.
  bool Predict(const cv::Mat& image, const augment::Box& box,
               const std::string& class_name, bool flip_tta, Prediction* out,
               std::string* error);

  // Steps of Predict, for tests and tools.
  // The crop of `box` (S x S, 8-bit BGR), mirrored when asked.
  bool RenderCrop(const cv::Mat& image, const augment::Box& box, bool mirrored,
                  cv::Mat* crop, std::string* error) const;
  // Features of 1 or 2 crops, row-major [crops.size(), feature_dim()]; the
  // pointer is valid until the next call.
  const float* Features(const std::vector<cv::Mat>& crops);
  // The head's rotation for one feature row; with `outputs`, also its raw
  // outputs (NumOutputs(heads().representation) entries).
  Eigen::Matrix3d HeadRotation(int head_index, const float* feature,
                               std::vector<double>* outputs = nullptr);

  const HeadSet& heads() const { return heads_; }
  const augment::CropOptions& crop_options() const { return crop_; }
  const network::Preprocessing& preprocessing() const { return preprocessing_; }
  int input_size() const { return input_size_; }
  int64_t feature_dim() const { return feature_dim_; }

 private:
  Predictor() = default;

  HeadSet heads_;
  std::unique_ptr<network::Network> net_;
  network::Preprocessing preprocessing_;
  augment::CropOptions crop_;
  int input_size_ = 0;
  int64_t feature_dim_ = 0;
  int threads_ = 0;
  std::vector<float> input_;     // [2, 3, S, S], allocated once
  std::vector<float> features_;  // [2, D]
  std::vector<cv::Mat> crops_;   // crop buffers reused by Predict
};

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_PREDICTOR_H_
