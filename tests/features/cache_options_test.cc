// posereg cache's partial and finished files are resumed only under the same
// fingerprint of CacheBuildOptions::ToJson() (src/util/options_fingerprint.h).
#include <gtest/gtest.h>

#include <string>

#include "src/features/cache_builder.h"
#include "src/util/options_fingerprint.h"

namespace posereg::features {
namespace {

TEST(CacheBuildOptionsFingerprintTest, ResultSettingsChangeIt) {
  const CacheBuildOptions base;
  CacheBuildOptions other_layer = base;
  other_layer.layer = "fc7";
  EXPECT_EQ(util::FirstDifference(util::ResultFingerprint(base),
                                  util::ResultFingerprint(other_layer)),
            "layer = \"fc6\" there, \"fc7\" now");
  CacheBuildOptions other_padding = base;
  other_padding.sampling.crop.context_padding = 0.1;
  EXPECT_NE(util::FirstDifference(util::ResultFingerprint(base),
                                  util::ResultFingerprint(other_padding))
                .find("sampling"),
            std::string::npos);
}

struct CacheBuildOptionsWithFakeOption : CacheBuildOptions {
  int fake_option = 1;
  nlohmann::json ToJson() const {
    nlohmann::json j = CacheBuildOptions::ToJson();
    j["fake_option"] = fake_option;
    return j;
  }
};

TEST(CacheBuildOptionsFingerprintTest, AnAddedOptionChangesIt) {
  CacheBuildOptionsWithFakeOption a, b;
  b.fake_option = 2;
  EXPECT_EQ(util::FirstDifference(util::ResultFingerprint(a),
                                  util::ResultFingerprint(b)),
            "fake_option = 1 there, 2 now");
}

TEST(CacheBuildOptionsFingerprintTest, NonResultFieldsDoNotChangeIt) {
  const CacheBuildOptions base;
  CacheBuildOptions changed = base;
  changed.dataset = "elsewhere";
  changed.model = "copy_of_model.h5";
  changed.out = "other.h5";
  changed.batch_size = 7;
  changed.shard_index = 1;
  changed.num_shards = 2;
  changed.chunk_rows = 64;
  changed.max_batches = 2;
  changed.prefetch_batches = 5;
  changed.threads = 1;
  changed.input_nice = 3;
  changed.show_progress = false;
  EXPECT_NE(changed.ToJson(), base.ToJson());
  EXPECT_EQ(util::ResultFingerprint(changed), util::ResultFingerprint(base));
}

}  // namespace
}  // namespace posereg::features
