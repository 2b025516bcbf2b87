// posereg cache: features of a dataset's object crops (with 3D pose
// jittering) through a feature network, into a feature cache
// (docs/feature_cache.md). The logic lives in src/features/cache_builder.h.
#include "apps/cache_command.h"

#include <csignal>
#include <cstdio>
#include <iostream>
#include <string>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "apps/stop_signal.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {

void CacheCommandOptions::AddFlags(FlagTable* flags) {
  features::CacheBuildOptions& o = build;
  features::SamplingOptions& s = o.sampling;
  AddSharedFlag(flags, "dataset", &o.dataset);
  AddSharedFlag(flags, "split", &o.split);
  AddSharedFlag(flags, "filter", &o.filter);
  AddSharedFlag(flags, "classes", &o.class_ids);
  AddContextPaddingFlag(flags, &context_padding);
  AddSharedFlag(flags, "model", &o.model);
  AddSharedFlag(flags, "layer", &o.layer);
  AddSharedFlag(flags, "out", &o.out);
  AddEnumFlag(flags, "augment", &s.mode, features::ParseAugmentMode,
              features::AugmentModeName, "none, flip, pose_jitter",
              "none (one crop per object), flip (crop and mirror), "
              "pose_jitter (the --jitter grid)");
  flags->AddCustom(
      "jitter",
      {"string",
       [&s](const std::string& text, std::string* error) {
         augment::JitterOptions grid;
         if (!augment::ParseJitterOptions(text, &grid, error)) return false;
         s.jitter = grid;
         return true;
       },
       [&s] { return s.jitter.ToString(); }},
      "pose_jitter grid: tilt=min:max:step,azimuth=min:max:step,flip=0|1 "
      "(keys not given keep the default's; 'none': one sample; the default "
      "is 162 samples per object)");
  AddEnumFlag(flags, "no_azimuth", &s.no_azimuth,
              features::ParseNoAzimuthPolicy, features::NoAzimuthPolicyName,
              "tilt_flip, skip",
              "Objects that cannot take azimuth shifts (coarse-only view, no "
              "CAD model): tilt_flip (the grid's d_azimuth = 0 part) or skip");
  AddEnumFlag(flags, "resize", &s.crop.resize, augment::ParseResizeMode,
              augment::ResizeModeName,
              "warp, keep_aspect_pad, keep_aspect_context",
              "warp | keep_aspect_pad | keep_aspect_context");
  AddEnumFlag(flags, "border", &s.crop.border, augment::ParseBorderMode,
              augment::BorderModeName, "replicate, constant",
              "Pixels outside the image: replicate or constant (the model's "
              "mean)");
  flags->Add("crop_size", &o.crop_size,
             "Crop side in pixels; 0: the model's input (any other value "
             "must equal it)");
  flags->Add("cache_batch_size", &o.batch_size,
             "Images per forward batch (also spelled --batch_size); a "
             "resumed run keeps the interrupted run's");
  flags->AddAlias("batch_size", "cache_batch_size");
  flags->Add("prefetch", &o.prefetch_batches,
             "Ready batches the input thread may run ahead");
  flags->Add("shard_index", &o.shard_index, "This shard, in [0, num_shards)");
  flags->Add("num_shards", &o.num_shards,
             "Split the objects into this many contiguous shards (join them "
             "with posereg cache-merge)");
  AddSharedFlag(flags, "float16", &o.float16);
  flags->Add("max_batches", &o.max_batches,
             "Stop after this many batches (0: no limit), leaving a "
             "resumable <out>.partial; exit status 3");
  flags->Add("report_json", &report_json,
             "Also write the run's report as JSON here");
  flags->SetsField("classes", "class_ids");
  flags->SetsField("crop_size", "output_size");
  flags->SetsField("prefetch", "prefetch_batches");
  flags->SetsField("augment", "mode");
}

std::string CacheCommandOptions::Check(
    features::CacheBuildOptions* resolved) const {
  features::CacheBuildOptions o = build;
  // A grid other than the default's only does something with pose_jitter.
  if (o.sampling.mode != features::AugmentMode::kPoseJitter &&
      o.sampling.jitter.ToString() != augment::JitterOptions().ToString()) {
    return "--jitter is only used with --augment=pose_jitter (got --augment=" +
           std::string(features::AugmentModeName(o.sampling.mode)) + ")";
  }
  o.sampling.crop.context_padding = ContextPaddingFor(context_padding, o.model);
  o.threads = Common().threads;
  o.show_progress = !Common().quiet;
  // The options alone, then against the model file (its layers and input
  // size), so that a mismatch names the flag too.
  util::OptionError problem = o.Check();
  if (problem.ok()) problem = features::CheckModelMatches(o);
  const std::string error = FlagsExplain(*this, problem);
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
