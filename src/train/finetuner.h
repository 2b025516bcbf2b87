// `posereg finetune`: end-to-end training of the feature network and every
// category's pose head by the hand-written backward pass (the paper's second
// training step), starting from a feature model and heads fitted on its
// cached features.
//
// Loss. The paper's geodesic loss (d_A for axis-angle, d_Q for quaternions)
// weighted inversely to the number of samples of each category:
//   L = 1/B sum_i w_{c_i} d(R_i, R(o_i)),   w_c = N / (C N_c),
// N samples, C categories present, N_c samples of category c, so the mean
// weight over the training set is 1 and every category counts equally;
// FinetuneOptions::loss may replace d by a robust function of the angle.
//
// BatchNorm in the heads runs in inference mode on population statistics
// ("frozen BN"), recomputed from the training crops' features at the start of
// every epoch and after the last: the heads were fitted with full-batch
// statistics, and the statistics of a small batch would change their outputs
// far more than one epoch changes the features. Before the first epoch the
// heads' BatchNorm inputs are rescaled to unit variance (an exact
// reparametrisation, src/train/batch_norm_rescale.h): with frozen statistics
// a step's effect on a head grows as 1/var, and weight-decayed heads have a
// tiny var.
//
// Batches. Each mini-batch holds samples of ONE category, so a step updates
// the features and one head (each head has its own optimiser state). Per
// epoch, every category's samples are shuffled and cut into batches, and the
// batches of all categories are shuffled together; the order depends only on
// (seed, epoch). Flip augmentation: each sample of an epoch is the mirrored
// crop with probability 1/2, labelled R(-az, el, -theta).
//
// Crops are made once, as `posereg cache --augment=flip` makes them
// (src/features/object_sampler.h), and kept in memory as 8-bit images
// (2 x S x S x 3 bytes per object); normalisation happens per batch.
//
// After the last epoch the heads' BatchNorm statistics are recomputed on the
// training crops' features at the final weights ("precise BN", as `fit`
// does). Outputs, in the output directory: model.h5 (the feature network,
// with the input model's preprocessing: usable by `posereg cache`) and
// heads.h5 (usable by `posereg eval --heads` on a cache made with model.h5).
// A checkpoint after every epoch (weights, optimiser state, epoch) lets a
// rerun of the same command resume; the result equals an uninterrupted run.
#ifndef POSEREG_SRC_TRAIN_FINETUNER_H_
#define POSEREG_SRC_TRAIN_FINETUNER_H_

#include <atomic>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cost_functions/head_objective.h"
#include "cost_functions/pose_losses.h"
#include "network/pose_model.h"
#include "src/util/option_error.h"

namespace posereg::train {

struct FinetuneOptions {
  std::string dataset;
  std::string split;                 // split expression; empty: the filter's
  std::string filter = "viewpoint";  // viewpoint | paper | vk
  std::vector<int> class_ids;        // empty: the classes of the heads
  std::string model;                 // feature model (network/model_file.h)
  std::string heads;                 // heads file (posereg fit)
  std::string out_dir;
  double context_padding = 0;  // as the training cache's crops

