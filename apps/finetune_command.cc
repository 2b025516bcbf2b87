// `posereg finetune`: end-to-end fine-tuning of the feature network and the
// pose heads (src/train/finetuner.h).
#include "apps/finetune_command.h"

#include <cstdio>
#include <string>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "apps/stop_signal.h"
#include "cost_functions/pose_losses.h"
#include "src/util/csv.h"

namespace posereg::apps {

void FinetuneCommandOptions::AddFlags(FlagTable* flags) {
  train::FinetuneOptions& o = finetune;
  // The crops must be made the way the training cache made them: the same
  // --split, --filter, --classes and --context_padding as posereg cache.
  AddSharedFlag(flags, "dataset", &o.dataset);
  AddSharedFlag(flags, "split", &o.split);
  AddSharedFlag(flags, "filter", &o.filter);
  AddSharedFlag(flags, "classes", &o.class_ids);
  AddContextPaddingFlag(flags, &context_padding);
  AddSharedFlag(flags, "model", &o.model);
  AddSharedFlag(flags, "heads", &o.heads);
  AddSharedFlag(flags, "out", &o.out_dir);
  flags->Add("finetune_epochs", &o.epochs, "Epochs of end-to-end training");
  flags->Add("finetune_batch_size", &o.batch_size,
             "Mini-batch size (each batch is one category)");
  flags->Add("finetune_optimizer", &o.optimizer, "sgd | adam");
  flags->Add("finetune_learning_rate", &o.learning_rate, "Base learning rate");
  flags->Add("finetune_loss", &o.loss,
             "Training loss: geodesic (the paper's) or "
             "log:<robust>[:<scale>] as fit's --loss, e.g. log:cauchy:0.3 "
             "(errors far above the scale weigh less)");
  flags->Add("finetune_schedule", &o.schedule,
             "constant | inverse (lr/(1+epoch)) | step:<n>:<gamma>");
  flags->Add("feature_lr_scale", &o.feature_lr_scale,
             "Feature-network learning rate relative to "
             "--finetune_learning_rate (0 freezes the features)");
  flags->Add("head_lr_scale", &o.head_lr_scale,
             "Heads' learning rate relative to --finetune_learning_rate (0 "
             "freezes the heads: only the features train)");
  flags->Add("finetune_momentum", &o.momentum, "sgd: momentum");
  flags->Add("finetune_weight_decay", &o.weight_decay, "L2 weight decay");
  flags->Add("finetune_refresh_head_statistics", &o.refresh_head_statistics,
             "Recompute the heads' BatchNorm statistics over the fine-tuning "
             "split's crops before training and each validation (false: "
             "keep the fitted heads' statistics, so the trained function is "
             "the one scored)");
  flags->Add("finetune_one_standard_error", &o.one_standard_error,
             "With --finetune_keep_best: an epoch replaces the best so far "
             "only if its validation MedErr is lower by more than one "
             "bootstrap standard error of the paired difference");
  flags->Add("finetune_statistics_max_objects", &o.statistics_max_objects,
             "With --finetune_refresh_head_statistics: training objects per "
             "head whose crops give the heads' BatchNorm statistics, evenly "
             "spaced over the split (0: all)");
  flags->Add("finetune_statistics_split", &o.statistics_split,
             "With --finetune_refresh_head_statistics: the split expression "
             "(objects among --split's) whose crops give the heads' "
             "BatchNorm statistics, e.g. the fit's cache's splits (empty: "
             "all of --split)");
  flags->Add("finetune_rescale_heads", &o.rescale_heads,
             "Before training, rescale the heads' BatchNorm inputs to unit "
             "variance (the same function; a step then moves every head "
             "alike)");
  flags->Add(
      "finetune_flip", &o.flip,
      "Mirror each sample with probability 1/2 (label R(-az, el, -theta))");
  flags->Add("finetune_box_shift", &o.box_shift,
             "Training crops: random box centre shift, fraction of the crop "
             "side, drawn every epoch (0: the cached crops)");
  flags->Add("finetune_box_scale", &o.box_scale,
             "Training crops: box side times exp(U(-s, s)), drawn every "
             "epoch");
  flags->Add("max_objects", &o.max_objects,
             "Use only the first n objects (0: all)");
  flags->Add("finetune_val_split", &o.val_split,
             "Validation split of --dataset (e.g. imagenet_val): scored "
             "before training and after every epoch (mean per-category "
             "MedErr)");
  flags->Add("finetune_keep_best", &o.keep_best,
             "With --finetune_val_split: write the weights of the epoch with "
             "the best validation MedErr (0: the input), not the last");
  flags->Add("max_epochs_this_run", &o.max_epochs_this_run,
             "Stop after this many epochs, leaving a checkpoint to resume "
             "from (0: no limit)");
  AddSharedFlag(flags, "seed", &o.seed);
  flags->SetsField("out", "out_dir");
  // finetune's own flags are the library's fields with a prefix (compare and
  // demo pass fit's and finetune's flags side by side).
  flags->SetsField("classes", "class_ids");
  for (const char* field :
       {"epochs", "batch_size", "optimizer", "learning_rate", "loss",
        "schedule", "momentum", "weight_decay", "rescale_heads", "flip",
        "box_shift", "box_scale", "val_split", "keep_best",
        "statistics_max_objects", "statistics_split", "refresh_head_statistics",
        "one_standard_error"}) {
    flags->SetsField(std::string("finetune_") + field, field);
  }
}

std::string FinetuneCommandOptions::Check(
    train::FinetuneOptions* resolved) const {
  train::FinetuneOptions o = finetune;
  o.context_padding = ContextPaddingFor(context_padding, o.model);
  const std::string error = FlagsExplain(*this, o.Check());
  if (error.empty() && resolved != nullptr) *resolved = o;
  return error;
}

namespace {

int RunFinetune(int argc, char** argv) {
  FinetuneCommandOptions command;
  train::FinetuneOptions o;
  if (const int status =
          ParseAndCheckCommandOptions("finetune", argc, argv, &command, &o))
    return status;
  std::string error;
  train::FinetuneResult result;
  bool ok;
  {
    // Ctrl-C / SIGTERM: finish the batch, checkpoint, exit.
    const StopPolling stop;
    o.stop_requested = stop.flag();
    ok = train::Finetune(o, &result, &error);
  }
  if (!ok) return Fail(error);
  const bool validated = result.num_val_samples > 0;
  // The training loss is --finetune_loss's (radians for the geodesic); the
  // validation loss is the geodesic, or the heads' own loss for heads that
  // have one.
  const bool own_loss =
      cost_functions::HasOwnTrainingLoss(result.representation);
  const std::string reported =
      !own_loss ? "geodesic, rad"
      : cost_functions::IsProbabilistic(result.representation)
          ? "negative log-likelihood, nats"
          : cost_functions::OwnTrainingLossName(result.representation);
  std::printf(
      "| epoch | learning rate | train loss (%s) | val loss (%s) "
      "| val MedErr (deg) | images/s | seconds |\n",
      o.loss == "geodesic" ? reported.c_str() : o.loss.c_str(),
      reported.c_str());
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
    return StopRequested() ? 130 : 0;
  }
  const std::string loss_change =
      own_loss ? util::StrFormat("weighted %s %.4f -> %.4f", reported.c_str(),
                                 result.initial_loss, result.final_loss)
               : util::StrFormat(
                     "weighted geodesic loss %.4f -> %.4f rad (%.2f -> %.2f "
                     "deg)",
                     result.initial_loss, result.final_loss,
                     result.initial_loss * 57.29577951308232,
                     result.final_loss * 57.29577951308232);
  std::printf(
      "%lld objects (%lld skipped); %s\n"
      "%s"
      "fine-tuned features: %s\nfine-tuned heads: %s\n",
      static_cast<long long>(result.num_samples),
      static_cast<long long>(result.skipped), loss_change.c_str(),
      validated
          ? ("kept the weights of epoch " + std::to_string(result.kept_epoch) +
             (o.keep_best ? " (best validation MedErr)\n"
                          : " (the last: --finetune_keep_best=false)\n"))
                .c_str()
          : "",
      result.model_path.c_str(), result.heads_path.c_str());
  return 0;
}

POSEREG_COMMAND(
    55, "finetune",
    "Fine-tune the feature network and all pose heads end to end (hand-coded "
    "SGD/Adam)",
    "posereg finetune --dataset=DIR --split=imagenet_train --model=MODEL.h5 "
    "--heads=HEADS.h5 --out=DIR",
    RunFinetune);

}  // namespace
}  // namespace posereg::apps
