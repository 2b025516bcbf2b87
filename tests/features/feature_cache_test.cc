#include "src/features/feature_cache.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <stdexcept>

#include "src/features/synthetic_cache.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "src/util/atomic_file.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::features {
namespace {

FeatureCache SmallCache() {
  SyntheticCacheOptions o;
  o.class_names = {"aeroplane", "car", "tvmonitor"};
  o.samples_per_class = 7;
  o.feature_dim = 16;
  return MakeSyntheticCache(o);
}

TEST(FeatureCacheTest, WriteReadRoundTrip) {
  const FeatureCache cache = SmallCache();
  const test_util::ScopedTempDir dir("feature_cache");
  const std::string path = dir.File("cache.h5");
  WriteFeatureCache(path, cache);
  EXPECT_FALSE(util::FileExists(FeatureCacheWriter::PartialPath(path)));
  const FeatureCache back = ReadFeatureCache(path);
  ASSERT_EQ(back.num_samples, 21);
  EXPECT_EQ(back.features, cache.features);
  EXPECT_EQ(back.class_ids, cache.class_ids);
  EXPECT_EQ(back.sample_ids, cache.sample_ids);
  EXPECT_EQ(back.metadata.class_names, cache.metadata.class_names);
  EXPECT_EQ(back.metadata.feature_dim, 16);
  for (int64_t i = 0; i < back.num_samples; ++i) {
    EXPECT_EQ(back.rotations[i], cache.rotations[i]);
    EXPECT_EQ(back.viewpoints[i], cache.viewpoints[i]);
  }
  EXPECT_EQ(back.IndicesOfClass(1).size(), 7u);
}

// Two caches with overlapping class lists: every sample of the result is the
// same row of its part, with its class found by name, and the parts'
// objects (source_index) stay apart.
TEST(FeatureCacheTest, ConcatenateRemapsClassesAndSources) {
  SyntheticCacheOptions a_options;
  a_options.class_names = {"car", "chair"};
  a_options.samples_per_class = 3;
  a_options.feature_dim = 5;
  SyntheticCacheOptions b_options = a_options;
  b_options.class_names = {"bus", "car"};
  b_options.sample_seed = 9;
  const FeatureCache a = MakeSyntheticCache(a_options);
  const FeatureCache b = MakeSyntheticCache(b_options);
  const FeatureCache both = ConcatenateCaches({"a.h5", "b.h5"}, {a, b});
  ASSERT_EQ(both.num_samples, a.num_samples + b.num_samples);
  EXPECT_EQ(both.metadata.class_names,
            (std::vector<std::string>{"car", "chair", "bus"}));
  EXPECT_EQ(both.features.size(), static_cast<size_t>(both.num_samples * 5));
  int32_t a_sources = 0;
  for (int32_t s : a.source_index) a_sources = std::max(a_sources, s + 1);
  for (int64_t i = 0; i < both.num_samples; ++i) {
    const bool from_a = i < a.num_samples;
    const FeatureCache& part = from_a ? a : b;
    const int64_t j = from_a ? i : i - a.num_samples;
    EXPECT_EQ(both.metadata.class_names[both.class_ids[i]],
              part.metadata.class_names[part.class_ids[j]]);
    EXPECT_EQ(both.source_index[i],
              part.source_index[j] + (from_a ? 0 : a_sources));
    EXPECT_EQ(both.sample_ids[i], part.sample_ids[j]);
    EXPECT_EQ(both.rotations[i], part.rotations[j]);
    for (int d = 0; d < 5; ++d) {
      EXPECT_EQ(both.feature_row(i)[d], part.feature_row(j)[d]);
    }
  }
  // The car samples of both parts are one class.
  EXPECT_EQ(both.IndicesOfClass(0).size(), 6u);

  FeatureCache wider = MakeSyntheticCache(b_options);
  wider.metadata.feature_dim = 6;
  try {
    ConcatenateCaches({"a.h5", "wide.h5"}, {a, wider});
    FAIL() << "caches of different feature dimensions were concatenated";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("wide.h5"), std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("feature dimension"),
              std::string::npos)
        << e.what();
  }
}

TEST(FeatureCacheTest, SyntheticViewpointsMatchRotations) {
  const FeatureCache cache = SmallCache();
  for (int64_t i = 0; i < cache.num_samples; ++i) {
    const auto& v = cache.viewpoints[i];
    const Eigen::Matrix3d R = so3::ViewpointToRotation(
        so3::DegToRad(v[0]), so3::DegToRad(v[1]), so3::DegToRad(v[2]));
    EXPECT_LT(so3::GeodesicDistance(R, cache.rotations[i]), 1e-12);
  }
}

TEST(FeatureCacheTest, ResumeKeepsCommittedRowsAndGivesTheSameFile) {
  const FeatureCache cache = SmallCache();
  const test_util::ScopedTempDir dir("feature_cache");
  const std::string path = dir.File("resume.h5");
  std::vector<CacheSample> samples(cache.num_samples);
  for (int64_t i = 0; i < cache.num_samples; ++i) {
    samples[i] = {cache.rotations[i], cache.viewpoints[i], cache.class_ids[i],
                  cache.sample_ids[i], cache.source_index[i]};
  }
  const int64_t d = cache.metadata.feature_dim;
  {
    auto writer = FeatureCacheWriter::Create(path, cache.metadata, 4);
    writer->Append({samples.begin(), samples.begin() + 10},
                   cache.features.data());
    // Destroyed without Finish(): an interrupted run.
  }
  EXPECT_FALSE(util::FileExists(path));
  EXPECT_THROW(ReadFeatureCache(FeatureCacheWriter::PartialPath(path)),
               std::runtime_error);
  CacheMetadata other = cache.metadata;
  other.layer = "fc7";
  EXPECT_THROW(FeatureCacheWriter::Resume(path, other), std::runtime_error);
  auto writer = FeatureCacheWriter::Resume(path, cache.metadata);
  ASSERT_NE(writer, nullptr);
  EXPECT_EQ(writer->num_samples(), 10);
  writer->Append({samples.begin() + 10, samples.end()},
                 cache.features.data() + 10 * d);
  writer->Finish();
  const FeatureCache back = ReadFeatureCache(path);
  EXPECT_EQ(back.features, cache.features);
  EXPECT_EQ(back.sample_ids, cache.sample_ids);
}

TEST(FeatureCacheTest, InvalidCachesAreRejectedWithTheField) {
  FeatureCache cache = SmallCache();
  const test_util::ScopedTempDir dir("feature_cache");
  const std::string path = dir.File("invalid.h5");
  cache.class_ids[3] = 5;  // only 3 classes
  WriteFeatureCache(path, cache);
  try {
    ReadFeatureCache(path);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/class_ids[3]"), std::string::npos)
        << e.what();
  }
  cache = SmallCache();
  cache.rotations[2](0, 0) += 0.1;
  WriteFeatureCache(path, cache);
  EXPECT_THROW(ReadFeatureCache(path), std::runtime_error);
  {
    util::HdfFile f(path, util::HdfFile::Mode::kCreate);
    f.WriteStrings("/x", {"y"});
  }
  EXPECT_THROW(ReadFeatureCache(path), std::runtime_error);
}

}  // namespace
}  // namespace posereg::features
