// posereg pretrain: trains the feature network from scratch as a classifier
// of rendered CAD instances (or categories). Logic lives in
// src/train/pretrainer.h.
#include <gflags/gflags.h>
#include <omp.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/train/pretrainer.h"
#include "src/util/atomic_file.h"

DECLARE_int32(threads);
DECLARE_bool(quiet);

DEFINE_string(pretrain_arch, "",
              "Architecture JSON; its last inner_product layer is resized to "
              "the number of classes (default: data/arch/vggm_small.json of "
              "the current directory, else of the source tree)");
DEFINE_string(pretrain_target, "instance_view",
              "Classification target: instance (CAD instance across all "
              "categories, 12 x cad_per_class classes), instance_view (CAD "
              "instance x azimuth bin, 12 x cad_per_class x view_bins) or "
              "category (12)");
DEFINE_int32(pretrain_view_bins, 8,
             "instance_view: azimuth bins (of 360 / n degrees, bin 0 centred "
             "on azimuth 0)");
DEFINE_int32(pretrain_cad_per_class, 8, "Procedural CAD instances per class");
DEFINE_uint64(pretrain_cad_seed, 1001,
              "Seed of the procedural CAD instances (posereg render uses 1)");
DEFINE_int32(pretrain_render_size, 128,
             "Side of the rendered image the object box is cropped from");
DEFINE_int32(pretrain_supersample, 2, "Anti-aliasing samples per pixel side");
DEFINE_double(pretrain_uniform_fraction, 0.5,
              "Share of viewpoints from the uniform sampler (the rest from "
              "the real-like sampler)");
DEFINE_double(pretrain_occlusion, 0.2, "Probability of occluders");
DEFINE_double(pretrain_truncation, 0.1, "Probability of truncation");
DEFINE_string(pretrain_backgrounds, "",
              "Directory of background photos (default: procedural clutter)");
DEFINE_double(pretrain_context_padding, 0.1,
              "Box context on each side, fraction of the box (use the same "
              "in posereg cache)");
DEFINE_double(pretrain_box_shift, 0.05,
              "Training crops: random box centre shift, fraction of its size");
DEFINE_double(pretrain_box_scale, 0.1,
              "Training crops: box size times exp(U(-s, s))");
DEFINE_double(pretrain_flip, 0.5, "Probability of a horizontal flip");
DEFINE_int32(pretrain_render_threads, 1,
             "Threads rendering the next batch while the network trains "
             "(network threads: --threads)");
DEFINE_int32(pretrain_epochs, 10, "Epochs");
DEFINE_int32(pretrain_images_per_epoch, 12800,
             "Fresh renders per epoch (a multiple of batch_size)");
DEFINE_int32(pretrain_val_images, 1920,
             "Held-out renders (balanced over the 12 categories)");
DEFINE_int32(pretrain_batch_size, 64, "Mini-batch size");
DEFINE_string(pretrain_optimizer, "adam", "adam or sgd (with momentum)");
DEFINE_double(pretrain_learning_rate, 1e-3, "Base learning rate");
DEFINE_string(pretrain_schedule, "step:4:0.3",
              "Rate per epoch: constant | inverse | step:<n>:<gamma>");
DEFINE_double(pretrain_dropout, 0,
              "Ratio of every dropout layer (negative: the architecture's)");
DEFINE_int32(pretrain_warmup_steps, 100,
             "Linear ramp of the rate over the first steps");
DEFINE_double(pretrain_momentum, 0.9, "SGD momentum");
DEFINE_double(pretrain_weight_decay, 0, "L2 weight decay on weights");
DEFINE_string(pretrain_checkpoint, "",
              "Checkpoint file (default: <out>.ckpt.h5); an existing one is "
              "resumed");
DEFINE_string(pretrain_log_csv, "", "Per-epoch log (default: <out>.log.csv)");
DEFINE_string(pretrain_steps_csv, "",
              "Per-log_every-steps log (default: <out>.steps.csv)");
DEFINE_string(pretrain_curves, "",
              "Training curves PNG (default: <out>.curves.png)");
DEFINE_bool(pretrain_plot_only, false,
            "Only redraw the curves PNG from the logs of --out (e.g. of a "
            "run in progress) and exit");
DEFINE_int32(pretrain_checkpoint_every, 100,
             "Steps between checkpoints (also at every epoch end)");
