#include "src/util/option_error.h"

namespace posereg::util {

bool OptionsValid(const OptionError& result, std::string* error) {
  if (result.ok()) return true;
  *error = result.Message();
  return false;
}

}  // namespace posereg::util
