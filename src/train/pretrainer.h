// `posereg pretrain`: trains the feature network from scratch as an image
// classifier on rendered images, the way VGG-M was pretrained on ImageNet
// classification, so that its pool5/fc6/fc7 features can be cached for the
// pose heads.
//
// Pretext task. Every training image is a fresh render of a procedural CAD
// instance (src/render/) at a random viewpoint (a mix of the uniform and
// the real-like sampler), over a random background, with random colours,
// textures and lights and optional occluders and truncation. The label
// (src/train/pretrain_target.h) is the category with its azimuth,
// elevation and theta bins (viewpoint, the default), the CAD instance and
// its azimuth bin (instance_view), the instance alone, or the category: the
// viewpoint bins keep in the features the pose the heads must regress, and
// telling instances apart needs shape detail.
//
// Input. As the feature cache tool does: the object's box (the rendered
// silhouette's box) padded with `context_padding` of its size on each side,
// warped to the network's square input (src/augment/crop.h, kWarp), then
//   input[c] = (pixel[c] - mean[c]) * scale     (BGR, pixels in [0, 255]),
// with mean and scale measured on the held-out renders before training and
// stored in the model file's Preprocessing. Training crops also get a small
// random box shift / scale and a horizontal flip (instances are left-right
// symmetric, so a flip keeps the label).
//
// Determinism. Image i of epoch e depends only on (seed, e, i) (through
// PretrainSeed: every training and held-out image is a distinct draw); dropout
// is reseeded from (seed, step) before every step; the optimiser state is in
// the checkpoint. A run interrupted at any step and resumed ends with
// bit-identical weights to an uninterrupted run (same thread count).
//
// Held-out set. `val_images` renders from their own seed stream, balanced
// over the categories, without flip or box jitter, rendered once per run.
// Instance accuracy and category accuracy (argmax instance's category) are
// reported after every epoch.
#ifndef POSEREG_SRC_TRAIN_PRETRAINER_H_
#define POSEREG_SRC_TRAIN_PRETRAINER_H_

#include <atomic>
#include <cstdint>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "network/model_file.h"
#include "network/network.h"
#include "src/train/pretrain_target.h"
#include "src/util/option_error.h"

namespace posereg::train {

struct PretrainOptions {
  // Architecture JSON; its last layer must be an inner product, whose
  // num_output is replaced by the number of classes of the target.
  std::string architecture;
  std::string out;         // model file (HDF5, written atomically)
  std::string checkpoint;  // empty: <out>.ckpt.h5
  std::string log_csv;     // per-epoch log; empty: <out>.log.csv
  std::string steps_csv;   // per-log_every-steps log; empty: <out>.steps.csv
  std::string curves_png;  // training curves; empty: <out>.curves.png

  // Task and data.
  PretrainTarget target = PretrainTarget::kViewpoint;
  int cad_per_class = 8;
  // kInstanceView and kViewpoint: azimuth bins of 360 / view_bins degrees,
  // bin 0 centred on azimuth 0.
  int view_bins = 24;
  // kViewpoint: elevation and theta bins (pretrain_target.h gives ranges).
  int elevation_bins = 8;
  int theta_bins = 6;
  // The CAD seed of `posereg render` defaults to 1; pretraining uses other
  // instances by default so that its shapes are not the benchmark's.
  uint64_t cad_seed = 1001;
  int render_size = 128;  // rendered image side before the box crop
  int supersample = 2;
  double uniform_fraction = 0.5;  // viewpoints: uniform sampler, else real
  double occlusion_probability = 0.2;
  double truncation_probability = 0.1;
  std::string backgrounds_dir;  // empty: procedural clutter
  double context_padding = 0.1;
  double box_shift = 0.05;  // training: centre shift, fraction of box size
  double box_scale = 0.1;   // training: box size times exp(U(-s, s))
  double flip_probability = 0.5;
  // Threads of the render worker, which renders the next batch while the
  // network (on OpenMP's threads) trains on the current one.
  int render_threads = 1;

  // Schedule.
  int epochs = 20;
  int images_per_epoch = 12800;
  int val_images = 1920;
  int batch_size = 64;
  std::string optimizer = "adam";  // adam | sgd
  double learning_rate = 1e-3;
  // LearningRateSchedule text over epochs: constant | inverse | step:n:g.
  std::string schedule = "step:8:0.3";
  // Dropout ratio of every dropout layer; < 0 keeps the architecture's.
  // (Every image is a fresh render, so the data never repeat and the
  // regularisation dropout gives on ImageNet is less needed.)
  double dropout = 0;
  int warmup_steps = 100;   // linear ramp of the rate over the first steps
  double momentum = 0.9;    // sgd
  double weight_decay = 0;  // L2, on weights, not biases
  uint64_t seed = 1;

