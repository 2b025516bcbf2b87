// `posereg fit`: one pose head per category, trained on cached features.
//
// Stage 1 minimises the MSE in representation space (warm start), stage 2
// the geodesic loss (HeadLoss: the paper's d_A / d_Q, or the Log residual
// with a robust function). Solvers:
//   ceres_lbfgs  ceres::GradientProblemSolver (L-BFGS, Wolfe line search, or
//                another line-search direction) over all head parameters,
//                cost and gradient from the network's backward pass;
//   ceres_lm     Levenberg-Marquardt on the output layer as a ceres::Problem
//                with one residual block per sample, hidden layers fixed,
//                alternating with L-BFGS passes over all parameters;
//   adam, sgd    mini-batch first-order training with the paper's schedule.
// Every head's output bias starts at its category's robust mean rotation.
#ifndef POSEREG_SRC_TRAIN_HEAD_FITTER_H_
#define POSEREG_SRC_TRAIN_HEAD_FITTER_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "cost_functions/head_objective.h"
#include "network/network.h"
#include "src/eval/metrics.h"
#include "src/features/feature_cache.h"
#include "src/util/option_error.h"

namespace posereg::train {

enum class Solver { kCeresLbfgs, kCeresLm, kAdam, kSgd };
bool ParseSolver(const std::string& name, Solver* solver);
const char* SolverName(Solver solver);
// FitOptions::line_search_direction: lbfgs | bfgs | ncg | steepest; false
// for any other name.
bool ParseLineSearchDirection(const std::string& name,
                              ceres::LineSearchDirectionType* type);
// FitOptions::hidden from "4096,500" (positive sizes) or "none" (no hidden
// layer); false with *error naming the bad item.
bool ParseHiddenSizes(const std::string& text, std::vector<int>* sizes,
                      std::string* error);

struct FitOptions {
  cost_functions::RotationParam representation =
      cost_functions::RotationParam::kAxisAngle;
  Solver solver = Solver::kCeresLbfgs;
  std::vector<int> hidden = {4096, 500};
  bool batch_norm = true;
  // Stage 1 (MSE) is skipped when false; stage 2 when stage2 is false.
  bool stage1 = true;
  bool stage2 = true;
  cost_functions::HeadLoss stage2_loss;  // default: geodesic
  // Start the output bias at the category's robust mean rotation (and scale
  // the output weights by init_output_scale so that the head starts near it).
  bool init_from_mean = true;
  double init_output_scale = 0.1;
  uint64_t seed = 1;

  // First-order solvers.
  int stage1_epochs = 10;
  int stage2_epochs = 10;
  int batch_size = 64;
  double learning_rate = 1e-3;
  std::string schedule = "inverse";  // lr / (1 + epoch), restarted per stage
  double momentum = 0.9;             // SGD
  // A new order of the rows every epoch (from seed and epoch); false: the
  // rows in cache order every epoch, so that another implementation given
  // the same initial head follows the same trajectory batch by batch
  // (tools/compare_with_torch.py's parity check).
  bool shuffle = true;

  // Every solver: the L2 (Tikhonov) term lambda/2 |W|^2 on the head's weight
  // matrices (cost_functions::IsPenalised), added to the objective of both
  // stages: in the Ceres L-BFGS cost and gradient, as a ridge residual block
  // in LM, as weight decay (gradient += lambda w) in Adam and SGD.
  double weight_decay = 0.0;
  // With a validation set and more than one value: each category is fitted
  // once per value (from the same initial head) and keeps the fit with the
  // best validation MedErr; weight_decay is then not used.
  std::vector<double> weight_decay_candidates;

  // Model selection on held-out data. Every validation (at each log row)
  // scores the head by its validation MedErr; the head that is kept is the
  // best-scoring one of the whole fit (the mean-rotation start included),
  // not the last. A stage stops early after `patience` validations in a row
  // without a new best (0: never). Without a validation cache, a fraction
  // of the training objects (split by /source_index, so that the jittered
  // and mirrored rows of one object stay on one side) is held out for it.
  bool select_best = true;
  int patience = 10;
  double holdout_fraction = 0.1;
  // Matrix Fisher heads with validation rows: after the kept iterate is
  // chosen (by MedErr, which the scale of A does not change), its output
  // layer is scaled by the tau > 0 that minimises the validation negative
  // log-likelihood, so that the predicted concentration matches the
  // validation errors (temperature scaling, Guo et al. 2017; the mode, and
  // so every point metric, is unchanged). CalibrateConcentration.
  bool calibrate_concentration = true;

