// The fingerprint of a resumable job: its options' ToJson() without the
// fields that do not change its result (paths of logs and checkpoints,
// progress display, budgets of one invocation, ...), which each options
// struct lists once in NonResultFields(). A checkpoint is resumed only under
// an equal fingerprint, so a field added to ToJson() is part of it at once;
// the same JSON is what the job's outputs record as their settings.
//
//   struct JobOptions {
//     nlohmann::json ToJson() const;                        // every field
//     static const std::vector<std::string>& NonResultFields();
//   };
//   const nlohmann::json fingerprint = util::ResultFingerprint(options);
#ifndef POSEREG_SRC_UTIL_OPTIONS_FINGERPRINT_H_
#define POSEREG_SRC_UTIL_OPTIONS_FINGERPRINT_H_

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace posereg::util {

// `options` (a JSON object) without the top-level `keys`; a key that
// `options` does not have is a programming error (a stale list) and throws
// std::logic_error.
nlohmann::json WithoutFields(nlohmann::json options,
                             const std::vector<std::string>& keys);

template <typename Options>
nlohmann::json ResultFingerprint(const Options& options) {
  return WithoutFields(options.ToJson(), Options::NonResultFields());
}

// Empty when the two objects are equal; else the first key (in key order)
// that differs: "<key> = <stored> there, <now> now", "<key> (not stored)"
// or "<key> (no longer a setting)".
std::string FirstDifference(const nlohmann::json& stored,
                            const nlohmann::json& now);

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_OPTIONS_FINGERPRINT_H_
