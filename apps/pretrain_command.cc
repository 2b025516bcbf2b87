// posereg pretrain: trains the feature network from scratch as a classifier
// of rendered CAD instances (or categories). Logic lives in
// src/train/pretrainer.h.
#include <omp.h>

#include <cstdio>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "apps/stop_signal.h"
#include "src/train/pretrainer.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {
namespace {

struct PretrainCommandOptions {
  // Every setting, its initial value the default; an empty
  // pretrain.architecture is data/arch/vggm_small.json (Check).
  train::PretrainOptions pretrain;
  bool plot_only = false;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag; then
  // *resolved, when given, is the library's options with the architecture
  // and the paths that default from --out filled in.
  std::string Check(train::PretrainOptions* resolved = nullptr) const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

void PretrainCommandOptions::AddFlags(FlagTable* flags) {
  train::PretrainOptions& o = pretrain;
  AddSharedFlag(flags, "out", &o.out);
  AddSharedFlag(flags, "seed", &o.seed);
  flags->Add("arch", &o.architecture,
             "Architecture JSON; its last inner_product layer is resized to "
             "the number of classes (default: data/arch/vggm_small.json of "
             "the current directory, else of the source tree)");
  AddEnumFlag(flags, "target", &o.target, train::ParsePretrainTarget,
              train::PretrainTargetName,
              "instance, instance_view, category, viewpoint",
              "Classification target: instance (CAD instance across all "
              "categories, 12 x cad_per_class classes), instance_view (CAD "
              "instance x azimuth bin, 12 x cad_per_class x view_bins), "
              "category (12) or viewpoint (category, then that category's "
              "azimuth, elevation and theta bins, as Render for CNN)");
  flags->Add("view_bins", &o.view_bins,
             "instance_view, viewpoint: azimuth bins (of 360 / n degrees, bin "
             "0 centred on azimuth 0)");
  flags->Add("elevation_bins", &o.elevation_bins,
             "viewpoint: elevation bins over [-30, 90) degrees");
  flags->Add("theta_bins", &o.theta_bins,
             "viewpoint: in-plane rotation bins over [-30, 30) degrees");
  flags->Add("cad_per_class", &o.cad_per_class,
             "Procedural CAD instances per class");
  flags->Add("cad_seed", &o.cad_seed,
             "Seed of the procedural CAD instances (posereg render uses 1)");
  flags->Add("render_size", &o.render_size,
             "Side of the rendered image the object box is cropped from");
  flags->Add("supersample", &o.supersample,
             "Anti-aliasing samples per pixel side");
  flags->Add("uniform_fraction", &o.uniform_fraction,
             "Share of viewpoints from the uniform sampler (the rest from "
             "the real-like sampler)");
  flags->Add("occlusion", &o.occlusion_probability, "Probability of occluders");
  flags->Add("truncation", &o.truncation_probability,
             "Probability of truncation");
  AddSharedFlag(flags, "backgrounds", &o.backgrounds_dir);
  flags->Add("context_padding", &o.context_padding,
             "Box context on each side, fraction of the box (use the same "
             "in posereg cache)");
  flags->Add("box_shift", &o.box_shift,
             "Training crops: random box centre shift, fraction of its size");
  flags->Add("box_scale", &o.box_scale,
             "Training crops: box size times exp(U(-s, s))");
  flags->Add("flip", &o.flip_probability, "Probability of a horizontal flip");
  flags->Add("render_threads", &o.render_threads,
             "Threads rendering the next batch while the network trains "
             "(network threads: --threads)");
  flags->Add("epochs", &o.epochs, "Epochs");
  flags->Add("images_per_epoch", &o.images_per_epoch,
             "Fresh renders per epoch (a multiple of batch_size)");
  flags->Add("val_images", &o.val_images,
             "Held-out renders (balanced over the 12 categories)");
  flags->Add("batch_size", &o.batch_size, "Mini-batch size");
  flags->Add("optimizer", &o.optimizer, "adam or sgd (with momentum)");
  flags->Add("learning_rate", &o.learning_rate, "Base learning rate");
  flags->Add("schedule", &o.schedule,
             "Rate per epoch: constant | inverse | step:<n>:<gamma>");
  flags->Add("dropout", &o.dropout,
             "Ratio of every dropout layer (negative: the architecture's)");
  flags->Add("warmup_steps", &o.warmup_steps,
             "Linear ramp of the rate over the first steps");
  flags->Add("momentum", &o.momentum, "SGD momentum");
  flags->Add("weight_decay", &o.weight_decay, "L2 weight decay on weights");
  flags->Add("checkpoint", &o.checkpoint,
             "Checkpoint file (default: <out>.ckpt.h5); an existing one is "
             "resumed");
  flags->Add("log_csv", &o.log_csv, "Per-epoch log (default: <out>.log.csv)");
  flags->Add("steps_csv", &o.steps_csv,
             "Per-log_every-steps log (default: <out>.steps.csv)");
  flags->Add("curves", &o.curves_png,
             "Training curves PNG (default: <out>.curves.png)");
  flags->Add("plot_only", &plot_only,
             "Only redraw the curves PNG from the logs of --out (e.g. of a "
             "run in progress) and exit");
  flags->Add("checkpoint_every", &o.checkpoint_every,
             "Steps between checkpoints (also at every epoch end)");
  flags->Add("log_every", &o.log_every, "Steps per row of the steps log");
  flags->Add("max_steps", &o.max_steps,
             "Stop after this many steps in this run, with a checkpoint to "
             "resume from (0: no limit)");
  flags->SetsField("arch", "architecture");
  flags->SetsField("occlusion", "occlusion_probability");
  flags->SetsField("truncation", "truncation_probability");
  flags->SetsField("flip", "flip_probability");
  flags->SetsField("backgrounds", "backgrounds_dir");
  flags->SetsField("curves", "curves_png");
}

std::string PretrainCommandOptions::Check(
    train::PretrainOptions* resolved) const {
  train::PretrainOptions o = pretrain;
  if (o.architecture.empty()) {
    o.architecture = "data/arch/vggm_small.json";
    if (!util::FileExists(o.architecture))
      o.architecture = std::string(POSEREG_SOURCE_DIR) + "/" + o.architecture;
  }
  if (!util::FileExists(o.architecture))
    return "--arch: file '" + o.architecture + "' not found";
  o.show_progress = !Common().quiet;
  o.ResolvePaths();
  const std::string error = FlagsExplain(*this, o.Check());
  if (error.empty() && resolved != nullptr) *resolved = o;
  return error;
}

int RunPretrain(int argc, char** argv) {
  PretrainCommandOptions cmd;
  train::PretrainOptions o;
  if (const int status =
          ParseAndCheckCommandOptions("pretrain", argc, argv, &cmd, &o))
    return status;
  if (Common().threads < 0)
    return Fail("pretrain: --threads must be >= 0, got " +
                std::to_string(Common().threads));
  if (Common().threads > 0) omp_set_num_threads(Common().threads);
  std::string error;
  if (cmd.plot_only) {
    std::vector<train::PretrainEpochStats> epochs;
    std::vector<train::PretrainStepLog> steps;
    if (!train::ReadPretrainLogs(o.log_csv, o.steps_csv, &epochs, &steps,
                                 &error) ||
        !train::WritePretrainCurves(o.curves_png, epochs, steps, o, &error))
      return Fail("pretrain: " + error);
    std::printf("curves of %zu epochs written to %s\n", epochs.size(),
                o.curves_png.c_str());
    return 0;
  }

  train::PretrainResult result;
  bool ok;
  {
    // First Ctrl-C / SIGTERM: finish the step, write a checkpoint, exit.
    const StopPolling stop;
    o.stop_requested = stop.flag();
    ok = train::Pretrain(o, &result, &error);
  }
  if (!ok) return Fail("pretrain: " + error);
  if (!result.finished) {
    std::fprintf(stderr,
                 "pretrain: stopped at step %lld/%lld; checkpoint %s (run the "
                 "same command again to resume)\n",
                 static_cast<long long>(result.steps),
                 static_cast<long long>(result.total_steps),
                 o.checkpoint.c_str());
    return StopRequested() ? 130 : 0;
  }
  std::printf(
      "| epoch | train loss | train acc | held-out loss | held-out %s "
      "acc | held-out category acc | img/s |\n",
      train::PretrainTargetName(o.target));
  std::printf("|---:|---:|---:|---:|---:|---:|---:|\n");
  for (const auto& e : result.epochs) {
    std::printf("| %d | %.4f | %.4f | %.4f | %.4f | %.4f | %.1f |\n", e.epoch,
                e.train_loss, e.train_accuracy, e.val_loss, e.val_accuracy,
                e.val_category_accuracy, e.images_per_second);
  }
  std::printf(
      "model written to %s (%d outputs; %s at chance %.4f); %straining "
      "time %.1f min; logs %s, %s\n",
      o.out.c_str(), result.num_classes, train::PretrainAccuracyName(o).c_str(),
      train::PretrainChanceAccuracy(o), result.resumed ? "total " : "",
      result.total_seconds / 60, o.log_csv.c_str(), o.steps_csv.c_str());
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    15, "pretrain",
    "Train the feature network from scratch as a classifier of rendered CAD "
    "instances and viewpoints",
    "posereg pretrain --out=MODEL.h5 [--arch=data/arch/vggm_small.json]\n"
    "                 [--target=viewpoint|instance_view|instance|category] "
    "[--epochs=20]\n"
    "                 [--images_per_epoch=12800] [--batch_size=64]\n"
    "                 [--learning_rate=0.001] [--schedule=step:8:0.3]\n\n"
    "Renders fresh images every epoch (procedural CAD, random viewpoints,\n"
    "backgrounds, lights, occluders), crops the object box with context,\n"
    "and trains with softmax cross-entropy; held-out accuracy per epoch.\n"
    "Interrupt (Ctrl-C) and rerun to resume (see docs/pretrain.md).",
    RunPretrain);

}  // namespace posereg::apps
