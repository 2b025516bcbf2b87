// The feature cache: HDF5 file written by `posereg cache`, read by `posereg
// fit`, `eval`, `compare` (format in docs/feature_cache.md).
//
//   /features      float32 or float16 [N, D]
//   /rotations     float64 [N, 3, 3]   R = Rz(t) Rx(e - pi/2) Rz(-a), row-major
//   /viewpoints    float64 [N, 3]      azimuth, elevation, theta in degrees
//   /class_ids     int32 [N]           index into /class_names
//   /class_names   strings [C]
//   /sample_ids    strings [N]
//   /source_index  int32 [N]           the un-augmented object a sample came
//   from attributes on /: format = "posereg.features", version = 1, model,
//   layer,
//     input_size, augmentation (JSON), num_samples, complete (1 when finished)
//
// A cache is written under "<path>.partial" and renamed to <path> only when
// complete, so a file under the final name is always finished; a partial file
// can be reopened and appended to (resume).
#ifndef POSEREG_SRC_FEATURES_FEATURE_CACHE_H_
#define POSEREG_SRC_FEATURES_FEATURE_CACHE_H_

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "src/util/hdf5_file.h"

namespace posereg::features {

inline constexpr const char* kCacheFormat = "posereg.features";
inline constexpr int64_t kCacheVersion = 1;

struct CacheMetadata {
  std::string model;         // model file the features came from
  std::string layer;         // e.g. "fc6"
  int input_size = 0;        // network input side, pixels
  std::string augmentation;  // JSON of the augmentation settings
  std::vector<std::string> class_names;
  int64_t feature_dim = 0;
  bool float16 = false;
};

// One sample as written by the caching tool.
struct CacheSample {
  Eigen::Matrix3d rotation;
  std::array<double, 3> viewpoint;  // degrees
  int32_t class_id = 0;
  std::string sample_id;
  int32_t source_index = 0;
};

// In-memory cache: what the solvers train on.
struct FeatureCache {
  CacheMetadata metadata;
  int64_t num_samples = 0;
  // Row-major [N, D].
  std::vector<float> features;
  std::vector<Eigen::Matrix3d> rotations;
  std::vector<std::array<double, 3>> viewpoints;
  std::vector<int32_t> class_ids;
  std::vector<std::string> sample_ids;
  std::vector<int32_t> source_index;

  const float* feature_row(int64_t i) const {
    return features.data() + i * metadata.feature_dim;
  }
  // Sample indices of one class, in file order.
  std::vector<int64_t> IndicesOfClass(int32_t class_id) const;
};

// Appends samples in chunks. Create() starts "<path>.partial"; Open() reopens
// an existing partial file to resume (its rows so far are kept).
class FeatureCacheWriter {
 public:
  static std::unique_ptr<FeatureCacheWriter> Create(
      const std::string& path, const CacheMetadata& metadata,
      int64_t chunk_rows = 256);
  // Returns nullptr when no partial file exists. Throws if it exists but its
  // metadata differs from `metadata` (a different run).
  static std::unique_ptr<FeatureCacheWriter> Resume(
      const std::string& path, const CacheMetadata& metadata);

  // Rows already in the file.
  int64_t num_samples() const { return num_samples_; }
  // features: samples.size() * feature_dim floats, row-major.
  void Append(const std::vector<CacheSample>& samples, const float* features);
  // Marks the file complete and renames it to the final path.
  void Finish();

  static std::string PartialPath(const std::string& path) {
    return path + ".partial";
  }

  // The open partial file, for writers that keep attributes of their own
  // beside the format's (e.g. the caching tool's provenance and skip
  // counts); they are flushed with the next Append.
  util::HdfFile& file() { return *file_; }

 private:
  FeatureCacheWriter(std::string path, CacheMetadata metadata,
                     std::unique_ptr<util::HdfFile> file, int64_t num_samples);
  std::string path_;
  CacheMetadata metadata_;
  std::unique_ptr<util::HdfFile> file_;
  int64_t num_samples_;
};

// Reads a finished cache and validates its format: every dataset present,
// first dimensions equal, class ids within class_names, rotations in SO(3).
// Throws std::runtime_error naming the file and the field.
FeatureCache ReadFeatureCache(const std::string& path);
CacheMetadata ReadCacheMetadata(const std::string& path);

// Rows [begin, begin + count) of a cache file (finished or partial) open
// for reading: labels into *samples, features (converted to float) into
// *features, row-major [count, D]. Memory is bounded by the block, so large
// caches can be streamed (merges). Throws util::HdfError naming the file
// and dataset on a bad range or a corrupt file.
void ReadCacheRows(const util::HdfFile& file, int64_t begin, int64_t count,
                   std::vector<CacheSample>* samples,
                   std::vector<float>* features);

// The samples of several caches of the same features (same layer and
// feature dimension, e.g. the paper's augmented real images plus rendered
// images), in order: class ids are remapped onto the union of the class
// names (first appearance order), source_index is offset so that objects of
// different caches stay distinct, and the metadata's augmentation becomes a
// JSON array of the parts' settings. `names` (one per cache, for messages)
// and `caches` have the same size >= 1. Throws std::runtime_error naming the
// caches when layers, dimensions or input sizes differ.
FeatureCache ConcatenateCaches(const std::vector<std::string>& names,
                               std::vector<FeatureCache> caches);

// Writes a whole in-memory cache (tests, synthetic caches, merges).
void WriteFeatureCache(const std::string& path, const FeatureCache& cache);

}  // namespace posereg::features

#endif  // POSEREG_SRC_FEATURES_FEATURE_CACHE_H_
