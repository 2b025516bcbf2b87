#include "apps/shared_flags.h"

#include "network/model_file.h"

DEFINE_string(out, "", "Output file or directory");
DEFINE_string(model, "", "Model file (HDF5, from posereg import or pretrain)");
DEFINE_string(cache, "", "Feature cache (HDF5, from posereg cache)");
DEFINE_string(val_cache, "", "Validation feature cache (HDF5)");
DEFINE_string(heads, "", "Pose heads file (HDF5, from posereg fit)");
// Dataset objects and their crops (cache, finetune: the crops must be made
// the same way in both).
DEFINE_string(split, "",
              "Split expression, e.g. imagenet_train or pascal_train+"
              "imagenet_train (default: the --filter's own splits for paper "
              "and vk, every record for viewpoint)");
DEFINE_string(filter, "viewpoint",
              "Object rules: viewpoint (any object with a viewpoint; coarse "
              "views with theta = 0), paper (no truncated/occluded), vk (the "
              "V&K test rules)");
DEFINE_string(classes, "all", "Comma-separated class names, or 'all'");
DEFINE_double(context_padding, 0,
              "Fraction of the box width/height added on each side before "
              "resizing (R-CNN's 16 px of 227: 0.082; default: the model's "
              "recorded training crop, else 0)");
DEFINE_string(layer, "fc6", "Feature layer of the network");
DEFINE_uint64(seed, 1, "Random seed");

namespace posereg::apps {

double ContextPaddingFor(const std::string& model_path) {
  gflags::CommandLineFlagInfo info;
  if (gflags::GetCommandLineFlagInfo("context_padding", &info) &&
      !info.is_default) {
    return FLAGS_context_padding;
  }
  double padding = FLAGS_context_padding;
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
