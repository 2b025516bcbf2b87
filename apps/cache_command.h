// `posereg cache`'s options (apps/cache_command.cc), also built by `demo`,
// which runs cache as a child command (ToArgs).
#ifndef POSEREG_APPS_CACHE_COMMAND_H_
#define POSEREG_APPS_CACHE_COMMAND_H_

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "apps/flags.h"
#include "src/features/cache_builder.h"

namespace posereg::apps {

struct CacheCommandOptions {
  // Every setting but the one below; build.sampling.crop.context_padding
  // comes from it (Check), and build.threads / show_progress from the
  // common flags.
  features::CacheBuildOptions build;
  std::optional<double> context_padding;  // unset: the model's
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
