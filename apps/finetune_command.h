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
  // Every setting but the two below; finetune.class_ids and
  // finetune.context_padding come from them (Resolve).
  train::FinetuneOptions finetune;
  std::string classes = "all";
  std::optional<double> context_padding;  // unset: the model's

  void AddFlags(FlagTable* flags);
  // The library's options, or false with *error naming the flag.
  bool Resolve(train::FinetuneOptions* options, std::string* error) const;
  // Empty when the options can run, else Resolve's error.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
  // "finetune" and the flags that differ from the defaults.
  std::vector<std::string> ToArgs() const {
    return FlagsToArgs("finetune", *this);
  }
};

}  // namespace posereg::apps

#endif  // POSEREG_APPS_FINETUNE_COMMAND_H_
