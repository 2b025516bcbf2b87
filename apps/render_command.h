// `posereg render`'s options (apps/render_command.cc), also built by `demo`,
// which runs render as a child command (ToArgs).
#ifndef POSEREG_APPS_RENDER_COMMAND_H_
#define POSEREG_APPS_RENDER_COMMAND_H_

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "apps/flags.h"
#include "src/render/dataset_generator.h"

namespace posereg::apps {

struct RenderCommandOptions {
  // Every dataset and synthesizer setting, its initial value the default;
  // render.synth.height is --size like render.synth.width, and render.threads
  // and render.show_progress are the common flags' (Check).
  render::RenderDatasetOptions render;
  std::string contact_sheet;
  std::string dataset;
  int sheet_per_class = 6;
  int sheet_cell = 160;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag; then
  // *resolved, when given, is the library's options they stand for.
  std::string Check(render::RenderDatasetOptions* resolved = nullptr) const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
  // "render" and the flags that differ from the defaults.
  std::vector<std::string> ToArgs() const {
    return FlagsToArgs("render", *this);
  }
};

}  // namespace posereg::apps

#endif  // POSEREG_APPS_RENDER_COMMAND_H_