DEFINE_int32(pretrain_log_every, 20, "Steps per row of the steps log");
DEFINE_int64(pretrain_max_steps, 0,
             "Stop after this many steps in this run, with a checkpoint to "
             "resume from (0: no limit)");

namespace posereg::apps {
namespace {

// gflags names are global and other commands define --epochs,
// --learning_rate, ...; this command's flags are therefore defined as
// --pretrain_<name> and the plain spellings are rewritten before parsing
// (as posereg render does).
const char* const kPretrainFlagNames[] = {
    "arch",           "target",           "cad_per_class",
    "view_bins",      "cad_seed",         "render_size",
    "supersample",    "uniform_fraction", "occlusion",
    "truncation",     "backgrounds",      "context_padding",
    "box_shift",      "box_scale",        "flip",
    "render_threads", "epochs",           "images_per_epoch",
    "val_images",     "batch_size",       "optimizer",
    "learning_rate",  "schedule",         "warmup_steps",
    "dropout",        "momentum",         "weight_decay",
    "checkpoint",     "curves",           "plot_only",
    "log_csv",        "steps_csv",        "checkpoint_every",
    "log_every",      "max_steps"};

void RewriteFlagAliases(int* argc, char*** argv) {
  static std::vector<std::string> storage;
  static std::vector<char*> pointers;
  storage.assign(*argv, *argv + *argc);
  for (size_t i = 1; i < storage.size(); ++i) {
    std::string& arg = storage[i];
    if (arg == "--") break;
    if (arg.rfind('-', 0) != 0) continue;
    const size_t dashes = arg.rfind("--", 0) == 0 ? 2 : 1;
    const size_t eq = arg.find('=');
    const std::string name = arg.substr(
        dashes, eq == std::string::npos ? std::string::npos : eq - dashes);
    for (const char* known : kPretrainFlagNames) {
      if (name == known) {
        arg = "--pretrain_" + name +
              (eq == std::string::npos ? "" : arg.substr(eq));
        break;
      }
    }
  }
  pointers.clear();
  for (auto& s : storage) pointers.push_back(s.data());
  pointers.push_back(nullptr);
  *argv = pointers.data();
}

std::atomic<bool> g_stop_requested{false};

// First Ctrl-C: finish the step, write a checkpoint, exit; a second one
// kills the process (the default action).
void OnInterrupt(int signal) {
  g_stop_requested = true;
  std::signal(signal, SIG_DFL);
}

int RunPretrain(int argc, char** argv) {
  RewriteFlagAliases(&argc, &argv);
  ParseCommandFlags("pretrain", &argc, &argv);
  if (FLAGS_out.empty())
    return Fail("pretrain: --out is required (model file)");
  if (FLAGS_threads < 0)
    return Fail("pretrain: --threads must be >= 0, got " +
                std::to_string(FLAGS_threads));
  if (FLAGS_threads > 0) omp_set_num_threads(FLAGS_threads);

  train::PretrainOptions o;
  o.architecture = FLAGS_pretrain_arch;
  if (o.architecture.empty()) {
    o.architecture = "data/arch/vggm_small.json";
    if (!util::FileExists(o.architecture))
      o.architecture = std::string(POSEREG_SOURCE_DIR) + "/" + o.architecture;
  }
  if (!util::FileExists(o.architecture))
    return Fail("pretrain: --arch: file '" + o.architecture + "' not found");
  if (!train::ParsePretrainTarget(FLAGS_pretrain_target, &o.target))
    return Fail("pretrain: --target: unknown value '" + FLAGS_pretrain_target +
                "' (instance, instance_view, category)");
  o.out = FLAGS_out;
  o.checkpoint = FLAGS_pretrain_checkpoint;
  o.log_csv = FLAGS_pretrain_log_csv;
  o.steps_csv = FLAGS_pretrain_steps_csv;
  o.curves_png = FLAGS_pretrain_curves;
  o.cad_per_class = FLAGS_pretrain_cad_per_class;
  o.view_bins = FLAGS_pretrain_view_bins;
  o.cad_seed = FLAGS_pretrain_cad_seed;
  o.render_size = FLAGS_pretrain_render_size;
  o.supersample = FLAGS_pretrain_supersample;
  o.uniform_fraction = FLAGS_pretrain_uniform_fraction;
  o.occlusion_probability = FLAGS_pretrain_occlusion;
  o.truncation_probability = FLAGS_pretrain_truncation;
  o.backgrounds_dir = FLAGS_pretrain_backgrounds;
  o.context_padding = FLAGS_pretrain_context_padding;
  o.box_shift = FLAGS_pretrain_box_shift;
  o.box_scale = FLAGS_pretrain_box_scale;
  o.flip_probability = FLAGS_pretrain_flip;
  o.render_threads = FLAGS_pretrain_render_threads;
  o.epochs = FLAGS_pretrain_epochs;
  o.images_per_epoch = FLAGS_pretrain_images_per_epoch;
  o.val_images = FLAGS_pretrain_val_images;
  o.batch_size = FLAGS_pretrain_batch_size;
  o.optimizer = FLAGS_pretrain_optimizer;
  o.learning_rate = FLAGS_pretrain_learning_rate;
  o.schedule = FLAGS_pretrain_schedule;
  o.warmup_steps = FLAGS_pretrain_warmup_steps;
  o.dropout = FLAGS_pretrain_dropout;
  o.momentum = FLAGS_pretrain_momentum;
  o.weight_decay = FLAGS_pretrain_weight_decay;
  o.seed = FLAGS_seed;
  o.checkpoint_every = FLAGS_pretrain_checkpoint_every;
  o.log_every = FLAGS_pretrain_log_every;
  o.max_steps = FLAGS_pretrain_max_steps;
  o.show_progress = !FLAGS_quiet;
  o.stop_requested = &g_stop_requested;
  o.ResolvePaths();
  std::string error;
  if (!o.Check(&error)) return Fail("pretrain: --" + error);
  if (FLAGS_pretrain_plot_only) {
    std::vector<train::PretrainEpochStats> epochs;
    std::vector<train::PretrainStepLog> steps;
    if (!train::ReadPretrainLogs(o.log_csv, o.steps_csv, &epochs, &steps,
                                 &error) ||
        !train::WritePretrainCurves(o.curves_png, epochs, steps,
                                    train::PretrainNumClasses(o), o.batch_size,
                                    &error))
      return Fail("pretrain: " + error);
    std::printf("curves of %zu epochs written to %s\n", epochs.size(),
                o.curves_png.c_str());
    return 0;
  }

  std::signal(SIGINT, OnInterrupt);
  std::signal(SIGTERM, OnInterrupt);
  train::PretrainResult result;
  const bool ok = train::Pretrain(o, &result, &error);
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
  if (!ok) return Fail("pretrain: " + error);
  if (!result.finished) {
    std::fprintf(stderr,
                 "pretrain: stopped at step %lld/%lld; checkpoint %s (run the "
                 "same command again to resume)\n",
                 static_cast<long long>(result.steps),
                 static_cast<long long>(result.total_steps),
                 o.checkpoint.c_str());
    return g_stop_requested ? 130 : 0;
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
      "model written to %s (%d classes, chance %.4f); %straining time "
      "%.1f min; logs %s, %s\n",
      o.out.c_str(), result.num_classes, 1.0 / result.num_classes,
      result.resumed ? "total " : "", result.total_seconds / 60,
      o.log_csv.c_str(), o.steps_csv.c_str());
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    15, "pretrain",
    "Train the feature network from scratch as a classifier of rendered CAD "
    "instances",
    "posereg pretrain --out=MODEL.h5 [--arch=data/arch/vggm_small.json]\n"
    "                 [--target=instance_view|instance|category] "
    "[--epochs=10]\n"
    "                 [--images_per_epoch=12800] [--batch_size=64]\n"
    "                 [--learning_rate=0.001] [--schedule=step:4:0.3]\n\n"
    "Renders fresh images every epoch (procedural CAD, random viewpoints,\n"
    "backgrounds, lights, occluders), crops the object box with context,\n"
    "and trains with softmax cross-entropy; held-out accuracy per epoch.\n"
    "Interrupt (Ctrl-C) and rerun to resume (see docs/pretrain.md).\n"
    "Flags below are listed as --pretrain_<name>; --<name> is accepted too.",
    RunPretrain);
POSEREG_SHARED_FLAGS("pretrain", "out", "seed");

}  // namespace posereg::apps
