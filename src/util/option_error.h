// What an options struct's Check() finds wrong: the field at fault, by its
// name in the library's struct, and the rest of the message. The library
// names its own fields ("batch_size must be at least 2 (BatchNorm), got 1");
// a layer that exposes a field under another name (the command line's flags,
// apps/flags.h FlagTable::Explain) swaps in its own name for the field's, so
// the library never spells a flag.
#ifndef POSEREG_SRC_UTIL_OPTION_ERROR_H_
#define POSEREG_SRC_UTIL_OPTION_ERROR_H_

#include <string>

namespace posereg::util {

struct OptionError {
  // The field at fault; empty when no single field is (the problem then
  // says which, e.g. "both stages are disabled").
  std::string field;
  // What follows the field's name: " must be >= 1, got 0", "=fc9 is not a
  // layer of ...", ": unknown value 'x'". Empty (with `field`) when the
  // options are valid.
  std::string problem;

  bool ok() const { return field.empty() && problem.empty(); }
  // The field's name followed by the problem.
  std::string Message() const { return field + problem; }
};

// `inner`, the error of an options struct held in field `field` of another,
// as the holder's error: {"tilt", " range 3:1:1 has min > max"} in field
// "jitter" is {"jitter", " 'tilt' range 3:1:1 has min > max"}, and
// {"", "grid ... too large"} is {"jitter", " grid ... too large"}. For a
// held struct set by one flag as a whole (fields of a held struct that the
// command sets one by one pass through under their own names instead).
OptionError InField(const std::string& field, const OptionError& inner);

// For callers that report errors as one line: true when `result` is ok,
// else false with *error = result.Message().
bool OptionsValid(const OptionError& result, std::string* error);

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_OPTION_ERROR_H_
