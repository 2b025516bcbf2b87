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
  std::string out;
  uint64_t seed = 1;
  std::string arch;
  std::string target = "viewpoint";
  int view_bins = 24;
  int elevation_bins = 8;
  int theta_bins = 6;
  int cad_per_class = 8;
  uint64_t cad_seed = 1001;
  int render_size = 128;
  int supersample = 2;
  double uniform_fraction = 0.5;
  double occlusion = 0.2;
  double truncation = 0.1;
  std::string backgrounds;
  double context_padding = 0.1;
  double box_shift = 0.05;
  double box_scale = 0.1;
  double flip = 0.5;
  int render_threads = 1;
  int epochs = 20;
  int images_per_epoch = 12800;
  int val_images = 1920;
  int batch_size = 64;
  std::string optimizer = "adam";
  double learning_rate = 1e-3;
  std::string schedule = "step:8:0.3";
  double dropout = 0;
  int warmup_steps = 100;
  double momentum = 0.9;
  double weight_decay = 0;
  std::string checkpoint;
  std::string log_csv;
  std::string steps_csv;
  std::string curves;
  bool plot_only = false;
  int checkpoint_every = 100;
  int log_every = 20;
  int64_t max_steps = 0;

  void AddFlags(FlagTable* flags);
  // The library's options (paths resolved), or false with *error naming the
  // flag.
  bool ToPretrainOptions(train::PretrainOptions* options,
                         std::string* error) const;
  // Empty when the options can run, else ToPretrainOptions' error.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

void PretrainCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "out", &out);
  AddSharedFlag(flags, "seed", &seed);
  flags->Add("arch", &arch,
             "Architecture JSON; its last inner_product layer is resized to "
             "the number of classes (default: data/arch/vggm_small.json of "
             "the current directory, else of the source tree)");
  flags->Add("target", &target,
             "Classification target: instance (CAD instance across all "
             "categories, 12 x cad_per_class classes), instance_view (CAD "
             "instance x azimuth bin, 12 x cad_per_class x view_bins), "
             "category (12) or viewpoint (category, then that category's "
             "azimuth, elevation and theta bins, as Render for CNN)");
  flags->Add("view_bins", &view_bins,
             "instance_view, viewpoint: azimuth bins (of 360 / n degrees, bin "
             "0 centred on azimuth 0)");
  flags->Add("elevation_bins", &elevation_bins,
             "viewpoint: elevation bins over [-30, 90) degrees");
  flags->Add("theta_bins", &theta_bins,
             "viewpoint: in-plane rotation bins over [-30, 30) degrees");
  flags->Add("cad_per_class", &cad_per_class,
             "Procedural CAD instances per class");
  flags->Add("cad_seed", &cad_seed,
             "Seed of the procedural CAD instances (posereg render uses 1)");
  flags->Add("render_size", &render_size,
             "Side of the rendered image the object box is cropped from");
  flags->Add("supersample", &supersample,
             "Anti-aliasing samples per pixel side");
  flags->Add("uniform_fraction", &uniform_fraction,
             "Share of viewpoints from the uniform sampler (the rest from "
             "the real-like sampler)");
  flags->Add("occlusion", &occlusion, "Probability of occluders");
  flags->Add("truncation", &truncation, "Probability of truncation");
  flags->Add("backgrounds", &backgrounds,
             "Directory of background photos (default: procedural clutter)");
  flags->Add("context_padding", &context_padding,
             "Box context on each side, fraction of the box (use the same "
             "in posereg cache)");
  flags->Add("box_shift", &box_shift,
             "Training crops: random box centre shift, fraction of its size");
  flags->Add("box_scale", &box_scale,
             "Training crops: box size times exp(U(-s, s))");
  flags->Add("flip", &flip, "Probability of a horizontal flip");
  flags->Add("render_threads", &render_threads,
             "Threads rendering the next batch while the network trains "
             "(network threads: --threads)");
  flags->Add("epochs", &epochs, "Epochs");
  flags->Add("images_per_epoch", &images_per_epoch,
             "Fresh renders per epoch (a multiple of batch_size)");
  flags->Add("val_images", &val_images,
             "Held-out renders (balanced over the 12 categories)");
  flags->Add("batch_size", &batch_size, "Mini-batch size");
  flags->Add("optimizer", &optimizer, "adam or sgd (with momentum)");
  flags->Add("learning_rate", &learning_rate, "Base learning rate");
  flags->Add("schedule", &schedule,
             "Rate per epoch: constant | inverse | step:<n>:<gamma>");
  flags->Add("dropout", &dropout,
             "Ratio of every dropout layer (negative: the architecture's)");
  flags->Add("warmup_steps", &warmup_steps,
             "Linear ramp of the rate over the first steps");
  flags->Add("momentum", &momentum, "SGD momentum");
  flags->Add("weight_decay", &weight_decay, "L2 weight decay on weights");
  flags->Add("checkpoint", &checkpoint,
             "Checkpoint file (default: <out>.ckpt.h5); an existing one is "
             "resumed");
  flags->Add("log_csv", &log_csv, "Per-epoch log (default: <out>.log.csv)");
  flags->Add("steps_csv", &steps_csv,
             "Per-log_every-steps log (default: <out>.steps.csv)");
  flags->Add("curves", &curves,
             "Training curves PNG (default: <out>.curves.png)");
  flags->Add("plot_only", &plot_only,
             "Only redraw the curves PNG from the logs of --out (e.g. of a "
             "run in progress) and exit");
  flags->Add("checkpoint_every", &checkpoint_every,
             "Steps between checkpoints (also at every epoch end)");
  flags->Add("log_every", &log_every, "Steps per row of the steps log");
  flags->Add("max_steps", &max_steps,
             "Stop after this many steps in this run, with a checkpoint to "
             "resume from (0: no limit)");
  flags->SetsField("arch", "architecture");
  flags->SetsField("occlusion", "occlusion_probability");
  flags->SetsField("truncation", "truncation_probability");
  flags->SetsField("flip", "flip_probability");
  flags->SetsField("backgrounds", "backgrounds_dir");
  flags->SetsField("curves", "curves_png");
}