  // Book-keeping.
  int checkpoint_every = 100;  // steps; a checkpoint also ends every epoch
  int log_every = 20;          // steps per row of steps_csv
  // Stop this invocation after this many steps (0: no limit), leaving a
  // checkpoint to resume from (tests, time-boxed runs).
  int64_t max_steps = 0;
  bool show_progress = true;
  // Set (e.g. by a SIGINT handler) to stop at the next step boundary with a
  // checkpoint written.
  const std::atomic<bool>* stop_requested = nullptr;

  // Fills the defaulted paths from `out`.
  void ResolvePaths();
  // Names the offending field and its value, e.g. {"epochs", " must be >= 1,
  // got 0"}.
  util::OptionError Check() const;
  // Every field but stop_requested, by its name (a new field goes here too:
  // the checkpoint's fingerprint is this JSON, src/util/options_fingerprint.h).
  nlohmann::json ToJson() const;
  // Fields of ToJson() that do not change the trained weights.
  static const std::vector<std::string>& NonResultFields();
};

struct PretrainEpochStats {
  int epoch = 0;             // 1-based
  int64_t steps = 0;         // global steps at the end of the epoch
  double learning_rate = 0;  // at the epoch's last step
  double train_loss = 0;
  double train_accuracy = 0;
  double val_loss = 0;
  double val_accuracy = 0;           // PretrainBatchScore::correct
  double val_category_accuracy = 0;  // PretrainBatchScore::category_correct
  double seconds = 0;                // wall time of the epoch (this run)
  double images_per_second = 0;      // training images per wall second
  double render_fraction = 0;        // share of the epoch spent rendering
};

struct PretrainStepLog {
  int64_t step = 0;  // global, at the end of the window
  int epoch = 0;     // 1-based
  double learning_rate = 0;
  double loss = 0;      // mean over the window's steps
  double accuracy = 0;  // mean over the window's images
  double images_per_second = 0;
};

struct PretrainResult {
  bool finished = false;  // all epochs done and the model written
  bool resumed = false;   // started from a checkpoint
  int num_classes = 0;
  int64_t steps = 0;  // global steps done
  int64_t total_steps = 0;
  double seconds = 0;                      // wall time of this invocation
  double total_seconds = 0;                // summed over resumed runs
  std::vector<PretrainEpochStats> epochs;  // every finished epoch
  std::vector<PretrainStepLog> step_log;
  std::vector<double> mean;  // preprocessing
  double scale = 1;
};

struct PretrainEvaluation {
  int images = 0;
  double loss = 0;
  double accuracy = 0;           // PretrainBatchScore::correct, per image
  double category_accuracy = 0;  // ::category_correct, per image
};

// Runs (or resumes from options.checkpoint) the training. Returns false with
// one line in *error on bad options, an unreadable architecture, or a
// checkpoint written with other settings. When it stops early (max_steps,
// stop_requested) it returns true with result->finished false.
bool Pretrain(const PretrainOptions& options, PretrainResult* result,
              std::string* error);

// The architecture the pretrainer trains for `options` (the file's spec
// with the classifier sized to the target). False with *error.
bool PretrainArchitecture(const PretrainOptions& options,
                          network::ArchitectureSpec* spec, std::string* error);

// The seed of one random draw from a list of integers, e.g. (seed, stream,
// epoch, index) for training image `index` of `epoch`: distinct lists give
// distinct seeds (up to 64-bit hash collisions).
uint64_t PretrainSeed(std::initializer_list<uint64_t> values);

// Classifies `num_images` held-out renders drawn from `seed` (balanced over
// the categories, rendered and cropped with the options' data settings, as
// the held-out set of a run with that seed) with `net`, a classifier whose
// input is prepared per `preprocessing` (e.g. a model file written by
// Pretrain and its metadata). False with *error when the network or the
// preprocessing does not fit the options.
bool EvaluatePretrainedNetwork(const PretrainOptions& options,
                               const network::Preprocessing& preprocessing,
                               int num_images, uint64_t seed,
                               network::Network* net,
                               PretrainEvaluation* result, std::string* error);

// Training curves: loss (train window means, held-out per epoch) and
// accuracy (train, held-out, held-out category, chance) against training
// images seen. 8-bit BGR.
cv::Mat DrawPretrainCurves(const std::vector<PretrainEpochStats>& epochs,
                           const std::vector<PretrainStepLog>& steps,
                           const PretrainOptions& options);
bool WritePretrainCurves(const std::string& path,
                         const std::vector<PretrainEpochStats>& epochs,
                         const std::vector<PretrainStepLog>& steps,
                         const PretrainOptions& options, std::string* error);
// Reads the two CSV logs a run writes (log_csv, steps_csv); false with
// *error naming the file and line.
bool ReadPretrainLogs(const std::string& log_csv, const std::string& steps_csv,
                      std::vector<PretrainEpochStats>* epochs,
                      std::vector<PretrainStepLog>* steps, std::string* error);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_PRETRAINER_H_
