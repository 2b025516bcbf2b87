// `posereg synth-cache`: the file it writes is the cache MakeSyntheticCache
// makes in process from the same options (every flag reaches its field),
// float16 storage, and bad flags are one clear error without an output.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "src/features/feature_cache.h"
#include "src/features/synthetic_cache.h"
#include "src/util/atomic_file.h"
#include "tests/cli_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::apps {
namespace {

using ::testing::HasSubstr;

int RunCommand(const std::string& args, std::string* output) {
  return test_util::RunPosereg(args, output);
}

class SynthCacheCliTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = temp_dir_.path(); }
  // Options that differ from every default, so a flag that does not reach
  // its field changes the cache.
  static features::SyntheticCacheOptions NonDefaultOptions() {
    features::SyntheticCacheOptions o;
    o.class_names = {"bus", "sofa", "tvmonitor"};
    o.samples_per_class = 7;
    o.feature_dim = 19;
    o.hidden_dim = 5;
    o.noise_sigma = 0.25;
    o.uniform_rotations = true;
    o.mirror_pairs = true;
    o.embedding_seed = 11;
    o.sample_seed = 12;
    return o;
  }
  static std::string NonDefaultFlags() {
    return "--class_names=bus,sofa,tvmonitor --samples_per_class=7 "
           "--feature_dim=19 "
           "--embedding_dim=5 --noise_sigma=0.25 --uniform_rotations "
           "--mirror_pairs "
           "--embedding_seed=11 --sample_seed=12";
  }
  const test_util::ScopedTempDir temp_dir_{"synth_cache_cli"};
  std::string dir_;
};

TEST_F(SynthCacheCliTest, WritesTheCacheMakeSyntheticCacheMakes) {
  const std::string path = dir_ + "/train.h5";
  std::string out;
  ASSERT_EQ(
      RunCommand("synth-cache --out=" + path + " " + NonDefaultFlags(), &out),
      0)
      << out;
  EXPECT_THAT(
      out,
      HasSubstr("42 samples (3 classes x 7 x 2 mirrored), 19-dim float32"));
  const features::FeatureCache expected =
      features::MakeSyntheticCache(NonDefaultOptions());
  const features::FeatureCache got = features::ReadFeatureCache(path);
  EXPECT_FALSE(
      util::FileExists(features::FeatureCacheWriter::PartialPath(path)));
  ASSERT_EQ(got.num_samples, expected.num_samples);
  EXPECT_EQ(got.metadata.class_names, expected.metadata.class_names);
  EXPECT_EQ(got.metadata.feature_dim, 19);
  EXPECT_FALSE(got.metadata.float16);
  EXPECT_EQ(got.features, expected.features);  // float32: bit-identical
  EXPECT_EQ(got.class_ids, expected.class_ids);
  EXPECT_EQ(got.sample_ids, expected.sample_ids);
  EXPECT_EQ(got.source_index, expected.source_index);
  for (int64_t i = 0; i < got.num_samples; ++i) {
    ASSERT_TRUE(got.rotations[i].isApprox(expected.rotations[i], 1e-12)) << i;
    for (int k = 0; k < 3; ++k)
      EXPECT_DOUBLE_EQ(got.viewpoints[i][k], expected.viewpoints[i][k]);
  }

  // A validation cache: same embedding, other samples.
  const std::string val = dir_ + "/val.h5";
  ASSERT_EQ(RunCommand("synth-cache --out=" + val + " " + NonDefaultFlags() +
                           " --sample_seed=13",
                       &out),
            0)
      << out;
  features::SyntheticCacheOptions val_options = NonDefaultOptions();
  val_options.sample_seed = 13;
  const features::FeatureCache val_cache = features::ReadFeatureCache(val);
  EXPECT_EQ(val_cache.features,
            features::MakeSyntheticCache(val_options).features);
  EXPECT_NE(val_cache.features, got.features);
}

