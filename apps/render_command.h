// `posereg render`'s options (apps/render_command.cc), also built by `demo`,
// which runs render as a child command (ToArgs).
#ifndef POSEREG_APPS_RENDER_COMMAND_H_
#define POSEREG_APPS_RENDER_COMMAND_H_

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "apps/flags.h"
#include "src/render/dataset_generator.h"

namespace posereg::apps {

struct RenderCommandOptions {
  std::string out;
  std::string classes = "all";
  int images_per_class = 100;
  std::string sampler = "real";
  std::string pose_list;
  int size = 224;
  uint64_t seed = 1;
  uint64_t cad_seed = 1;
  int cad_per_class = 10;
  std::string split = "train";
  std::string source = "imagenet";
  std::string backgrounds;
  int supersample = 2;
  double viewport = 3000;
  double fill_min = 0.6;
  double fill_max = 0.85;
  double truncation = 0.0;
  double occlusion = 0.0;
  double occlusion_flag_fraction = 0.15;
  double noise = 0.01;
  std::string image_format = "jpg";
  int jpeg_quality = 92;
  bool write_masks = true;
  bool overwrite = false;
  std::string contact_sheet;
  std::string dataset;
  int sheet_per_class = 6;
  int sheet_cell = 160;

  void AddFlags(FlagTable* flags);
  // The library's options, checked; false with *error, one line naming the
  // flag.
  bool ToDatasetOptions(render::RenderDatasetOptions* options,
                        std::string* error) const;
  // Empty when the options can run, else ToDatasetOptions' error.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
  // "render" and the flags that differ from the defaults.
  std::vector<std::string> ToArgs() const {
    return FlagsToArgs("render", *this);
  }
};

}  // namespace posereg::apps

#endif  // POSEREG_APPS_RENDER_COMMAND_H_
