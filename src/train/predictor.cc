#include "src/train/predictor.h"

#include <glog/logging.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <exception>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "src/augment/jitter.h"
#include "src/data/pascal3d_types.h"
#include "src/eval/distribution_metrics.h"
#include "src/features/object_sampler.h"
#include "src/so3/distance.h"
#include "src/so3/matrix_fisher.h"
#include "src/so3/pascal3d_camera.h"
#include "src/so3/rotation.h"
#include "src/train/flip_tta.h"
#include "src/util/atomic_file.h"
#include "src/util/hdf5_file.h"

namespace posereg::train {
namespace {

bool ParseInterpolation(const std::string& name, int* interpolation) {
  static const std::pair<const char*, int> kNames[] = {
      {"nearest", cv::INTER_NEAREST},
      {"linear", cv::INTER_LINEAR},
      {"cubic", cv::INTER_CUBIC},
      {"area", cv::INTER_AREA},
      {"lanczos4", cv::INTER_LANCZOS4}};
  for (const auto& [n, value] : kNames) {
    if (name == n) {
      *interpolation = value;
      return true;
    }
  }
  return false;
}

// Restores the OpenMP thread count on scope exit.
class ScopedThreads {
 public:
  explicit ScopedThreads(int threads) : before_(omp_get_max_threads()) {
    if (threads > 0) omp_set_num_threads(threads);
  }
  ~ScopedThreads() { omp_set_num_threads(before_); }