  // Ceres solvers.
  int stage1_iterations = 50;
  int stage2_iterations = 200;
  std::string line_search_direction = "lbfgs";  // lbfgs | bfgs | ncg | steepest
  int lbfgs_rank = 20;
  int chunk_size = 1024;  // samples per forward/backward chunk
  int lm_rounds = 3;      // ceres_lm: rounds of (LM on fc_out, L-BFGS on all)
  int lm_iterations = 10;
  int lm_lbfgs_iterations = 30;
  // L-BFGS runs in segments of this many iterations (its memory restarts at
  // each, in every run), so that a long solve has checkpoint boundaries at
  // which a resumed run continues exactly as an uninterrupted one would.
  int lbfgs_segment_iterations = 100;

  // Book-keeping.
  std::string log_csv;  // per-iteration log (appended per class)
  // Empty: no checkpoints. Otherwise a finished head is kept as
  // <dir>/head_<class>.h5 and an unfinished one as
  // <dir>/head_<class>.progress.h5 (head, BatchNorm buffers, optimiser state,
  // counters), written after every epoch (first-order) or L-BFGS segment / LM
  // solve (Ceres). A rerun with the same settings continues from there and
  // ends with the same head as an uninterrupted run.
  std::string checkpoint_dir;
  // Testing aid: throw FitInterrupted right after writing this many in-class
  // checkpoints (0: never), as if the process had been killed there.
  int interrupt_after_checkpoints = 0;
  int log_every = 1;            // iterations / epochs between log rows
  double max_wall_seconds = 0;  // 0: unlimited (per head)