bool PretrainCommandOptions::ToPretrainOptions(train::PretrainOptions* options,
                                               std::string* error) const {
  train::PretrainOptions& o = *options;
  o = train::PretrainOptions();
  o.architecture = arch;
  if (o.architecture.empty()) {
    o.architecture = "data/arch/vggm_small.json";
    if (!util::FileExists(o.architecture))
      o.architecture = std::string(POSEREG_SOURCE_DIR) + "/" + o.architecture;
  }
  if (!util::FileExists(o.architecture)) {
    *error = "--arch: file '" + o.architecture + "' not found";
    return false;
  }
  if (!train::ParsePretrainTarget(target, &o.target)) {
    *error = "--target: unknown value '" + target +
             "' (instance, instance_view, category, viewpoint)";
    return false;
  }
  o.out = out;
  o.checkpoint = checkpoint;
  o.log_csv = log_csv;
  o.steps_csv = steps_csv;
  o.curves_png = curves;
  o.cad_per_class = cad_per_class;
  o.view_bins = view_bins;
  o.elevation_bins = elevation_bins;
  o.theta_bins = theta_bins;
  o.cad_seed = cad_seed;
  o.render_size = render_size;
  o.supersample = supersample;
  o.uniform_fraction = uniform_fraction;
  o.occlusion_probability = occlusion;
  o.truncation_probability = truncation;
  o.backgrounds_dir = backgrounds;
  o.context_padding = context_padding;
  o.box_shift = box_shift;
  o.box_scale = box_scale;
  o.flip_probability = flip;
  o.render_threads = render_threads;
  o.epochs = epochs;
  o.images_per_epoch = images_per_epoch;
  o.val_images = val_images;
  o.batch_size = batch_size;
  o.optimizer = optimizer;
  o.learning_rate = learning_rate;
  o.schedule = schedule;
  o.warmup_steps = warmup_steps;
  o.dropout = dropout;
  o.momentum = momentum;
  o.weight_decay = weight_decay;
  o.seed = seed;
  o.checkpoint_every = checkpoint_every;
  o.log_every = log_every;
  o.max_steps = max_steps;
  o.show_progress = !Common().quiet;
  o.ResolvePaths();
  if (const util::OptionError problem = o.Check(); !problem.ok()) {
    *error = FlagsExplain(*this, problem);
    return false;
  }
  return true;
}

std::string PretrainCommandOptions::Check() const {
  return ConversionError(*this, &PretrainCommandOptions::ToPretrainOptions);
}

int RunPretrain(int argc, char** argv) {
  PretrainCommandOptions cmd;
  if (const int status =
          ParseAndCheckCommandOptions("pretrain", argc, argv, &cmd))
    return status;
  if (Common().threads < 0)
    return Fail("pretrain: --threads must be >= 0, got " +
                std::to_string(Common().threads));
  if (Common().threads > 0) omp_set_num_threads(Common().threads);
  train::PretrainOptions o;
  std::string error;
  cmd.ToPretrainOptions(&o, &error);  // checked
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