TEST_F(SynthCacheCliTest, DefaultsAreTheLibraryDefaults) {
  const std::string path = dir_ + "/default.h5";
  std::string out;
  ASSERT_EQ(RunCommand("synth-cache --out=" + path, &out), 0) << out;
  const features::FeatureCache got = features::ReadFeatureCache(path);
  const features::FeatureCache expected = features::MakeSyntheticCache({});
  EXPECT_EQ(got.metadata.class_names, expected.metadata.class_names);
  EXPECT_EQ(got.features, expected.features);
}

TEST_F(SynthCacheCliTest, Float16StoresHalfPrecisionFeatures) {
  const std::string path = dir_ + "/half.h5";
  std::string out;
  ASSERT_EQ(RunCommand(
                "synth-cache --float16 --out=" + path + " " + NonDefaultFlags(),
                &out),
            0)
      << out;
  EXPECT_THAT(out, HasSubstr("float16"));
  EXPECT_TRUE(features::ReadCacheMetadata(path).float16);
  const features::FeatureCache got = features::ReadFeatureCache(path);
  const features::FeatureCache expected =
      features::MakeSyntheticCache(NonDefaultOptions());
  ASSERT_EQ(got.features.size(), expected.features.size());
  double worst_relative = 0;
  bool all_equal = true;
  for (size_t i = 0; i < got.features.size(); ++i) {
    const double e = expected.features[i];
    worst_relative = std::max(worst_relative,
                              std::abs(got.features[i] - e) /
                                  std::max(std::abs(e), std::ldexp(1.0, -14)));
    all_equal &= got.features[i] == expected.features[i];
  }
  // Half precision: 11 significant bits, so within one unit in the last
  // place, 2^-10 relative (2^-24 absolute below the smallest normal 2^-14),
  // whether HDF5's conversion rounds or truncates.
  EXPECT_LE(worst_relative, std::ldexp(1.0, -10));
  EXPECT_FALSE(all_equal);  // it really was rounded
}

TEST_F(SynthCacheCliTest, BadFlagsAreOneClearErrorAndWriteNothing) {
  const std::string path = dir_ + "/bad.h5";
  std::string out;
  EXPECT_EQ(RunCommand("synth-cache", &out), 1);
  EXPECT_THAT(out, HasSubstr("synth-cache: --out is required"));
  EXPECT_EQ(RunCommand("synth-cache --samples_per_class=0 --out=" + path, &out),
            1);
  EXPECT_THAT(
      out, HasSubstr("synth-cache: --samples_per_class must be >= 1, got 0"));
  EXPECT_EQ(RunCommand("synth-cache --feature_dim=-3 --out=" + path, &out), 1);
  EXPECT_THAT(out, HasSubstr("--feature_dim must be >= 1, got -3"));
  EXPECT_EQ(RunCommand("synth-cache --embedding_dim=0 --out=" + path, &out), 1);
  EXPECT_THAT(out, HasSubstr("--embedding_dim must be >= 1"));
  EXPECT_EQ(RunCommand("synth-cache --noise_sigma=-1 --out=" + path, &out), 1);
  EXPECT_THAT(out, HasSubstr("--noise_sigma must be a finite number >= 0"));
  EXPECT_EQ(
      RunCommand("synth-cache --class_names=car,,bus --out=" + path, &out), 1);
  EXPECT_THAT(out, HasSubstr("--class_names: empty name"));
  EXPECT_EQ(
      RunCommand("synth-cache --class_names=car,bus,car --out=" + path, &out),
      1);
  EXPECT_THAT(out, HasSubstr("'car' appears twice"));
  EXPECT_FALSE(util::FileExists(path));
  // An unwritable place: one line naming the file.
  const std::string nowhere = dir_ + "/no/such/dir/x.h5";
  EXPECT_EQ(RunCommand("synth-cache --out=" + nowhere, &out), 1);
  EXPECT_THAT(out, HasSubstr("synth-cache: cannot write " + nowhere));
  EXPECT_FALSE(util::FileExists(nowhere));
  // A flag of another command is rejected.
  EXPECT_EQ(RunCommand("synth-cache --solver=adam --out=" + path, &out), 2);
}

}  // namespace
}  // namespace posereg::apps
