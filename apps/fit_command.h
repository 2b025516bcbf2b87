// `posereg fit`'s options (apps/fit_command.cc), also built by `compare` and
// `demo`, which run fit as a child command (ToArgs).
#ifndef POSEREG_APPS_FIT_COMMAND_H_
#define POSEREG_APPS_FIT_COMMAND_H_

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "apps/flags.h"
#include "src/train/head_fitter.h"

namespace posereg::apps {

struct FitCommandOptions {
  std::string cache;  // one file, or several separated by commas
  std::string val_cache;
  std::string out;
  // Every fit setting; fit.log_csv and fit.checkpoint_dir default to
  // <out>.log.csv and <out>.ckpt (Resolved()).
  train::FitOptions fit;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag.
  std::string Check() const;
  // fit with the defaults that depend on --out filled in.
  train::FitOptions Resolved() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
  // "fit" and the flags that differ from the defaults.
  std::vector<std::string> ToArgs() const {
    return FlagsToArgs("fit", *this);
  }
};

// fit's --representation and --hidden, which `compare` takes too.
void AddRepresentationFlag(FlagTable* flags, train::FitOptions* fit);
void AddHiddenFlag(FlagTable* flags, train::FitOptions* fit);

}  // namespace posereg::apps

#endif  // POSEREG_APPS_FIT_COMMAND_H_
