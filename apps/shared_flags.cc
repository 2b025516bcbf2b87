#include "apps/shared_flags.h"

#include <glog/logging.h>

#include <map>
#include <sstream>

#include "network/model_file.h"
#include "src/data/pascal3d_types.h"

namespace posereg::apps {
namespace {

const std::string& Description(const std::string& name) {
  static const std::map<std::string, std::string> descriptions = {
      {"out", "Output file or directory"},
      {"model", "Model file (HDF5, from posereg import or pretrain)"},
      {"cache", "Feature cache (HDF5, from posereg cache)"},
      {"val_cache", "Validation feature cache (HDF5)"},
      {"heads", "Pose heads file (HDF5, from posereg fit)"},
      {"dataset",
       "Dataset directory: PASCAL3D+ layout (Annotations/, Image_sets/, ...) "
       "or a directory holding voc12val_records.mat"},
      // Dataset objects and their crops (cache, finetune: the crops must be
      // made the same way in both).
      {"split",
       "Split expression, e.g. imagenet_train or pascal_train+imagenet_train "
       "(default: the --filter's own splits for paper and vk, every record "
       "for viewpoint)"},
      {"filter",
       "Object rules: viewpoint (any object with a viewpoint; coarse views "
       "with theta = 0), paper (no truncated/occluded), vk (the V&K test "
       "rules)"},
      {"classes", "Comma-separated class names, or 'all'"},
      {"backgrounds",
       "Directory of background photos (searched recursively), or 'auto' "
       "for the Debian photo packages scripts/install_deps.sh installs "
       "(default: procedural clutter)"},
      {"layer", "Feature layer of the network"},
      {"seed", "Random seed"},
      {"float16", "Store /features as float16"},
  };
  const auto it = descriptions.find(name);
  CHECK(it != descriptions.end()) << "no shared flag --" << name;
  return it->second;
}

}  // namespace

void AddSharedFlag(FlagTable* flags, const std::string& name,
                   std::string* field) {
  flags->Add(name, field, Description(name));
}

void AddSharedFlag(FlagTable* flags, const std::string& name, uint64_t* field) {
  flags->Add(name, field, Description(name));
}

void AddSharedFlag(FlagTable* flags, const std::string& name, bool* field) {
  flags->Add(name, field, Description(name));
}

void AddSharedFlag(FlagTable* flags, const std::string& name,
                   std::vector<int>* class_ids) {
  CHECK_EQ(name, "classes") << "no shared class-list flag --" << name;
  FlagTable::Custom custom;
  custom.parse = [class_ids](const std::string& text, std::string* error) {
    std::vector<int> ids;
    if (text != "all" && !text.empty()) {
      std::stringstream in(text);
      std::string class_name;
      while (std::getline(in, class_name, ',')) {
        const int id = data::Pascal3dClassId(class_name);
        if (id < 0) {
          std::string known;
          for (const char* c : data::Pascal3dClasses())
            known += (known.empty() ? "" : ", ") + std::string(c);
          *error = "unknown class '" + class_name + "' (" + known + ")";
          return false;
        }
        ids.push_back(id);
      }
    }
    *class_ids = ids;
    return true;
  };
  custom.show = [class_ids] {
    if (class_ids->empty()) return std::string("all");
    std::string names;
    for (const int id : *class_ids)
      names += (names.empty() ? "" : ",") +
               std::string(data::Pascal3dClasses().at(id));
    return names;
  };
  flags->AddCustom(name, custom, Description(name));
}

void AddTtaFlag(FlagTable* flags, bool* flip, const std::string& help) {
  flags->AddCustom("tta",
                   {"string",
                    [flip](const std::string& text, std::string* error) {
                      if (text != "none" && text != "flip") {
                        *error = "unknown value '" + text + "' (none, flip)";
                        return false;
                      }
                      *flip = text == "flip";
                      return true;
                    },
                    [flip] { return std::string(*flip ? "flip" : "none"); }},
                   help);
}

void AddContextPaddingFlag(FlagTable* flags, std::optional<double>* field) {
  flags->Add("context_padding", field,
             "Fraction of the box width/height added on each side before "
             "resizing (R-CNN's 16 px of 227: 0.082; default: the model's "
             "recorded training crop, else 0)",
             "0");
}

double ContextPaddingFor(const std::optional<double>& given,
                         const std::string& model_path) {
  if (given.has_value()) return *given;
  double padding = 0;
  RecordedContextPadding(model_path, &padding);
  return padding;
}

bool RecordedContextPadding(const std::string& model_path, double* padding) {
  network::ModelMetadata metadata;
  std::string ignored;
  if (model_path.empty() ||
      !network::ReadModelMetadata(model_path, &metadata, &ignored) ||
      !metadata.has_preprocessing ||
      metadata.preprocessing.context_padding < 0) {
    return false;
  }
  *padding = metadata.preprocessing.context_padding;
  return true;
}

}  // namespace posereg::apps
