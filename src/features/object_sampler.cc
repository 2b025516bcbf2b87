#include "src/features/object_sampler.h"

#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "src/data/pascal3d_reader.h"
#include "src/util/atomic_file.h"

namespace posereg::features {
namespace {

const data::CadModel& EmptyCad() {
  static const data::CadModel empty;
  return empty;
}

std::string Number(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%+g", v);
  return buffer;
}

const char* InterpolationName(int interpolation) {
  switch (interpolation) {
    case cv::INTER_NEAREST:
      return "nearest";
    case cv::INTER_LINEAR:
      return "linear";
    case cv::INTER_CUBIC:
      return "cubic";
    case cv::INTER_AREA:
      return "area";
    case cv::INTER_LANCZOS4:
      return "lanczos4";
    default:
      return "other";
  }
}

}  // namespace

bool ParseAugmentMode(const std::string& name, AugmentMode* mode) {
  if (name == "none") {
    *mode = AugmentMode::kNone;
  } else if (name == "flip") {
    *mode = AugmentMode::kFlip;
  } else if (name == "pose_jitter") {
    *mode = AugmentMode::kPoseJitter;
  } else {
    return false;
  }
  return true;
}

const char* AugmentModeName(AugmentMode mode) {
  switch (mode) {
    case AugmentMode::kNone:
      return "none";
    case AugmentMode::kFlip:
      return "flip";
    case AugmentMode::kPoseJitter:
      return "pose_jitter";
  }
  return "none";
}

bool ParseNoAzimuthPolicy(const std::string& name, NoAzimuthPolicy* policy) {
  if (name == "tilt_flip") {
    *policy = NoAzimuthPolicy::kTiltFlip;
  } else if (name == "skip") {
    *policy = NoAzimuthPolicy::kSkip;
  } else {
    return false;
  }
  return true;
}

const char* NoAzimuthPolicyName(NoAzimuthPolicy policy) {
  return policy == NoAzimuthPolicy::kSkip ? "skip" : "tilt_flip";
}

augment::JitterOptions SamplingOptions::Grid() const {
  augment::JitterOptions grid;
  switch (mode) {
    case AugmentMode::kNone:
      grid.tilt = {0, 0, 1};
      grid.azimuth = {0, 0, 1};
      grid.flip = false;
      break;
    case AugmentMode::kFlip:
      grid.tilt = {0, 0, 1};
      grid.azimuth = {0, 0, 1};
      grid.flip = true;
      break;
    case AugmentMode::kPoseJitter:
      grid = jitter;
      break;
  }
  return grid;
}

augment::JitterOptions SamplingOptions::TiltFlipGrid() const {
  augment::JitterOptions grid = Grid();
  grid.azimuth = {0, 0, 1};
  return grid;
}

bool SamplingOptions::HasAzimuthShifts() const {
  for (double d : Grid().azimuth.Values()) {
    if (d != 0) return true;
  }
  return false;
}

util::OptionError SamplingOptions::Check() const {
  // The crop's fields under their own names (a command sets them one by
  // one: --context_padding, --resize, ...); the jitter grid as the field
  // `jitter` (one --jitter=... sets it whole).
  util::OptionError problem = crop.Check();
  if (problem.ok() && mode == AugmentMode::kPoseJitter) {
    problem = util::InField("jitter", jitter.Check());
  }
  return problem;
}

nlohmann::json SamplingOptions::ToJson() const {
  nlohmann::json j;
  j["mode"] = AugmentModeName(mode);
  j["grid"] = Grid().ToString();
  j["samples_per_object"] = Grid().SampleCount();
  j["no_azimuth"] = NoAzimuthPolicyName(no_azimuth);
  j["context_padding"] = crop.context_padding;
  j["resize"] = augment::ResizeModeName(crop.resize);
  j["border"] = augment::BorderModeName(crop.border);
  if (crop.border == augment::BorderMode::kConstant ||
      crop.resize == augment::ResizeMode::kKeepAspectPad) {
    j["border_value_bgr"] = {crop.border_value[0], crop.border_value[1],
                             crop.border_value[2]};
  }
  j["interpolation"] = InterpolationName(crop.interpolation);
  j["crop_size"] = crop.output_size;
  return j;
}

// ---------------------------------------------------------------- counts

void ReasonCounts::Add(const std::string& reason, const std::string& detail) {
  ++counts[reason];
  if (examples.size() < kMaxExamples) {
    examples.push_back(detail.empty() ? reason : reason + ": " + detail);
  }
}

void ReasonCounts::Merge(const ReasonCounts& other) {
  for (const auto& [reason, n] : other.counts) counts[reason] += n;
  for (const std::string& e : other.examples) {
    if (examples.size() < kMaxExamples) examples.push_back(e);
  }
}

int64_t ReasonCounts::Total() const {
  int64_t total = 0;
  for (const auto& entry : counts) total += entry.second;
  return total;
}

int64_t ReasonCounts::Count(const std::string& reason) const {
  const auto it = counts.find(reason);
  return it == counts.end() ? 0 : it->second;
}

std::string ReasonCounts::Summary() const {
  std::ostringstream out;
  for (const auto& [reason, n] : counts) {
    out << "  " << n << "  " << reason << "\n";
  }
  for (const std::string& e : examples) out << "    e.g. " << e << "\n";
  return out.str();
}

nlohmann::json ReasonCounts::ToJson() const {
  nlohmann::json j;
  j["counts"] = nlohmann::json::object();
  for (const auto& [reason, n] : counts) j["counts"][reason] = n;
  j["examples"] = examples;
  return j;
}

bool ReasonCounts::FromJson(const nlohmann::json& json, ReasonCounts* out) {
  if (!json.is_object() || !json.contains("counts") ||
      !json["counts"].is_object() || !json.contains("examples") ||
      !json["examples"].is_array()) {
    return false;
  }
  ReasonCounts parsed;
  for (const auto& [reason, n] : json["counts"].items()) {
    if (!n.is_number_integer()) return false;
    parsed.counts[reason] = n.get<int64_t>();
  }
  for (const auto& e : json["examples"]) {
    if (!e.is_string()) return false;
    parsed.examples.push_back(e.get<std::string>());
  }
  *out = std::move(parsed);
  return true;
}

// ------------------------------------------------------------------- CAD

CadLibrary::CadLibrary(std::string dataset_root)
    : root_(std::move(dataset_root)) {}

bool CadLibrary::LoadClass(int class_id, std::string* error) {
  if (models_.count(class_id)) return true;
  const auto failed = load_errors_.find(class_id);
  if (failed != load_errors_.end()) {
    *error = failed->second;
    return false;
  }
  const std::string cls = data::Pascal3dClasses()[class_id];
  const std::string path = root_ + "/CAD/" + cls + ".mat";
  std::vector<data::CadModel> models;
  std::string why;
  if (!util::FileExists(path)) {
    why = path + ": no CAD file for class " + cls;
  } else if (!data::ReadCadMat(path, cls, &models, &why)) {
    // ReadCadMat names the file.
  } else if (models.empty()) {
    why = path + ": no CAD models in the file";
  }
  if (!why.empty()) {
    load_errors_[class_id] = why;
    *error = why;
    return false;
  }
  models_[class_id] = std::move(models);
  return true;
}

const data::CadModel* CadLibrary::Find(int class_id, int cad_index,
                                       std::string* reason) const {
  const auto it = models_.find(class_id);
  if (it == models_.end()) {
    *reason = "no CAD file for the class";
    return nullptr;
  }
  if (cad_index < 1 || cad_index > static_cast<int>(it->second.size())) {
    *reason = "cad_index " + std::to_string(cad_index) + " outside 1.." +
              std::to_string(it->second.size());
    return nullptr;
  }
  return &it->second[cad_index - 1];
}

// --------------------------------------------------------------- sampler

std::string SampleIdFor(const std::string& object_id, AugmentMode mode,
                        const augment::JitterShift& shift) {
  switch (mode) {
    case AugmentMode::kNone:
      return object_id;
    case AugmentMode::kFlip:
      return shift.flip ? object_id + "_f" : object_id;
    case AugmentMode::kPoseJitter:
      return object_id + "_a" + Number(shift.d_azimuth) + "_t" +
             Number(shift.d_theta) + (shift.flip ? "_f" : "");
  }
  return object_id;
}

ObjectSampler::ObjectSampler(const SamplingOptions& options,
                             const CadLibrary* cad)
    : options_(options),
      cad_(cad),
      full_(options.Grid(), options.crop),
      tilt_flip_(options.TiltFlipGrid(), options.crop),
      grid_size_(options.Grid().SampleCount()) {}

const augment::JitterShift& ObjectSampler::shift(int k) const {
  return active_->sample(k).shift;
}

const augment::CropWarp& ObjectSampler::warp(int k) const {
  return active_->warp(k);
}

void ObjectSampler::Render(int k, cv::Mat* crop) const {
  active_->Render(k, crop);
}

bool ObjectSampler::Load(const data::ObjectSample& object, int32_t source_index,
                         SkipReason* skip) {
  // Objects of one image are consecutive in the object list: decode once.
  if (object.image_path != last_path_ || last_image_.empty()) {
    last_path_ = object.image_path;
    last_image_ = cv::Mat();
    last_exists_ = util::FileExists(object.image_path);
    try {
      if (last_exists_)
        last_image_ = cv::imread(object.image_path, cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
      last_image_ = cv::Mat();
    }
  }
  const cv::Mat image = last_image_;
  const bool exists = last_exists_;
  if (image.empty()) {
    active_ = nullptr;
    labels_.clear();
    image_ = cv::Mat();
    *skip = {exists ? "image unreadable" : "image missing",
             object.image_path + " (object " + object.sample_id + ")"};
    return false;
  }
  return LoadWithImage(object, source_index, image, skip);
}

bool ObjectSampler::LoadWithImage(const data::ObjectSample& object,
                                  int32_t source_index, const cv::Mat& image,
                                  SkipReason* skip) {
  image_ = image;
  if (!Prepare(object, source_index, skip)) {
    active_ = nullptr;
    labels_.clear();
    image_ = cv::Mat();
    return false;
  }
  return true;
}

bool ObjectSampler::Prepare(const data::ObjectSample& object,
                            int32_t source_index, SkipReason* skip) {
  note_ = SkipReason();
  labels_.clear();
  const std::string where = object.sample_id + " in " + object.image_path;
  if (!full_.Error().empty()) {
    *skip = {"bad augmentation options", full_.Error()};
    return false;
  }
  std::string problem = augment::CheckBox(object.bbox);
  if (!problem.empty()) {
    *skip = {"degenerate box", where + ": " + problem};
    return false;
  }
  problem =
      augment::CheckBoxOverlapsImage(object.bbox, image_.cols, image_.rows);
  if (!problem.empty()) {
    *skip = {"box outside the image", where + ": " + problem};
    return false;
  }
  if (object.view.source == data::ViewSource::kNone) {
    *skip = {"no usable viewpoint", where};
    return false;
  }
  // The annotation as the labels use it: the resolved angles (fine, or the
  // coarse ones with theta = 0) and the recorded camera.
  data::Object labelled;
  labelled.class_name = data::Pascal3dClasses()[object.class_id];
  labelled.bbox = object.bbox;
  data::Viewpoint view = object.viewpoint;
  view.azimuth = object.view.azimuth;
  view.elevation = object.view.elevation;
  view.theta = object.view.theta;
  labelled.viewpoint = view;

  active_ = &full_;
  std::string why_no_azimuth;
  const data::CadModel* cad = &EmptyCad();
  if (options_.HasAzimuthShifts()) {
    if (object.view.source != data::ViewSource::kFine || !(view.distance > 0) ||
        !std::isfinite(view.distance)) {
      why_no_azimuth = "coarse-only viewpoint (no camera for azimuth shifts)";
    } else {
      std::string reason;
      cad = cad_ ? cad_->Find(object.class_id, object.cad_index, &reason)
                 : nullptr;
      if (cad == nullptr) {
        why_no_azimuth = "no CAD model for azimuth shifts (" +
                         (cad_ ? reason : std::string("no CAD library")) + ")";
        cad = &EmptyCad();
      }
    }
  }
  std::string error;
  if (why_no_azimuth.empty() && !full_.Reset(image_, labelled, *cad, &error)) {
    if (!options_.HasAzimuthShifts()) {
      *skip = {"crop failed", where + ": " + error};
      return false;
    }
    why_no_azimuth = "azimuth homography failed";
  }
  if (!why_no_azimuth.empty()) {
    if (options_.no_azimuth == NoAzimuthPolicy::kSkip) {
      *skip = {"no azimuth jitter possible: " + why_no_azimuth,
               where + (error.empty() ? "" : ": " + error)};
      return false;
    }
    if (!tilt_flip_.Reset(image_, labelled, EmptyCad(), &error)) {
      *skip = {"crop failed", where + ": " + error};
      return false;
    }
    active_ = &tilt_flip_;
    note_ = {"azimuth shifts left out: " + why_no_azimuth,
             where + (error.empty() ? "" : ": " + error)};
  }
  labels_.resize(active_->size());
  for (int k = 0; k < active_->size(); ++k) {
    const augment::JitterSample& s = active_->sample(k);
    CacheSample& label = labels_[k];
    label.rotation = s.rotation;
    label.viewpoint = {s.viewpoint.azimuth, s.viewpoint.elevation,
                       s.viewpoint.theta};
    label.class_id = object.class_id;
    label.sample_id = SampleIdFor(object.sample_id, options_.mode, s.shift);
    label.source_index = source_index;
  }
  return true;
}

void NormalizeCrop(const cv::Mat& crop,
                   const network::Preprocessing& preprocessing, float* out) {
  CHECK_EQ(crop.type(), CV_8UC3) << "NormalizeCrop needs an 8-bit BGR crop";
  const int rows = crop.rows, cols = crop.cols;
  const int64_t plane = static_cast<int64_t>(rows) * cols;
  const bool rgb = preprocessing.channel_order == "RGB";
  // In double, rounded to float once: the arithmetic `posereg pretrain`
  // trains with (it calls this function too), so that the shipped network
  // sees at inference exactly the inputs it was trained on.
  double mean[3] = {0, 0, 0};
  for (int c = 0; c < 3 && c < static_cast<int>(preprocessing.mean.size());
       ++c) {
    mean[c] = preprocessing.mean[c];
  }
  const double scale = preprocessing.scale;
  // Network channel c reads crop channel source[c] (the crop is BGR).
  const int source[3] = {rgb ? 2 : 0, 1, rgb ? 0 : 2};
  for (int y = 0; y < rows; ++y) {
    const uint8_t* row = crop.ptr<uint8_t>(y);
    for (int c = 0; c < 3; ++c) {
      float* o = out + c * plane + static_cast<int64_t>(y) * cols;
      const int s = source[c];
      const double m = mean[c];
      for (int x = 0; x < cols; ++x)
        o[x] = static_cast<float>((row[3 * x + s] - m) * scale);
    }
  }
}

}  // namespace posereg::features
