// The per-object stage of `posereg cache` (docs/feature_cache.md): reads an
// object's image, checks its box, and renders the crops of its augmentation
// grid with their exact rotation labels, ready for the network's input.
//
//   CadLibrary cad(dataset.root);
//   ObjectSampler sampler(sampling, &cad);
//   if (!sampler.Load(object, source_index, &skip)) count skip.reason;
//   for (int k = 0; k < sampler.size(); ++k) {
//     sampler.Render(k, &crop);                  // S x S BGR, buffer reused
//     NormalizeCrop(crop, preprocessing, input);  // planar float [3, S, S]
//     label = sampler.label(k);                  // rotation, viewpoint, ids
//   }
//
// Augmentation modes: none = one unjittered crop; flip = the crop and its
// mirror image; pose_jitter = the grid of SamplingOptions::jitter (default the
// paper's 9 tilts x 9 azimuths x 2 flips = 162). Labels follow jitter.h:
// R(a + d_a, e, t + d_t), and R(-(a + d_a), e, -(t + d_t)) when flipped, with
// (a, e, t) the resolved view of the annotation (dataset.h: the fine angles,
// or the coarse ones with theta = 0).
//
// Azimuth shifts need a camera (a fine view with distance > 0), the object's
// CAD model and a homography fit. An object lacking one of them (e.g. a
// coarse-only PASCAL annotation) gets, by NoAzimuthPolicy, either the
// tilt x flip part of the grid at d_a = 0 (kTiltFlip, the default: those
// labels stay exact) with a counted note, or is skipped (kSkip, counted).
#ifndef POSEREG_SRC_FEATURES_OBJECT_SAMPLER_H_
#define POSEREG_SRC_FEATURES_OBJECT_SAMPLER_H_

#include <cstdint>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "network/model_file.h"
#include "src/augment/jitter.h"
#include "src/data/dataset.h"
#include "src/features/feature_cache.h"

namespace posereg::features {

enum class AugmentMode { kNone, kFlip, kPoseJitter };
// "none" | "flip" | "pose_jitter"; false otherwise.
bool ParseAugmentMode(const std::string& name, AugmentMode* mode);
const char* AugmentModeName(AugmentMode mode);

enum class NoAzimuthPolicy { kTiltFlip, kSkip };
// "tilt_flip" | "skip"; false otherwise.
bool ParseNoAzimuthPolicy(const std::string& name, NoAzimuthPolicy* policy);
const char* NoAzimuthPolicyName(NoAzimuthPolicy policy);

struct SamplingOptions {
  AugmentMode mode = AugmentMode::kNone;
  // The grid of kPoseJitter (ignored by the other modes).
  augment::JitterOptions jitter;
  // Box crop; output_size must be the network's input side.
  augment::CropOptions crop;
  NoAzimuthPolicy no_azimuth = NoAzimuthPolicy::kTiltFlip;

  // The jitter grid the mode stands for: none = one sample, flip = {0, 0}
  // with flip, pose_jitter = `jitter`.
  augment::JitterOptions Grid() const;
  // The grid without azimuth shifts (d_a = 0 only), for objects that cannot
  // take them.
  augment::JitterOptions TiltFlipGrid() const;
  // True when the grid has a nonzero azimuth shift.
  bool HasAzimuthShifts() const;
  // Names the offending field and its value: the crop's own fields
  // ("context_padding"), or "jitter" for the grid ("jitter 'tilt' range
  // 3:1:1 has min > max").
  util::OptionError Check() const;
  // The settings as stored in the cache's `augmentation` attribute (keys
  // sorted, so equal settings give equal strings).
  nlohmann::json ToJson() const;
};

// Counts by reason with the first few details, persisted in cache files as
// JSON {"counts": {reason: n}, "examples": ["reason: detail", ...]} so that
// a resumed run reports the skips of the interrupted one.
struct ReasonCounts {
  static constexpr size_t kMaxExamples = 10;
  std::map<std::string, int64_t> counts;
  std::vector<std::string> examples;

