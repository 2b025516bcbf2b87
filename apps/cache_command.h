// `posereg cache`'s options (apps/cache_command.cc), also built by `demo`,
// which runs cache as a child command (ToArgs).
#ifndef POSEREG_APPS_CACHE_COMMAND_H_
#define POSEREG_APPS_CACHE_COMMAND_H_

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "apps/flags.h"
#include "src/features/cache_builder.h"

namespace posereg::apps {

struct CacheCommandOptions {
  std::string dataset;
  std::string split;
  std::string filter = "viewpoint";
  std::string classes = "all";
  std::string model;
  std::string layer = "fc6";
  std::string out;
  std::optional<double> context_padding;  // unset: the model's
  std::string augment = "none";
  std::string jitter = "default";
  std::string no_azimuth = "tilt_flip";
  std::string resize = "warp";
  std::string border = "replicate";
  int crop_size = 0;
  int batch_size = 32;
  int prefetch = 2;
  int shard_index = 0;
  int num_shards = 1;
  bool float16 = false;
  int64_t max_batches = 0;
  std::string report_json;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag; then
  // *resolved, when given, is the library's options
  // (src/features/cache_builder.h) they stand for.
  std::string Check(features::CacheBuildOptions* resolved = nullptr) const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
  // "cache" and the flags that differ from the defaults.
  std::vector<std::string> ToArgs() const {
    return FlagsToArgs("cache", *this);
  }
};

}  // namespace posereg::apps

#endif  // POSEREG_APPS_CACHE_COMMAND_H_
