// `posereg finetune`'s options (apps/finetune_command.cc), also built by
// `demo`, which runs finetune as a child command (ToArgs).
#ifndef POSEREG_APPS_FINETUNE_COMMAND_H_
#define POSEREG_APPS_FINETUNE_COMMAND_H_

#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "apps/flags.h"
#include "src/train/finetuner.h"

namespace posereg::apps {

struct FinetuneCommandOptions {
  // Every setting but the one below; finetune.context_padding comes from
  // it (Check).
  train::FinetuneOptions finetune;
  std::optional<double> context_padding;  // unset: the model's

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag; then
  // *resolved, when given, is the library's options they stand for.
  std::string Check(train::FinetuneOptions* resolved = nullptr) const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
  // "finetune" and the flags that differ from the defaults.
  std::vector<std::string> ToArgs() const {
    return FlagsToArgs("finetune", *this);
  }
};

}  // namespace posereg::apps

#endif  // POSEREG_APPS_FINETUNE_COMMAND_H_
