// posereg cache: features of a dataset's object crops (with 3D pose
// jittering) through a feature network, into a feature cache
// (docs/feature_cache.md). The logic lives in src/features/cache_builder.h.
#include "apps/cache_command.h"

#include <csignal>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "apps/stop_signal.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {
namespace {

bool ParseClasses(const std::string& text, std::vector<int>* ids,
                  std::string* error) {
  ids->clear();
  if (text == "all" || text.empty()) return true;
  std::stringstream in(text);
  std::string name;
  while (std::getline(in, name, ',')) {
    const int id = data::Pascal3dClassId(name);
    if (id < 0) {
      *error = "--classes: unknown class '" + name + "'";
      return false;
    }
    ids->push_back(id);
  }
  return true;
}

}  // namespace

void CacheCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "dataset", &dataset);
  AddSharedFlag(flags, "split", &split);
  AddSharedFlag(flags, "filter", &filter);
  AddSharedFlag(flags, "classes", &classes);
  AddContextPaddingFlag(flags, &context_padding);
  AddSharedFlag(flags, "model", &model);
  AddSharedFlag(flags, "layer", &layer);
  AddSharedFlag(flags, "out", &out);
  flags->Add("augment", &augment,
             "none (one crop per object), flip (crop and mirror), "
             "pose_jitter (the --jitter grid)");
  flags->Add("jitter", &jitter,
             "pose_jitter grid: tilt=min:max:step,azimuth=min:max:step,"
             "flip=0|1 (default tilt=-4:4:1,azimuth=-2:2:0.5,flip=1: 162 "
             "samples per object)");
  flags->Add("no_azimuth", &no_azimuth,
             "Objects that cannot take azimuth shifts (coarse-only view, no "
             "CAD model): tilt_flip (the grid's d_azimuth = 0 part) or skip");
  flags->Add("resize", &resize, "warp | keep_aspect_pad | keep_aspect_context");
  flags->Add("border", &border,
             "Pixels outside the image: replicate or constant (the model's "
             "mean)");
  flags->Add("crop_size", &crop_size,
             "Crop side in pixels; 0: the model's input (any other value "
             "must equal it)");
  flags->Add("cache_batch_size", &batch_size,
             "Images per forward batch (also spelled --batch_size); a "
             "resumed run keeps the interrupted run's");
  flags->AddAlias("batch_size", "cache_batch_size");
  flags->Add("prefetch", &prefetch,
             "Ready batches the input thread may run ahead");
  flags->Add("shard_index", &shard_index, "This shard, in [0, num_shards)");
  flags->Add("num_shards", &num_shards,
             "Split the objects into this many contiguous shards (join them "
             "with posereg cache-merge)");
  AddSharedFlag(flags, "float16", &float16);
  flags->Add("max_batches", &max_batches,
             "Stop after this many batches (0: no limit), leaving a "
             "resumable <out>.partial; exit status 3");
  flags->Add("report_json", &report_json,
             "Also write the run's report as JSON here");
  flags->SetsField("classes", "class_ids");
  flags->SetsField("crop_size", "output_size");
  flags->SetsField("prefetch", "prefetch_batches");
}

std::string CacheCommandOptions::Check(
    features::CacheBuildOptions* resolved) const {
  features::CacheBuildOptions o;
  std::string error;
  o.dataset = dataset;
  o.split = split;
  o.filter = filter;
  if (!ParseClasses(classes, &o.class_ids, &error)) return error;
  o.model = model;
  o.layer = layer;
  o.out = out;
  features::SamplingOptions& s = o.sampling;
  if (!features::ParseAugmentMode(augment, &s.mode)) {
    return "--augment='" + augment + "' is not one of none, flip, pose_jitter";
  }
  if (!augment::ParseJitterOptions(jitter, &s.jitter, &error))
    return "--jitter: " + error;
  if (jitter != "default" && s.mode != features::AugmentMode::kPoseJitter) {
    return "--jitter is only used with --augment=pose_jitter (got --augment=" +
           augment + ")";
  }
  if (!features::ParseNoAzimuthPolicy(no_azimuth, &s.no_azimuth)) {
    return "--no_azimuth='" + no_azimuth + "' is not tilt_flip or skip";
  }
  s.crop.context_padding = ContextPaddingFor(context_padding, model);
  if (!augment::ParseResizeMode(resize, &s.crop.resize)) {
    return "--resize='" + resize +
           "' is not warp, keep_aspect_pad or keep_aspect_context";
  }
  if (!augment::ParseBorderMode(border, &s.crop.border)) {
    return "--border='" + border + "' is not replicate or constant";
  }
  o.crop_size = crop_size;
  o.batch_size = batch_size;
  o.prefetch_batches = prefetch;
  o.shard_index = shard_index;
  o.num_shards = num_shards;
  o.float16 = float16;
  o.max_batches = max_batches;
  o.threads = Common().threads;
  o.show_progress = !Common().quiet;
  // The options alone, then against the model file (its layers and input
  // size), so that a mismatch names the flag too.
  util::OptionError problem = o.Check();
  if (problem.ok()) problem = features::CheckModelMatches(o);
  error = FlagsExplain(*this, problem);
  if (error.empty() && resolved != nullptr) *resolved = o;
  return error;
}

namespace {

int RunCache(int argc, char** argv) {
  CacheCommandOptions command;
  features::CacheBuildOptions options;
  if (const int status =
          ParseAndCheckCommandOptions("cache", argc, argv, &command, &options))
    return status;
  std::string error;
  features::CacheBuildReport report;
  bool ok;
  {
    // Ctrl-C / SIGTERM: finish the batch in flight, keep the partial file.
    const StopPolling stop;
    options.stop = stop.flag();
    ok = features::BuildFeatureCache(options, &report, &error);
  }
  if (!ok) return Fail("cache: " + error);
  std::cerr << report.Summary();
  const nlohmann::json json = report.ToJson();
  std::cout << json.dump() << std::endl;
  if (!command.report_json.empty() &&
      !util::WriteFileAtomically(command.report_json, json.dump(2) + "\n",
                                 &error)) {
    return Fail("cache: " + error);
  }
  switch (report.outcome) {
    case features::BuildOutcome::kStopped:
      return 3;
    case features::BuildOutcome::kInterrupted:
      return 128 + (StopSignal() ? StopSignal() : SIGINT);
    default:
      return 0;
  }
}

POSEREG_COMMAND(
    30, "cache",
    "Cache network features of object crops, with 3D pose jittering",
    "Usage: posereg cache --dataset=DIR [--split=imagenet_train] "
    "--model=MODEL.h5 "
    "[--layer=fc6] [--augment=none|flip|pose_jitter] [--jitter=GRID] "
    "--out=CACHE.h5\n\n"
    "Crops every object's box (--context_padding), resizes it to the network "
    "input, "
    "applies the model's mean and scale, runs the network to --layer and "
    "writes the "
    "features with exact rotation labels (docs/feature_cache.md). Input "
    "decoding and "
    "augmentation run in a second thread, overlapping the forward pass. "
    "Interrupted "
    "runs (Ctrl-C, kill) leave <out>.partial: the same command resumes it, and "
    "the "
    "result equals an uninterrupted run. Exit status: 0 done, 1 error, 3 "
    "stopped by "
    "--max_batches, 130/143 interrupted by SIGINT/SIGTERM.",
    RunCache);

}  // namespace
}  // namespace posereg::apps