  int epochs = 3;
  int batch_size = 32;
  std::string optimizer = "sgd";  // sgd | adam
  double learning_rate = 1e-4;
  // The training loss, as fit's --loss (cost_functions::HeadLoss::Parse):
  // "geodesic" (the paper's, weighted as above) or "log:<robust>[:<scale>]",
  // e.g. "log:cauchy:0.3", which weighs errors well above the scale (e.g.
  // the front/back confusions of symmetric objects) less than the geodesic
  // does. The reported losses (initial, final, validation) are geodesic.
  std::string loss = "geodesic";
  // LearningRateSchedule over epochs; the paper's 1/(1 + epoch) by default.
  std::string schedule = "inverse";
  // Feature-network learning rate = learning_rate * feature_lr_scale;
  // 0 freezes the features (then only the heads train).
  double feature_lr_scale = 1.0;
  // Heads' learning rate = learning_rate * head_lr_scale; 0 freezes the
  // heads (then only the features train, towards the fitted heads).
  double head_lr_scale = 1.0;
  double momentum = 0.9;
  double weight_decay = 5e-4;
  // Before the first epoch, rescale each head's BatchNorm inputs to unit
  // variance (src/train/batch_norm_rescale.h: the heads compute the same
  // function, and a step moves every head by a comparable amount).
  bool rescale_heads = true;
  // true: the heads' BatchNorm population statistics are recomputed over
  // the fine-tuning split's crops at the current features before training,
  // before each validation and at the end. That changes the function by
  // itself: on the demo (SVD heads, validation MedErr 10.39 deg) an epoch
  // at a learning rate of 1e-12 scored 10.92, the statistics coming from
  // another mix of images (the fine-tuning set's) than the fit's cache.
  // false: they stay those the heads were fitted with (rescaled with their
  // weights), so BatchNorm is a fixed affine map and every epoch scores the
  // function its steps trained (at a rate of 0 the input comes out); but
  // they go stale as the features move: at Adam 3e-5 the same demo scored
  // 11.89 after one epoch against 10.99 refreshed. Default: refreshed.
  bool refresh_head_statistics = true;
  // With a validation split and keep_best: an epoch replaces the best so
  // far only if its validation MedErr is lower by more than one standard
  // error of the paired difference (eval::PairedMedianErrorImprovement over
  // the same validation objects), the one-standard-error rule: on 40-80
  // validation objects per category a MedErr moves by a few tenths of a
  // degree with the sample alone, and an epoch picked on that noise made
  // the tiny demo's test error worse. false: the lowest MedErr wins.
  bool one_standard_error = true;
  // With refresh_head_statistics, the statistics come from at most this many
  // training objects per head, evenly spaced over the split (0: all). Each
  // recomputation is a forward pass over their crops; 1000 objects (2000
  // crops with flips) estimate a channel's mean to ~2% of its deviation.
  int statistics_max_objects = 1000;
  // With refresh_head_statistics: a split expression whose objects (all of
  // them among the training split's) give the heads' statistics; empty: the
  // whole training split. The fit's own cache (e.g.
  // imagenet_train+synthetic_train) reproduces the statistics the heads were
  // fitted with, so that recomputing them at unchanged weights leaves the
  // function as fitted, while the steps still see every training object.
  std::string statistics_split;
  bool flip = true;
  // Box jitter of the training crops, drawn anew every epoch as pretraining
  // jitters its boxes: each crop is re-cut from itself around a centre
  // shifted by U(-box_shift, box_shift) of its side on each axis, with a side
  // scaled by exp(U(-box_scale, box_scale)), warped back to S x S with
  // replicated borders. 0, 0: the crops as cached.
  double box_shift = 0;
  double box_scale = 0;
  uint64_t seed = 1;
  int max_objects = 0;  // 0: all; else the first n objects (quick runs)
  // Stop this invocation after this many epochs (0: no limit), leaving a
  // checkpoint to resume from (tests, time-boxed runs).
  int max_epochs_this_run = 0;
  bool show_progress = true;
  const std::atomic<bool>* stop_requested = nullptr;
  // Validation objects (a split of the same dataset, direct crops): scored
  // before the first epoch and after every one by the mean over categories
  // of their MedErr. With keep_best, the outputs are the weights of the best
  // scoring epoch (0: the input model and heads), not the last.
  std::string val_split;
  bool keep_best = true;

  // Names the offending field, e.g. {"epochs", " must be >= 1, got 0"}.
  util::OptionError Check() const;
  // Every field above but stop_requested, by its name (a new field goes
  // here too: the checkpoint's fingerprint is this JSON,
  // src/util/options_fingerprint.h).
  nlohmann::json ToJson() const;
  // Fields of ToJson() that do not change the fine-tuned weights.
  static const std::vector<std::string>& NonResultFields();
};

struct FinetuneEpoch {
  int epoch = 0;  // 1-based
  double learning_rate = 0;
  double train_loss = 0;  // the weighted training loss (FinetuneOptions::loss)
  double seconds = 0;
  double images_per_second = 0;
  // With a validation split: its weighted loss (radians) and the mean over
  // categories of the MedErr (degrees), inference mode; -1 without one.
  double val_loss = -1;
  double val_mederr_deg = -1;
};

struct FinetuneResult {
  bool finished = false;
  bool resumed = false;
  int64_t num_samples = 0;  // objects with crops
  int64_t skipped = 0;      // objects without a usable crop
  // The heads' parameterisation: the reported losses are geodesic angles
  // (radians) for a regression, the heads' own loss otherwise (the
  // cross-entropy of a classification, the negative log-likelihood of a
  // matrix Fisher head; cost_functions::HasOwnTrainingLoss).
  cost_functions::RotationParam representation =
      cost_functions::RotationParam::kAxisAngle;
  // Mean weighted loss (above) over the training objects' direct crops,
  // inference mode: before the first epoch, and at the end (after the
  // heads' BatchNorm statistics are recomputed).
  double initial_loss = 0;
  double final_loss = 0;
  int64_t num_val_samples = 0;
  double initial_val_loss = -1;  // before the first epoch
  double initial_val_mederr_deg = -1;
  int kept_epoch = -1;  // the epoch whose weights were written (0: input)
  std::vector<FinetuneEpoch> epochs;
  std::string model_path;
  std::string heads_path;
};

// Trains as described above. False with *error (one line naming the file,
// flag or value) on bad input; the outputs are written atomically and only
// when the run finishes.
bool Finetune(const FinetuneOptions& options, FinetuneResult* result,
              std::string* error);

// The weighted loss of one batch and its gradient with respect to the
// model's pose outputs: targets[i], weights[i] for sample i, `loss` a
// per-sample loss of cost_functions::HeadSampleLoss (the paper's geodesic
// distance, or a robust function of the Log residual). Writes grad_poses
// [N, outputs] when not null and returns
//   1/N sum_i weights[i] loss(o_i, R_i).
// (Exposed for the gradient check through the whole network.)
template <typename T>
double WeightedHeadLoss(
    cost_functions::RotationParam param, const cost_functions::HeadLoss& loss,
    const network::TensorT<T>& poses,
    const std::vector<cost_functions::RotationTarget>& targets,
    const std::vector<double>& weights, network::TensorT<T>* grad_poses);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_FINETUNER_H_