 private:
  int before_;
};

std::string LayerList(const network::ArchitectureSpec& spec) {
  std::string names;
  for (const auto& layer : spec.layers) {
    names += (names.empty() ? "" : ", ") + layer.name;
  }
  return names;
}

}  // namespace

bool CropOptionsFromAugmentationJson(const std::string& json_text,
                                     augment::CropOptions* crop,
                                     std::string* error) {
  const nlohmann::json j = nlohmann::json::parse(json_text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) {
    *error = "augmentation attribute is not a JSON object: '" + json_text + "'";
    return false;
  }
  augment::CropOptions out = *crop;
  auto bad = [&](const char* key) {
    *error = std::string("augmentation attribute: ") + key + ": bad value " +
             j[key].dump();
    return false;
  };
  if (j.contains("context_padding")) {
    if (!j["context_padding"].is_number()) return bad("context_padding");
    out.context_padding = j["context_padding"].get<double>();
  }
  if (j.contains("resize")) {
    if (!j["resize"].is_string() ||
        !augment::ParseResizeMode(j["resize"].get<std::string>(),
                                  &out.resize)) {
      return bad("resize");
    }
  }
  if (j.contains("border")) {
    if (!j["border"].is_string() ||
        !augment::ParseBorderMode(j["border"].get<std::string>(),
                                  &out.border)) {
      return bad("border");
    }
  }
  if (j.contains("border_value_bgr")) {
    const nlohmann::json& v = j["border_value_bgr"];
    if (!v.is_array() || v.size() != 3 || !v[0].is_number() ||
        !v[1].is_number() || !v[2].is_number()) {
      return bad("border_value_bgr");
    }
    out.border_value =
        cv::Scalar(v[0].get<double>(), v[1].get<double>(), v[2].get<double>());
  }
  if (j.contains("interpolation")) {
    if (!j["interpolation"].is_string() ||
        !ParseInterpolation(j["interpolation"].get<std::string>(),
                            &out.interpolation)) {
      return bad("interpolation");
    }
  }
  if (j.contains("crop_size")) {
    if (!j["crop_size"].is_number_integer()) return bad("crop_size");
    out.output_size = j["crop_size"].get<int>();
  }
  *crop = out;
  return true;
}

std::unique_ptr<Predictor> Predictor::Create(const PredictorOptions& options,
                                             std::string* error) {
  std::unique_ptr<Predictor> p(new Predictor());
  p->threads_ = options.threads;
  // Heads first: they name the feature layer the model is cut at.
  if (options.heads.empty()) {
    *error = "no heads file given";
    return nullptr;
  }
  if (!util::FileExists(options.heads)) {
    *error = options.heads + ": heads file not found";
    return nullptr;
  }
  try {
    p->heads_ = LoadHeads(options.heads);
  } catch (const std::exception& e) {
    *error = e.what();
    return nullptr;
  }
  const HeadSet& heads = p->heads_;
  if (std::none_of(heads.heads.begin(), heads.heads.end(),
                   [](const auto& h) { return h != nullptr; })) {
    *error = options.heads + ": the heads file holds no head";
    return nullptr;
  }

  // The model, checked as `posereg cache` checks it.
  const std::string& model = options.model;
  if (model.empty()) {
    *error = "no model file given";
    return nullptr;
  }
  if (!util::FileExists(model)) {
    *error = model + ": model file not found";
    return nullptr;
  }
  network::ArchitectureSpec spec;
  try {
    if (!util::IsHdf5File(model)) {
      *error = model + ": not an HDF5 model file";
      return nullptr;
    }
    util::HdfFile file(model, util::HdfFile::Mode::kRead);
    if (!network::ReadNetworkArchitecture(file, "/", &spec, error)) {
      return nullptr;
    }
  } catch (const std::exception& e) {
    *error = model + ": " + e.what();
    return nullptr;
  }
  if (spec.LayerIndex(heads.feature_layer) < 0) {
    *error = options.heads + ": feature_layer '" + heads.feature_layer +
             "' is not a layer of " + model + " (network '" + spec.name +
             "', layers: " + LayerList(spec) + ")";
    return nullptr;
  }
  const network::Shape& input = spec.input_shape;
  if (input.rank() != 3 || input[0] != 3 || input[1] != input[2]) {
    *error =
        model + ": network input " + input.ToString() +
        " is not a square 3-channel image [3, S, S]: not a feature network";
    return nullptr;
  }
  const int side = input[1];
  network::ModelMetadata metadata;
  if (!network::ReadModelMetadata(model, &metadata, error)) return nullptr;
  if (!metadata.has_preprocessing) {
    *error = model +
             ": no /preprocessing (mean, scale, channel order) in the model "
             "file: prediction needs the input normalisation of the cache";
    return nullptr;
  }
  const network::Preprocessing& pre = metadata.preprocessing;
  std::string why;
  if (!pre.Check(3, &why)) {
    *error = model + ": /preprocessing: " + why;
    return nullptr;
  }
  if (pre.channel_order != "BGR" && pre.channel_order != "RGB") {
    *error = model + ": /preprocessing channel_order '" + pre.channel_order +
             "' is not BGR or RGB";
    return nullptr;
  }
  if ((pre.input_height > 0 && pre.input_height != side) ||
      (pre.input_width > 0 && pre.input_width != side)) {
    *error = model + ": /preprocessing input size " +
             std::to_string(pre.input_height) + "x" +
             std::to_string(pre.input_width) +
             " does not match the network input " + input.ToString();
    return nullptr;
  }
  p->net_ = network::LoadModel(model, heads.feature_layer, error);
  if (!p->net_) return nullptr;
  p->net_->SetTraining(false);
  p->preprocessing_ = pre;
  p->input_size_ = side;
  p->feature_dim_ = p->net_->output_shape().NumElements();
  if (p->feature_dim_ != heads.feature_dim) {
    *error = model + " cut after " + heads.feature_layer + " gives " +
             std::to_string(p->feature_dim_) + " features, but " +
             options.heads + " has feature_dim " +
             std::to_string(heads.feature_dim) +
             " (heads trained on features of another network?)";
    return nullptr;
  }

  // Crop options as the cache resolves them (cache_builder.cc): the model's
  // input side, and fills at the model's mean so they are 0 at the input.
  p->crop_ = options.crop;
  p->crop_.output_size = side;
  if (p->crop_.border == augment::BorderMode::kConstant ||
      p->crop_.resize == augment::ResizeMode::kKeepAspectPad) {
    if (pre.mean.size() == 3) {
      const bool rgb = pre.channel_order == "RGB";
      p->crop_.border_value =
          rgb ? cv::Scalar(pre.mean[2], pre.mean[1], pre.mean[0])
              : cv::Scalar(pre.mean[0], pre.mean[1], pre.mean[2]);
    }
  }
  if (const util::OptionError crop = p->crop_.Check(); !crop.ok()) {
    *error = "crop options: " + crop.Message();
    return nullptr;
  }

  // Buffers for a batch of two (direct + mirrored), allocated once.
  const int64_t sample = 3 * static_cast<int64_t>(side) * side;
  p->input_.assign(2 * sample, 0.0f);
  p->features_.assign(2 * p->feature_dim_, 0.0f);
  p->crops_.resize(2);
  {
    ScopedThreads threads(p->threads_);
    p->net_->Reserve(2);
  }
  return p;
}

int Predictor::HeadIndex(const std::string& class_name,
                         std::string* error) const {
  if (data::Pascal3dClassId(class_name) < 0) {
    std::string names;
    for (const char* c : data::Pascal3dClasses()) {
      names += (names.empty() ? "" : ", ") + std::string(c);
    }
    *error =
        "unknown class '" + class_name + "' (PASCAL3D+ classes: " + names + ")";
    return -1;
  }
  std::string with_heads;
  int index = -1;
  for (size_t c = 0; c < heads_.class_names.size(); ++c) {
    if (!heads_.heads[c]) continue;
    with_heads += (with_heads.empty() ? "" : ", ") + heads_.class_names[c];
    if (heads_.class_names[c] == class_name) index = static_cast<int>(c);
  }
  if (index < 0) {
    *error = "the heads file has no head for class '" + class_name +
             "' (heads: " + with_heads + ")";
  }
  return index;
}

bool Predictor::RenderCrop(const cv::Mat& image, const augment::Box& box,
                           bool mirrored, cv::Mat* crop,
                           std::string* error) const {
  if (image.empty() || image.type() != CV_8UC3) {
    *error = "the image must be 8-bit, 3-channel (BGR)";
    return false;
  }
  std::string problem = augment::CheckBox(box);
  if (problem.empty()) {
    problem = augment::CheckBoxOverlapsImage(box, image.cols, image.rows);
  }
  if (!problem.empty()) {
    *error = problem;
    return false;
  }
  // The un-jittered sample of the cache (shift 0, 0; flipped for the mirror).
  augment::JitterShift shift;
  shift.flip = mirrored;
  augment::CropWarp warp;
  if (!augment::JitterCropWarp(box, Eigen::Matrix3d::Identity(), shift, crop_,
                               &warp, error)) {
    return false;
  }
  augment::ApplyCropWarp(image, warp, crop_, crop);
  return true;
}

const float* Predictor::Features(const std::vector<cv::Mat>& crops) {
  CHECK(!crops.empty() && crops.size() <= 2) << "Features takes 1 or 2 crops";
  const int n = static_cast<int>(crops.size());
  const int64_t sample = 3 * static_cast<int64_t>(input_size_) * input_size_;
  for (int i = 0; i < n; ++i) {
    CHECK(crops[i].rows == input_size_ && crops[i].cols == input_size_)
        << "crop is " << crops[i].cols << "x" << crops[i].rows << ", not "
        << input_size_;
    features::NormalizeCrop(crops[i], preprocessing_,
                            input_.data() + i * sample);
  }
  ScopedThreads threads(threads_);
  const network::Tensor in = network::Tensor::View(
      input_.data(), network::Shape{n, 3, input_size_, input_size_});
  const network::Tensor& out = net_->ForwardTo(in, net_->num_layers() - 1);
  std::copy(out.data(), out.data() + n * feature_dim_, features_.data());
  return features_.data();
}

Eigen::Matrix3d Predictor::HeadRotation(int head_index, const float* feature,
                                        std::vector<double>* outputs) {
  CHECK(head_index >= 0 && head_index < static_cast<int>(heads_.heads.size()) &&
        heads_.heads[head_index])
      << "no head " << head_index;
  ScopedThreads threads(threads_);
  return PredictRotations(heads_.heads[head_index].get(), heads_.representation,
                          feature, 1, 1, outputs,
                          heads_.PoseBinsOf(head_index))[0];
}

bool Predictor::Predict(const cv::Mat& image, const augment::Box& box,
                        const std::string& class_name, bool flip_tta,
                        Prediction* out, std::string* error) {
  const int head = HeadIndex(class_name, error);
  if (head < 0) return false;
  if (!RenderCrop(image, box, false, &crops_[0], error)) return false;
  std::vector<cv::Mat> batch = {crops_[0]};
  if (flip_tta) {
    if (!RenderCrop(image, box, true, &crops_[1], error)) return false;
    batch.push_back(crops_[1]);
  }
  const float* features = Features(batch);
  Prediction p;
  p.class_name = class_name;
  p.flip_tta = flip_tta;
  const bool distribution =
      cost_functions::IsProbabilistic(heads_.representation);
  using RowMajor = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
  std::vector<double> outputs;
  p.direct = HeadRotation(head, features, distribution ? &outputs : nullptr);
  p.rotation = p.direct;
  if (distribution)
    p.fisher_parameter = Eigen::Map<const RowMajor>(outputs.data());
  if (flip_tta) {
    p.mirrored = HeadRotation(head, features + feature_dim_,
                              distribution ? &outputs : nullptr);
    if (distribution) {
      // The product of the two distributions.
      p.fisher_parameter = FuseDistributionWithMirror(
          *p.fisher_parameter,
          Eigen::Matrix3d(Eigen::Map<const RowMajor>(outputs.data())));
      p.rotation = so3::ProjectToRotation(*p.fisher_parameter);
    } else {
      try {
        p.rotation = FuseWithMirror(p.direct, p.mirrored);
      } catch (const std::exception& e) {
        *error = e.what();
        return false;
      }
    }
  }
  if (distribution) {
    p.concentration = so3::ComputeProperSvd(*p.fisher_parameter).s;
    p.spread_deg = eval::MedianSpreadDegrees(*p.fisher_parameter);
  }
  const so3::ViewAngles<double> view = so3::RotationToViewpoint(p.rotation);
  p.azimuth_deg = so3::RadToDeg(view.azimuth);
  p.elevation_deg = so3::RadToDeg(view.elevation);
  p.theta_deg = so3::RadToDeg(view.theta);
  *out = p;
  return true;
}

}  // namespace posereg::train