  void Add(const std::string& reason, const std::string& detail);
  void Merge(const ReasonCounts& other);
  int64_t Total() const;
  int64_t Count(const std::string& reason) const;
  bool empty() const { return counts.empty(); }
  // "  <count>  <reason>" lines, then "    e.g. <example>" lines.
  std::string Summary() const;
  nlohmann::json ToJson() const;
  // False (and *out untouched) if `json` is not of the ToJson form.
  static bool FromJson(const nlohmann::json& json, ReasonCounts* out);
};

// CAD/<cls>.mat of a dataset directory, read once per class.
class CadLibrary {
 public:
  explicit CadLibrary(std::string dataset_root);
  // Reads CAD/<cls>.mat if not yet read. False with *error if the file is
  // missing or unreadable.
  bool LoadClass(int class_id, std::string* error);
  // The one-based `cad_index` model of a loaded class, or null with *reason.
  const data::CadModel* Find(int class_id, int cad_index,
                             std::string* reason) const;

 private:
  std::string root_;
  std::map<int, std::vector<data::CadModel>> models_;
  std::map<int, std::string> load_errors_;
};

// Why an object produced no samples: `reason` is a short category for the
// counts (e.g. "image missing or unreadable"), `detail` names the object.
struct SkipReason {
  std::string reason;
  std::string detail;
};

// Sample id of one grid point of an object with id `object_id`
// ("<image_id>_<one-based object index>"): none: the object id; flip:
// "<id>" and "<id>_f"; pose_jitter: "<id>_a<d_a>_t<d_t>" with signed numbers
// ("%+g", e.g. "_a-0.5_t+2"), plus "_f" when flipped.
std::string SampleIdFor(const std::string& object_id, AugmentMode mode,
                        const augment::JitterShift& shift);

class ObjectSampler {
 public:
  // `cad` may be null when the grid has no azimuth shifts; the classes the
  // objects need must be loaded (LoadClass) before Load is called: Load
  // itself does no file I/O other than reading the image.
  ObjectSampler(const SamplingOptions& options, const CadLibrary* cad);

  // Reads the object's image and prepares its samples. False with *skip when
  // the object yields no sample (image missing or unreadable, degenerate
  // box, box outside the image, no usable viewpoint, or no azimuth jitter
  // possible under NoAzimuthPolicy::kSkip).
  bool Load(const data::ObjectSample& object, int32_t source_index,
            SkipReason* skip);
  // The same on an image already in memory (tests, benchmarks); the image is
  // referenced, not copied.
  bool LoadWithImage(const data::ObjectSample& object, int32_t source_index,
                     const cv::Mat& image, SkipReason* skip);

  // Set by the last successful Load when the azimuth shifts were left out
  // (NoAzimuthPolicy::kTiltFlip): why, e.g. "coarse-only viewpoint".
  const SkipReason& note() const { return note_; }
  bool has_note() const { return !note_.reason.empty(); }

  int size() const { return static_cast<int>(labels_.size()); }
  const CacheSample& label(int k) const { return labels_[k]; }
  const augment::JitterShift& shift(int k) const;
  const augment::CropWarp& warp(int k) const;
  // The crop of sample k (S x S, the image's type: 8-bit BGR for files).
  void Render(int k, cv::Mat* crop) const;
  const cv::Mat& image() const { return image_; }
  // Number of samples of the full grid (what an object with a camera and a
  // CAD model yields).
  int grid_size() const { return grid_size_; }

 private:
  bool Prepare(const data::ObjectSample& object, int32_t source_index,
               SkipReason* skip);

  SamplingOptions options_;
  const CadLibrary* cad_;
  augment::AugmentedCropper full_;
  augment::AugmentedCropper tilt_flip_;
  const augment::AugmentedCropper* active_ = nullptr;
  int grid_size_ = 0;
  cv::Mat image_;
  std::vector<CacheSample> labels_;
  SkipReason note_;
  // The last image read (objects of one image follow each other).
  std::string last_path_;
  cv::Mat last_image_;
  bool last_exists_ = false;
};

// The network input of one crop, planar [3, S, S] floats:
//   out[c][y][x] = (crop[y][x][source channel of c] - mean[c]) * scale
// with the crop in BGR order and the network's channel order
// `preprocessing.channel_order` ("BGR" or "RGB"); an empty mean subtracts 0.
// Computed in double and rounded to float once. The crop must be 8-bit
// 3-channel. Every network input is made here: cache, predict, finetune and
// pretrain (training and held-out evaluation).
void NormalizeCrop(const cv::Mat& crop,
                   const network::Preprocessing& preprocessing, float* out);

}  // namespace posereg::features

#endif  // POSEREG_SRC_FEATURES_OBJECT_SAMPLER_H_
