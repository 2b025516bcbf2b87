// `posereg finetune`: end-to-end fine-tuning of the feature network and the
// pose heads (src/train/finetuner.h).
#include <gflags/gflags.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <sstream>
#include <string>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/data/pascal3d_types.h"
#include "src/train/finetuner.h"

DEFINE_int32(finetune_epochs, 3, "Epochs of end-to-end training");
DEFINE_int32(finetune_batch_size, 32,
             "Mini-batch size (each batch is one category)");
DEFINE_string(finetune_optimizer, "sgd", "sgd | adam");
DEFINE_double(finetune_learning_rate, 1e-4, "Base learning rate");
DEFINE_string(finetune_schedule, "inverse",
              "constant | inverse (lr/(1+epoch)) | step:<n>:<gamma>");
DEFINE_double(feature_lr_scale, 1.0,
              "Feature-network learning rate relative to the heads' (0 freezes "
              "the features)");
DEFINE_double(finetune_momentum, 0.9, "sgd: momentum");
DEFINE_double(finetune_weight_decay, 5e-4, "L2 weight decay");
DEFINE_bool(finetune_rescale_heads, true,
            "Before training, rescale the heads' BatchNorm inputs to unit "
            "variance (the same function; a step then moves every head alike)");
DEFINE_bool(
    finetune_flip, true,
    "Mirror each sample with probability 1/2 (label R(-az, el, -theta))");
DEFINE_int32(max_objects, 0, "Use only the first n objects (0: all)");
DEFINE_string(finetune_val_split, "",
              "Validation split of --dataset (e.g. imagenet_val): scored "
              "before training and after every epoch (mean per-category "
              "MedErr)");
DEFINE_bool(finetune_keep_best, true,
            "With --finetune_val_split: write the weights of the epoch with "
            "the best validation MedErr (0: the input), not the last");
DEFINE_int32(max_epochs_this_run, 0,
             "Stop after this many epochs, leaving a checkpoint to resume from "
             "(0: no limit)");
// --split, --filter, --classes and --context_padding come from
// apps/shared_flags.h: the crops must be made the way the training cache
// made them.

namespace posereg::apps {
namespace {

std::atomic<bool> g_stop{false};
extern "C" void HandleFinetuneSignal(int signal) {
  g_stop = true;
  std::signal(signal, SIG_DFL);  // a second Ctrl-C kills at once
}

int RunFinetune(int argc, char** argv) {
  ParseCommandFlags("finetune", &argc, &argv);
  train::FinetuneOptions o;
  o.dataset = FLAGS_dataset;
  o.split = FLAGS_split;
  o.filter = FLAGS_filter;
  o.model = FLAGS_model;
  o.heads = FLAGS_heads;
  o.out_dir = FLAGS_out;
  o.context_padding = ContextPaddingFor(FLAGS_model);
  o.epochs = FLAGS_finetune_epochs;
  o.batch_size = FLAGS_finetune_batch_size;
  o.optimizer = FLAGS_finetune_optimizer;
  o.learning_rate = FLAGS_finetune_learning_rate;
  o.schedule = FLAGS_finetune_schedule;
  o.feature_lr_scale = FLAGS_feature_lr_scale;
  o.momentum = FLAGS_finetune_momentum;
  o.weight_decay = FLAGS_finetune_weight_decay;
  o.rescale_heads = FLAGS_finetune_rescale_heads;
  o.flip = FLAGS_finetune_flip;
  o.seed = FLAGS_seed;
  o.max_objects = FLAGS_max_objects;
  o.max_epochs_this_run = FLAGS_max_epochs_this_run;
  o.val_split = FLAGS_finetune_val_split;
  o.keep_best = FLAGS_finetune_keep_best;
  if (FLAGS_classes != "all" && !FLAGS_classes.empty()) {
    std::stringstream ss(FLAGS_classes);
    std::string name;
    while (std::getline(ss, name, ',')) {
      const int id = data::Pascal3dClassId(name);
      if (id < 0)
        return Fail("finetune: --classes: '" + name +
                    "' is not a PASCAL3D+ category");
      o.class_ids.push_back(id);
    }
  }
  std::string error;
  if (!o.Check(&error)) return Fail("finetune: " + error);
  o.stop_requested = &g_stop;
  std::signal(SIGINT, HandleFinetuneSignal);
  std::signal(SIGTERM, HandleFinetuneSignal);
  train::FinetuneResult result;
  const bool ok = train::Finetune(o, &result, &error);
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
  if (!ok) return Fail(error);
  const bool validated = result.num_val_samples > 0;
  std::printf(
      "| epoch | learning rate | train loss (rad) | val loss (rad) | val "
      "MedErr (deg) | images/s | seconds |\n");
  std::printf("|---:|---:|---:|---:|---:|---:|---:|\n");
  if (validated && !result.resumed) {
    std::printf("| 0 | - | - | %.4f | %.2f | - | - |\n",
                result.initial_val_loss, result.initial_val_mederr_deg);
  }
  for (const auto& e : result.epochs) {
    std::printf("| %d | %.3g | %.4f | %s | %s | %.1f | %.1f |\n", e.epoch,
                e.learning_rate, e.train_loss,
                validated ? std::to_string(e.val_loss).c_str() : "-",
                validated ? std::to_string(e.val_mederr_deg).c_str() : "-",
                e.images_per_second, e.seconds);
  }
  if (!result.finished) {
    std::printf(
        "stopped before the last epoch; rerun the same command to resume from "
        "%s\n",
        (o.out_dir + "/finetune.ckpt.h5").c_str());
    return g_stop ? 130 : 0;
  }
  std::printf(
      "%lld objects (%lld skipped); weighted geodesic loss %.4f -> %.4f rad "
      "(%.2f -> %.2f deg)\n"
      "%s"
      "fine-tuned features: %s\nfine-tuned heads: %s\n",
      static_cast<long long>(result.num_samples),
      static_cast<long long>(result.skipped), result.initial_loss,
      result.final_loss, result.initial_loss * 57.29577951308232,
      result.final_loss * 57.29577951308232,
      validated ? ("kept the weights of epoch " +
                   std::to_string(result.kept_epoch) +
                   " (best validation MedErr)\n")
                      .c_str()
                : "",
      result.model_path.c_str(),
      result.heads_path.c_str());
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    55, "finetune",
    "Fine-tune the feature network and all pose heads end to end (hand-coded "
    "SGD/Adam)",
    "posereg finetune --dataset=DIR --split=imagenet_train --model=MODEL.h5 "
    "--heads=HEADS.h5 --out=DIR",
    RunFinetune);
POSEREG_SHARED_FLAGS("finetune", "dataset", "model", "heads", "out", "seed",
                     "split", "filter", "classes", "context_padding");

}  // namespace posereg::apps