  // Names the offending field, e.g. {"batch_size", " must be at least 2
  // (BatchNorm), got 1"}.
  util::OptionError Check() const;
  // Every field above, by its name (a new field goes here too: the
  // checkpoints' fingerprint is this JSON, src/util/options_fingerprint.h).
  nlohmann::json ToJson() const;
  // Fields of ToJson() that do not change the fitted heads.
  static const std::vector<std::string>& NonResultFields();
};

// Thrown by FitAllHeads when options.interrupt_after_checkpoints is reached.
class FitInterrupted : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One row of the per-iteration log.
struct IterationRecord {
  std::string class_name;
  std::string solver;
  std::string stage;  // "mse" or the stage-2 loss
  int iteration = 0;  // epoch for first-order solvers
  double wall_seconds = 0;
  double train_cost = 0;
  double val_mederr_deg = -1;  // -1: no validation set
  int64_t gradient_evaluations = 0;
};

struct HeadFitResult {
  std::string class_name;
  int64_t num_train = 0;
  int64_t num_val = 0;
  double wall_seconds = 0;
  double final_train_cost = 0;
  double val_mederr_deg = -1;
  double val_acc_pi6 = -1;
  int64_t gradient_evaluations = 0;
  std::string stop_reason;
  // The kept head: its log row (stage, iteration) and why it was kept.
  std::string selected_stage;
  int selected_iteration = -1;
  std::string selection;    // "best validation MedErr" or "last iterate"
  double weight_decay = 0;  // the kept fit's
  // Matrix Fisher heads: the concentration's scale (1: not calibrated) and
  // the mean validation negative log-likelihood before and after it.
  double concentration_scale = 1;
  double val_nll_before = 0, val_nll_after = 0;
};

// A matrix Fisher head's concentration scale: the tau > 0 minimising the
// mean negative log-likelihood of the n rows' rotations under
// p(R | tau A_i), A_i the head's outputs. The NLL is convex in tau (log c is
// a log-partition function), with derivative
//   mean_i (s_i . d log c / ds (tau s_i) - tr(A_i^T R_i)),
// increasing in tau; its root is found by bisection on log tau within
// [kMinConcentrationScale, kMaxConcentrationScale] (an end, with at_bound,
// when it has no root there). The head is not changed.
inline constexpr double kMinConcentrationScale = 1e-6;
inline constexpr double kMaxConcentrationScale = 1e6;
struct ConcentrationScale {
  double scale = 1;
  double nll_before = 0;  // at tau = 1
  double nll_after = 0;   // at tau = scale
  bool at_bound = false;  // the derivative has no root in the range
};
ConcentrationScale FitConcentrationScale(
    network::Network* head, const float* features,
    const std::vector<Eigen::Matrix3d>& rotations, int chunk_size = 1024);

// A trained set of heads, one per class present in the training cache.
struct HeadSet {
  cost_functions::RotationParam representation;
  std::vector<std::string> class_names;  // all classes of the cache
  std::vector<std::unique_ptr<network::Network>> heads;  // null: no head
  // Bin + delta heads: each class's pose bins (cost_functions/pose_bins.h),
  // the centres its outputs decode against; empty for other heads.
  std::vector<cost_functions::PoseBinCentres> pose_bins;
  // Class c's pose bins, null when it has none (not a bin + delta head).
  const cost_functions::PoseBinCentres* PoseBinsOf(size_t c) const {
    return c < pose_bins.size() && !pose_bins[c].empty() ? &pose_bins[c]
                                                         : nullptr;
  }
  std::string feature_layer;
  std::string feature_model;
  int64_t feature_dim = 0;
  // The settings of the job that made the heads: the ResultFingerprint
  // (src/util/options_fingerprint.h) of its FitOptions (posereg fit) or
  // FinetuneOptions (posereg finetune, with the number of training crops,
  // as its model's source says), as caches keep theirs; null when unknown
  // (files written before it was recorded).
  nlohmann::json options;
};

// A class's rows as contiguous buffers (features, targets). When the
// class's rows are already consecutive in the cache (caches are written
// class by class), data.features points into the cache's own buffer and
// `features` stays empty, so fitting one category does not double the
// memory of the features: the cache must then outlive the ClassData.
struct ClassData {
  std::vector<float> features;  // the copy, when the rows are not consecutive
  cost_functions::HeadData data;
  std::vector<Eigen::Matrix3d> rotations;
  // Bin + delta heads: the category's pose bins (of its training rows; a
  // validation ClassData carries the training's), assigned to the targets
  // (AssignPoseBins). Empty for other heads.
  cost_functions::PoseBinCentres pose_bins;
};
ClassData GatherClass(const features::FeatureCache& cache, int32_t class_id);
// The given rows (cache order kept), in place when they are consecutive.
ClassData GatherRows(const features::FeatureCache& cache,
                     const std::vector<int64_t>& rows);

// A class's rows split into training and held-out rows by source object:
// round(fraction x objects) of the class's distinct /source_index values
// (at least 1, at most all but 1; none below 2 objects), chosen by a hash of
// (seed, source), are held out with all their rows.
struct HoldoutSplit {
  std::vector<int64_t> train_rows, holdout_rows;
};
HoldoutSplit SplitBySource(const features::FeatureCache& cache,
                           int32_t class_id, double fraction, uint64_t seed);

// Head predictions (inference mode) for N feature rows, as rotations; with
// `outputs`, also the raw outputs (N x NumOutputs(param), row-major), e.g.
// a matrix Fisher head's distribution parameters. A bin + delta head needs
// its pose bins (HeadSet::pose_bins).
std::vector<Eigen::Matrix3d> PredictRotations(
    network::Network* head, cost_functions::RotationParam param,
    const float* features, int64_t n, int chunk_size = 1024,
    std::vector<double>* outputs = nullptr,
    const cost_functions::PoseBinCentres* pose_bins = nullptr);

// A bin + delta category's pose bins: K-means (cost_functions::FitPoseBins)
// of its training rows' rotations, seeded by the fit's seed and the class;
// assigned to the training and validation targets (val may be null).
void FitClassPoseBins(cost_functions::RotationParam param, uint64_t seed,
                      ClassData* train, ClassData* val);

// MedErr and Acc@pi/6 (src/eval/metrics.h) of a head (inference mode) on a
// class's rows.
eval::CategoryMetrics EvaluateHead(network::Network* head,
                                   cost_functions::RotationParam param,
                                   const ClassData& data,
                                   int chunk_size = 1024);

// Sets every BatchNorm layer's running statistics to the population
// statistics of the data (layer by layer, earlier layers in inference mode).
void RecomputeBatchNormStatistics(network::Network* head, const float* features,
                                  int64_t n, int chunk_size = 1024);

// Trains one head. `val` may be null. `on_record` receives log rows. With a
// progress_path, the state is checkpointed there after every unit of work
// and, if that file exists with the same fingerprint (the settings that
// change the result), the fit resumes from it.
HeadFitResult FitHead(
    const FitOptions& options, const std::string& class_name,
    const ClassData& train, const ClassData* val, network::Network* head,
    const std::function<void(const IterationRecord&)>& on_record,
    const std::string& progress_path = "", const std::string& fingerprint = "");

// Builds a head with the options' architecture for features of dimension d.
std::unique_ptr<network::Network> MakeHead(const FitOptions& options,
                                           int64_t feature_dim, uint64_t seed);

// The whole `posereg fit`: every class of the training cache, with log CSV,
// per-class checkpoints (resume skips finished classes) and validation.
// heads->options records the options' ResultFingerprint.
std::vector<HeadFitResult> FitAllHeads(const FitOptions& options,
                                       const features::FeatureCache& train,
                                       const features::FeatureCache* val,
                                       HeadSet* heads);

// Heads file (HDF5): /heads/<class>/ holds each head's network,
// /pose_bins/<class> a bin + delta head's centres (K x 9, row-major);
// attributes format = "posereg.heads", version, representation, feature_layer,
// feature_model, feature_dim, and options (HeadSet::options as JSON text,
// when known); /class_names.
void SaveHeads(const std::string& path, const HeadSet& heads);
// The same with the networks given apart (e.g. owned by a PoseModel): the
// description's fields and class names, head_networks[c] for class c (null:
// no head); description.heads is not used.
void SaveHeads(const std::string& path, const HeadSet& description,
               const std::vector<network::Network*>& head_networks);
HeadSet LoadHeads(const std::string& path);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_HEAD_FITTER_H_
