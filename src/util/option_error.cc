#include "src/util/option_error.h"

namespace posereg::util {

OptionError InField(const std::string& field, const OptionError& inner) {
  if (inner.ok()) return inner;
  return {field, inner.field.empty()
                     ? " " + inner.problem
                     : " '" + inner.field + "'" + inner.problem};
}

bool OptionsValid(const OptionError& result, std::string* error) {
  if (result.ok()) return true;
  *error = result.Message();
  return false;
}

}  // namespace posereg::util
