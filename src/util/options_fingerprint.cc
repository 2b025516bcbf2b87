#include "src/util/options_fingerprint.h"

#include <stdexcept>

namespace posereg::util {

nlohmann::json WithoutFields(nlohmann::json options,
                             const std::vector<std::string>& keys) {
  for (const std::string& key : keys) {
    if (options.erase(key) != 1) {
      throw std::logic_error("non-result field '" + key +
                             "' is not in the options' JSON");
    }
  }
  return options;
}

std::string FirstDifference(const nlohmann::json& stored,
                            const nlohmann::json& now) {
  for (auto it = now.begin(); it != now.end(); ++it) {
    if (!stored.contains(it.key())) return it.key() + " (not stored)";
    if (stored[it.key()] != it.value()) {
      return it.key() + " = " + stored[it.key()].dump() + " there, " +
             it.value().dump() + " now";
    }
  }
  for (auto it = stored.begin(); it != stored.end(); ++it) {
    if (!now.contains(it.key())) return it.key() + " (no longer a setting)";
  }
  return "";
}

}  // namespace posereg::util
