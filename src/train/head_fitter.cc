#include "src/train/head_fitter.h"

#include <ceres/ceres.h>
#include <glog/logging.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>
#include <stdexcept>

#include "cost_functions/pose_bins.h"
#include "cost_functions/rotation_averaging.h"
#include "network/model_file.h"
#include "network/optimizer.h"
#include "src/eval/metrics.h"
#include "src/so3/distance.h"
#include "src/so3/matrix_fisher.h"
#include "src/so3/rotation.h"
#include "src/train/fit_log.h"
#include "src/util/atomic_file.h"
#include "src/util/csv.h"
#include "src/util/options_fingerprint.h"

namespace posereg::train {
namespace {

using cost_functions::HeadData;
using cost_functions::HeadLoss;
using cost_functions::RotationParam;
using cost_functions::RotationTarget;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

network::ParameterT<float>* RequireParameter(network::Network* head,
                                             const std::string& name) {
  network::ParameterT<float>* p = head->parameter(name);
  CHECK(p != nullptr) << "head has no parameter " << name;
  return p;
}

// Multiplies the output layer (weights and bias) by `scale`: linear outputs
// scale with it.
void ScaleOutputLayer(network::Network* head, double scale) {
  for (const char* name : {"fc_out.weight", "fc_out.bias"}) {
    network::ParameterT<float>* p = RequireParameter(head, name);
    for (int64_t k = 0; k < p->value.size(); ++k)
      p->value.data()[k] = static_cast<float>(p->value.data()[k] * scale);
  }
}

// Output bias at the category's robust mean rotation; output weights scaled
// down so that every sample starts near it.
void InitializeFromMeanRotation(const FitOptions& options,
                                const ClassData& train,
                                network::Network* head) {
  // The category's robust mean rotation (not needed by bin + delta heads,
  // which start at their bins' prior instead).
  auto mean_rotation = [&]() -> Eigen::Matrix3d {
    cost_functions::RotationAveragingOptions averaging;
    averaging.loss = cost_functions::RobustLoss::kCauchy;
    averaging.loss_scale = 0.3;
    // A category's rotations can be spread so widely that one refinement
    // stops far from the minimum (rotation_averaging.h): every candidate
    // start is screened, and the lower-cost refinement kept.
    averaging.num_starts = 1 + cost_functions::kMaxInitCandidates;
    const auto mean =
        cost_functions::AverageRotations(train.rotations, {}, averaging);
    return mean.success ? mean.rotation : Eigen::Matrix3d::Identity();
  };
  network::ParameterT<float>* weight = RequireParameter(head, "fc_out.weight");
  network::ParameterT<float>* bias = RequireParameter(head, "fc_out.bias");
  for (int64_t k = 0; k < weight->value.size(); ++k) {
    weight->value.data()[k] *= static_cast<float>(options.init_output_scale);
  }
  if (cost_functions::IsBinDelta(options.representation)) {
    // The scores start at the log prior of the training rows' bins (add-one
    // smoothed), the deltas at 0: the start predicts the likeliest bin's
    // centre, as the regressions start at the mean rotation.
    const int bins = cost_functions::NumPoseBins(options.representation);
    std::vector<double> counts(bins, 1.0);
    for (const cost_functions::RotationTarget& t : train.data.targets) {
      CHECK_GE(t.pose_bin, 0) << "bin + delta targets without their bins";
      counts[t.pose_bin] += 1;
    }
    const double total = static_cast<double>(train.data.targets.size() + bins);
    for (int k = 0; k < cost_functions::NumOutputs(options.representation);
         ++k) {
      bias->value.data()[k] =
          k < bins ? static_cast<float>(std::log(counts[k] / total)) : 0.0f;
    }
  } else if (options.representation == RotationParam::kAxisAngle) {
    // pi tanh(b) = Log(R): b = atanh(Log(R) / pi), kept off tanh's flat tails.
    const Eigen::Vector3d w = so3::Log(mean_rotation());
    for (int k = 0; k < 3; ++k) {
      bias->value.data()[k] = static_cast<float>(
          std::atanh(std::clamp(w(k) / so3::kPi, -0.95, 0.95)));
    }
  } else {
    // Linear outputs: the bias is the mean rotation's own representation.
    double rep[cost_functions::kMaxOutputs];
    cost_functions::RotationToOutput(options.representation, mean_rotation(),
                                     rep);
    for (int k = 0; k < cost_functions::NumOutputs(options.representation);
         ++k) {
      bias->value.data()[k] = static_cast<float>(rep[k]);
    }
  }
}

std::string StageName(bool mse, const HeadLoss& loss) {
  return mse ? "mse" : loss.ToString();
}

HeadLoss MseLoss() {
  HeadLoss l;
  l.kind = HeadLoss::Kind::kMse;
  return l;
}

// Shared state of one FitHead call.
struct FitContext {
  const FitOptions& options;
  const std::string& class_name;
  const ClassData& train;
  const ClassData* val;
  network::Network* head;
  const std::function<void(const IterationRecord&)>& on_record;
  Clock::time_point start = Clock::now();
  int64_t gradient_evaluations = 0;
  double last_cost = 0;
  int iteration = 0;  // Ceres: iterations so far over all solves

  // In-class checkpoints. A fit is a fixed sequence of units of work
  // (first-order epochs; Ceres L-BFGS segments and LM solves); after each,
  // the state is written to progress_path. A resumed run skips the units the
  // interrupted one finished (resume_units of them) after loading its state.
  // ({} initialisers: FitContext is aggregate-initialised from its first
  // six members.)
  std::string progress_path{};  // empty: no checkpoints
  std::string fingerprint{};
  int units_done = 0;
  int resume_units = 0;
  int checkpoints_written = 0;
  double elapsed_before = 0;      // wall time of the interrupted run(s)
  double validation_seconds = 0;  // spent in ValMedErr, excluded from Elapsed
  std::vector<std::vector<float>> saved_buffers{};

  // Best-iterate selection and early stopping (FitOptions::select_best,
  // patience), saved in the in-class checkpoints.
  double best_val = std::numeric_limits<double>::infinity();
  int best_iteration = -1;  // -1: nothing validated yet
  std::string best_stage{};
  double best_cost = 0;
  std::vector<float> best_parameters{};
  int stage_index = -1;  // the stage the counters below belong to
  int validations_since_best = 0;
  bool stage_stopped = false;  // patience ran out in this stage

  // Called when a stage (0: MSE, 1: stage 2) starts; a resumed run that
  // starts inside the stage keeps the counters it loaded.
  void BeginStage(int index) {
    if (index <= stage_index) return;
    stage_index = index;
    validations_since_best = 0;
    stage_stopped = false;
  }
  // A unit of work skipped because its stage stopped early: counted, so
  // that the sequence of units (and resuming) stays fixed.
  void SkipUnit() { ++units_done; }

  bool resuming() const { return resume_units > 0; }
  // Training wall time so far (validation for the log excluded).
  double Elapsed() const {
    return elapsed_before + Seconds(start) - validation_seconds;
  }
  // True (and counted) when the resumed run already did this unit of work.
  bool AlreadyDone() {
    if (units_done >= resume_units) return false;
    ++units_done;
    return true;
  }
  void FinishUnit(network::Optimizer* optimizer);

  // Validation MedErr of the head as it would be saved now: BatchNorm with
  // the population statistics of the training features at the current
  // parameters (as FitHead ends), not the first-order running averages or the
  // Ceres runs' untouched buffers. The training state's buffers are restored
  // afterwards, and the time this takes is not counted as training time.
  double ValMedErr() {
    if (!val || val->data.num_samples == 0) return -1;
    const Clock::time_point begin = Clock::now();
    saved_buffers.resize(head->buffers().size());
    for (size_t i = 0; i < head->buffers().size(); ++i) {
      const auto& b = head->buffers()[i]->value;
      saved_buffers[i].assign(b.data(), b.data() + b.size());
    }
    RecomputeBatchNormStatistics(head, train.data.features,
                                 train.data.num_samples, options.chunk_size);
    const double mederr =
        EvaluateHead(head, options.representation, *val, options.chunk_size)
            .median_error_deg;
    for (size_t i = 0; i < head->buffers().size(); ++i) {
      std::copy(saved_buffers[i].begin(), saved_buffers[i].end(),
                head->buffers()[i]->value.data());
    }
    validation_seconds += Seconds(begin);
    return mederr;
  }
  void Record(const std::string& stage, int iteration, double cost,
              int64_t evaluations) {
    IterationRecord r;
    r.class_name = class_name;
    r.solver = SolverName(options.solver);
    r.stage = stage;
    r.iteration = iteration;
    r.wall_seconds = Elapsed();
    r.train_cost = cost;
    r.val_mederr_deg = ValMedErr();
    r.gradient_evaluations = evaluations;
    last_cost = cost;
    if (r.val_mederr_deg >= 0) Track(r);
    if (on_record) on_record(r);
  }
  // A validated iterate: kept when it is the best so far (ties keep the
  // earlier one); stops the stage after `patience` validations without one.
  void Track(const IterationRecord& r) {
    if (r.val_mederr_deg < best_val) {
      best_val = r.val_mederr_deg;
      best_iteration = r.iteration;
      best_stage = r.stage;
      best_cost = r.train_cost;
      const auto& p = head->flat_parameters();
      best_parameters.assign(p.data(), p.data() + p.size());
      validations_since_best = 0;
    } else if (++validations_since_best >= options.patience &&
               options.patience > 0 && r.stage != "init") {
      stage_stopped = true;
    }
  }
  bool OutOfTime() const {
    return options.max_wall_seconds > 0 && Elapsed() > options.max_wall_seconds;
  }
};

void FitContext::FinishUnit(network::Optimizer* optimizer) {
  ++units_done;
  if (progress_path.empty()) return;
  const std::string tmp = util::TemporaryPathFor(progress_path);
  {
    util::HdfFile file(tmp, util::HdfFile::Mode::kCreate);
    network::SaveNetwork(file, "/head", *head);
    std::string error;
    if (optimizer &&
        !network::SaveOptimizerState(file, "/optimizer", *optimizer, &error)) {
      throw std::runtime_error(error);
    }
    file.SetAttribute("/", "fingerprint", fingerprint);
    file.SetAttribute("/", "units_done", static_cast<int64_t>(units_done));
    file.SetAttribute("/", "iteration", static_cast<int64_t>(iteration));
    file.SetAttribute("/", "gradient_evaluations", gradient_evaluations);
    file.SetAttribute("/", "last_cost", last_cost);
    file.SetAttribute("/", "elapsed_seconds", Elapsed());
    file.SetAttribute("/", "best_val", best_val);
    file.SetAttribute("/", "best_iteration",
                      static_cast<int64_t>(best_iteration));
    file.SetAttribute("/", "best_stage", best_stage);
    file.SetAttribute("/", "best_cost", best_cost);
    file.SetAttribute("/", "stage_index", static_cast<int64_t>(stage_index));
    file.SetAttribute("/", "validations_since_best",
                      static_cast<int64_t>(validations_since_best));
    file.SetAttribute("/", "stage_stopped",
                      static_cast<int64_t>(stage_stopped));
    if (!best_parameters.empty()) {
      file.Write("/best_parameters",
                 {static_cast<int64_t>(best_parameters.size())},
                 best_parameters.data());
    }
  }
  std::string error;
  if (!util::CommitTemporary(tmp, progress_path, &error))
    throw std::runtime_error(error);
  ++checkpoints_written;
  if (options.interrupt_after_checkpoints > 0 &&
      checkpoints_written >= options.interrupt_after_checkpoints) {
    throw FitInterrupted("class " + class_name + ": interrupted after " +
                         std::to_string(checkpoints_written) +
                         " checkpoints (" + progress_path + ")");
  }
}

// Loads an unfinished head's state written by FinishUnit; false (and the
// head untouched) when there is none or it is from other settings.
bool LoadProgress(FitContext& ctx) {
  if (ctx.progress_path.empty() || !util::FileExists(ctx.progress_path))
    return false;
  util::HdfFile file(ctx.progress_path, util::HdfFile::Mode::kRead);
  if (!file.HasAttribute("/", "fingerprint") ||
      file.GetStringAttribute("/", "fingerprint") != ctx.fingerprint) {
    LOG(WARNING) << ctx.progress_path
                 << " is from other settings; training afresh";
    return false;
  }
  std::string error;
  if (!network::LoadNetworkWeights(file, "/head", ctx.head, &error)) {
    throw std::runtime_error(ctx.progress_path + ": " + error);
  }
  ctx.resume_units = static_cast<int>(file.GetIntAttribute("/", "units_done"));
  ctx.iteration = static_cast<int>(file.GetIntAttribute("/", "iteration"));
  ctx.gradient_evaluations = file.GetIntAttribute("/", "gradient_evaluations");
  ctx.last_cost = file.GetDoubleAttribute("/", "last_cost");
  ctx.elapsed_before = file.GetDoubleAttribute("/", "elapsed_seconds");
  ctx.best_val = file.GetDoubleAttribute("/", "best_val");
  ctx.best_iteration =
      static_cast<int>(file.GetIntAttribute("/", "best_iteration"));
  ctx.best_stage = file.GetStringAttribute("/", "best_stage");
  ctx.best_cost = file.GetDoubleAttribute("/", "best_cost");
  ctx.stage_index = static_cast<int>(file.GetIntAttribute("/", "stage_index"));
  ctx.validations_since_best =
      static_cast<int>(file.GetIntAttribute("/", "validations_since_best"));
  ctx.stage_stopped = file.GetIntAttribute("/", "stage_stopped") != 0;
  ctx.best_parameters.clear();
  if (file.Exists("/best_parameters")) {
    ctx.best_parameters = file.ReadFloat("/best_parameters", nullptr);
  }
  LOG(INFO) << ctx.class_name << ": resuming after " << ctx.resume_units
            << " units of work from " << ctx.progress_path;
  return true;
}

[[noreturn]] void Diverged(const FitContext& ctx, const std::string& stage,
                           int iteration, double cost) {
  throw std::runtime_error(
      "class " + ctx.class_name + ": training cost became " +
      std::to_string(cost) + " in stage " + stage + " at iteration " +
      std::to_string(iteration) +
      " (diverged: lower the learning rate or check the features)");
}

// ---------------------------------------------------------------------------
// First-order solvers.

void RunFirstOrder(FitContext& ctx) {
  const FitOptions& o = ctx.options;
  network::Network* head = ctx.head;
  const int64_t n = ctx.train.data.num_samples;
  const int64_t d = ctx.train.data.feature_dim;
  const int m = cost_functions::NumOutputs(o.representation);
  const int batch = static_cast<int>(std::min<int64_t>(o.batch_size, n));
  head->Reserve(batch);
  // The L2 term on the weight matrices only, as the Ceres objectives have
  // it (cost_functions::IsPenalised).
  std::vector<network::ParameterT<float>*> penalised, other;
  for (network::ParameterT<float>* parameter : head->parameters()) {
    (cost_functions::IsPenalised(*parameter) ? penalised : other)
        .push_back(parameter);
  }
  std::vector<network::ParameterGroup> groups = {
      {"head", penalised, 1.0, o.weight_decay, false},
      {"head_unpenalised", other, 1.0, 0.0, false}};
  std::unique_ptr<network::Optimizer> optimizer;
  if (o.solver == Solver::kAdam) {
    optimizer = std::make_unique<network::Adam>(groups, network::AdamOptions());
  } else {
    network::SgdOptions sgd;
    sgd.momentum = o.momentum;
    optimizer = std::make_unique<network::Sgd>(groups, sgd);
  }
  network::LearningRateSchedule schedule;
  std::string error;
  CHECK(network::LearningRateSchedule::Parse(o.schedule, o.learning_rate,
                                             &schedule, &error))
      << error;
  if (ctx.resuming()) {
    util::HdfFile file(ctx.progress_path, util::HdfFile::Mode::kRead);
    if (!network::LoadOptimizerState(file, "/optimizer", optimizer.get(),
                                     &error)) {
      throw std::runtime_error(error);
    }
  }
  // Buffers allocated once for the whole run.
  network::Tensor batch_features(network::Shape{batch, static_cast<int>(d)});
  network::Tensor grad_output(network::Shape{batch, m});
  std::vector<int64_t> order(n);
  std::iota(order.begin(), order.end(), 0);

  struct Stage {
    bool mse;
    int epochs;
  };
  std::vector<Stage> stages;
  if (o.stage1) stages.push_back({true, o.stage1_epochs});
  if (o.stage2) stages.push_back({false, o.stage2_epochs});
  int global_epoch = 0;
  for (const Stage& stage : stages) {
    const HeadLoss loss = stage.mse ? MseLoss() : o.stage2_loss;
    const std::string name = StageName(stage.mse, o.stage2_loss);
    for (int epoch = 0; epoch < stage.epochs; ++epoch, ++global_epoch) {
      if (ctx.AlreadyDone()) continue;
      ctx.BeginStage(stage.mse ? 0 : 1);
      if (ctx.stage_stopped) {
        ctx.SkipUnit();
        continue;
      }
      head->SetTraining(true);
      // The shuffle depends only on (seed, epoch), not on the epochs before
      // (hence the reset to 0..n-1): a resumed run repeats it.
      std::iota(order.begin(), order.end(), 0);
      if (o.shuffle) {
        std::mt19937_64 rng(o.seed * 1000003ULL + global_epoch);
        std::shuffle(order.begin(), order.end(), rng);
      }
      const double lr = schedule.At(epoch);
      double epoch_loss = 0;
      int64_t seen = 0;
      // Drop the last incomplete batch when it is tiny: BatchNorm needs > 1.
      for (int64_t begin = 0; begin + 1 < n; begin += batch) {
        const int rows = static_cast<int>(std::min<int64_t>(batch, n - begin));
        if (rows < 2) break;
        float* dst = batch_features.data();
        for (int i = 0; i < rows; ++i) {
          std::copy_n(ctx.train.data.features + order[begin + i] * d, d,
                      dst + i * d);
        }
        const network::Tensor input =
            batch_features.ViewAs(network::Shape{rows, static_cast<int>(d)});
        const network::Tensor& output = head->Forward(input);
        network::Tensor grad = grad_output.ViewAs(network::Shape{rows, m});
        double batch_loss = 0;
        for (int i = 0; i < rows; ++i) {
          double out[cost_functions::kMaxOutputs],
              g[cost_functions::kMaxOutputs];
          for (int j = 0; j < m; ++j) out[j] = output.data()[i * m + j];
          batch_loss += cost_functions::HeadSampleLoss(
              o.representation, loss, out,
              ctx.train.data.targets[order[begin + i]], g);
          for (int j = 0; j < m; ++j)
            grad.data()[i * m + j] = static_cast<float>(g[j] / rows);
        }
        if (!std::isfinite(batch_loss)) Diverged(ctx, name, epoch, batch_loss);
        head->Backward(grad);
        optimizer->Step(lr);
        epoch_loss += batch_loss;
        seen += rows;
        ++ctx.gradient_evaluations;
      }
      if (epoch % o.log_every == 0 || epoch + 1 == stage.epochs) {
        ctx.Record(name, global_epoch, epoch_loss / std::max<int64_t>(seen, 1),
                   ctx.gradient_evaluations);
      }
      ctx.last_cost = epoch_loss / std::max<int64_t>(seen, 1);
      ctx.FinishUnit(optimizer.get());
      if (ctx.OutOfTime()) return;
    }
  }
}

// ---------------------------------------------------------------------------
// Ceres solvers.

class LoggingCallback : public ceres::IterationCallback {
 public:
  LoggingCallback(FitContext* ctx, std::string stage, const double* parameters,
                  std::function<void(const double*)> write_back,
                  const std::function<int64_t()>& evaluations,
                  int iteration_offset)
      : ctx_(ctx),
        stage_(std::move(stage)),
        parameters_(parameters),
        write_back_(std::move(write_back)),
        evaluations_(evaluations),
        offset_(iteration_offset) {}
  ceres::CallbackReturnType operator()(
      const ceres::IterationSummary& summary) override {
    if (!std::isfinite(summary.cost))
      Diverged(*ctx_, stage_, summary.iteration, summary.cost);
    if (summary.iteration % ctx_->options.log_every == 0) {
      write_back_(
          parameters_);  // the accepted iterate, not a line-search trial
      ctx_->Record(stage_, offset_ + summary.iteration, summary.cost,
                   evaluations_());
    }
    return ctx_->OutOfTime() || ctx_->stage_stopped
               ? ceres::SOLVER_TERMINATE_SUCCESSFULLY
               : ceres::SOLVER_CONTINUE;
  }

 private:
  FitContext* ctx_;
  std::string stage_;
  const double* parameters_;
  std::function<void(const double*)> write_back_;
  std::function<int64_t()> evaluations_;
  int offset_;
};

// FitOptions::Check has refused an unknown direction before any fit.
ceres::LineSearchDirectionType DirectionOf(const FitOptions& o) {
  ceres::LineSearchDirectionType type = ceres::LBFGS;
  CHECK(ParseLineSearchDirection(o.line_search_direction, &type))
      << o.line_search_direction;
  return type;
}

// L-BFGS (or another line-search direction) over all head parameters.
void RunGradientProblemSegment(FitContext& ctx, const HeadLoss& loss,
                               const std::string& stage, int max_iterations);

// Runs max_iterations in segments of o.lbfgs_segment_iterations, each one
// unit of work (checkpointed). Every segment runs even after convergence
// (it then stops at once), so that the sequence of units is fixed.
void RunGradientProblem(FitContext& ctx, const HeadLoss& loss,
                        const std::string& stage, int max_iterations) {
  const int segment = std::max(1, ctx.options.lbfgs_segment_iterations);
  for (int done = 0; done < max_iterations; done += segment) {
    if (ctx.AlreadyDone()) continue;
    if (ctx.OutOfTime()) return;
    if (ctx.stage_stopped) {
      ctx.SkipUnit();
      continue;
    }
    RunGradientProblemSegment(ctx, loss, stage,
                              std::min(segment, max_iterations - done));
    ctx.FinishUnit(nullptr);
  }
}

void RunGradientProblemSegment(FitContext& ctx, const HeadLoss& loss,
                               const std::string& stage, int max_iterations) {
  const FitOptions& o = ctx.options;
  network::Network* head = ctx.head;
  cost_functions::HeadObjective objective(head, o.representation,
                                          &ctx.train.data, o.chunk_size);
  const int64_t p = head->num_parameters();
  std::vector<double> x(p);
  const float* values = head->flat_parameters().data();
  for (int64_t k = 0; k < p; ++k) x[k] = values[k];
  auto* function = new cost_functions::HeadFirstOrderFunction(&objective, loss,
                                                              o.weight_decay);
  ceres::GradientProblem problem(function);  // takes ownership
  ceres::GradientProblemSolver::Options options;
  options.line_search_direction_type = DirectionOf(o);
  options.max_lbfgs_rank = o.lbfgs_rank;
  options.max_num_iterations = max_iterations;
  options.update_state_every_iteration = true;
  options.logging_type = ceres::SILENT;
  options.function_tolerance = 1e-10;
  options.gradient_tolerance = 1e-12;
  options.parameter_tolerance = 1e-12;
  const int64_t evaluations_before = ctx.gradient_evaluations;
  auto write_back = [head, p](const double* params) {
    float* v = head->flat_parameters().data();
    for (int64_t k = 0; k < p; ++k) v[k] = static_cast<float>(params[k]);
  };
  LoggingCallback callback(
      &ctx, stage, x.data(), write_back,
      [&] { return evaluations_before + function->evaluations(); },
      ctx.iteration);
  options.callbacks.push_back(&callback);
  ceres::GradientProblemSolver::Summary summary;
  ceres::Solve(options, problem, x.data(), &summary);
  write_back(x.data());
  ctx.gradient_evaluations = evaluations_before + function->evaluations();
  ctx.last_cost = summary.final_cost;
  ctx.iteration +=
      summary.iterations.empty() ? 0 : summary.iterations.back().iteration + 1;
  VLOG(1) << ctx.class_name << " " << stage << ": " << summary.BriefReport();
}

// Levenberg-Marquardt on fc_out with the hidden layers fixed (their
// inference-mode output with population BatchNorm statistics).
void RunOutputLayerLm(FitContext& ctx) {
  if (ctx.AlreadyDone()) return;
  if (ctx.stage_stopped) {
    ctx.SkipUnit();
    return;
  }
  const FitOptions& o = ctx.options;
  network::Network* head = ctx.head;
  const int64_t n = ctx.train.data.num_samples;
  RecomputeBatchNormStatistics(head, ctx.train.data.features, n, o.chunk_size);
  const int out_layer = head->LayerIndex("fc_out");
  const int hidden_layer = out_layer - 1;
  const int hidden_dim =
      static_cast<int>(head->output_shape(hidden_layer).NumElements());
  const int64_t d = ctx.train.data.feature_dim;
  std::vector<float> hidden(n * hidden_dim);
  head->SetTraining(false);
  for (int64_t begin = 0; begin < n; begin += o.chunk_size) {
    const int rows =
        static_cast<int>(std::min<int64_t>(o.chunk_size, n - begin));
    const network::Tensor input =
        network::Tensor::View(ctx.train.data.features + begin * d,
                              network::Shape{rows, static_cast<int>(d)});
    const network::Tensor& h = head->ForwardTo(input, hidden_layer);
    std::copy_n(h.data(), static_cast<int64_t>(rows) * hidden_dim,
                hidden.data() + begin * hidden_dim);
  }
  network::ParameterT<float>* weight = RequireParameter(head, "fc_out.weight");
  network::ParameterT<float>* bias = RequireParameter(head, "fc_out.bias");
  const int outputs = cost_functions::NumOutputs(o.representation);
  std::vector<double> W(weight->value.data(),
                        weight->value.data() + outputs * hidden_dim);
  std::vector<double> b(bias->value.data(), bias->value.data() + outputs);
  double tanh_scale = so3::kPi;
  if (o.representation == RotationParam::kAxisAngle) {
    tanh_scale = head->spec().layers[head->LayerIndex("pose")].scale;
  }
  // The stage-2 loss as a robust function of the squared Log residual; the
  // paper's geodesic loss is the sum of angles: the `angle` function.
  HeadLoss loss = o.stage2_loss;
  if (loss.kind != HeadLoss::Kind::kLogRobust) {
    loss.kind = HeadLoss::Kind::kLogRobust;
    loss.robust = HeadLoss::Robust::kAngle;
    loss.scale = 1e-3;
  }
  std::unique_ptr<ceres::LossFunction> robust(
      cost_functions::MakeCeresLoss(loss.robust, loss.scale));
  ceres::Problem::Options problem_options;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(problem_options);
  for (int64_t i = 0; i < n; ++i) {
    problem.AddResidualBlock(
        new cost_functions::OutputLayerCost(
            o.representation, tanh_scale, hidden.data() + i * hidden_dim,
            hidden_dim, &ctx.train.data.targets[i]),
        robust.get(), W.data(), b.data());
  }
  cost_functions::AddOutputLayerRidge(
      &problem, W.data(), static_cast<int>(W.size()), n, o.weight_decay);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_NORMAL_CHOLESKY;
  options.max_num_iterations = o.lm_iterations;
  options.num_threads = omp_get_max_threads();
  options.update_state_every_iteration = true;
  options.logging_type = ceres::SILENT;
  auto write_back = [&](const double*) {
    for (size_t k = 0; k < W.size(); ++k)
      weight->value.data()[k] = static_cast<float>(W[k]);
    for (size_t k = 0; k < b.size(); ++k)
      bias->value.data()[k] = static_cast<float>(b[k]);
  };
  int64_t lm_evaluations = 0;
  const int64_t evaluations_before = ctx.gradient_evaluations;
  // Ceres reports cost = 1/2 sum rho; the log shows the mean rho, as the
  // other solvers do.
  struct MeanCostCallback : public ceres::IterationCallback {
    LoggingCallback* inner;
    int64_t* evaluations;
    int64_t n;
    ceres::CallbackReturnType operator()(
        const ceres::IterationSummary& s) override {
      ++*evaluations;
      ceres::IterationSummary scaled = s;
      scaled.cost = 2 * s.cost / n;
      return (*inner)(scaled);
    }
  };
  LoggingCallback logging(
      &ctx, "lm:" + loss.ToString(), nullptr, write_back,
      [&] { return evaluations_before + lm_evaluations; }, ctx.iteration);
  MeanCostCallback callback;
  callback.inner = &logging;
  callback.evaluations = &lm_evaluations;
  callback.n = n;
  options.callbacks.push_back(&callback);
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  write_back(nullptr);
  ctx.gradient_evaluations = evaluations_before + lm_evaluations;
  ctx.iteration += static_cast<int>(summary.iterations.size());
  ctx.last_cost = 2 * summary.final_cost / n;
  VLOG(1) << ctx.class_name << " lm: " << summary.BriefReport();
  ctx.FinishUnit(nullptr);
}

void RunCeres(FitContext& ctx) {
  const FitOptions& o = ctx.options;
  if (o.stage1) {
    ctx.BeginStage(0);
    RunGradientProblem(ctx, MseLoss(), "mse", o.stage1_iterations);
  }
  if (!o.stage2 || ctx.OutOfTime()) return;
  ctx.BeginStage(1);
  const std::string stage = o.stage2_loss.ToString();
  if (o.solver == Solver::kCeresLbfgs) {
    RunGradientProblem(ctx, o.stage2_loss, stage, o.stage2_iterations);
  } else {
    for (int round = 0; round < o.lm_rounds && !ctx.OutOfTime(); ++round) {
      RunOutputLayerLm(ctx);
      RunGradientProblem(ctx, o.stage2_loss, stage, o.lm_lbfgs_iterations);
    }
    // End on the output layer fitted to the inference-mode hidden features.
    RunOutputLayerLm(ctx);
  }
}

}  // namespace

bool ParseSolver(const std::string& name, Solver* solver) {
  if (name == "ceres_lbfgs")
    *solver = Solver::kCeresLbfgs;
  else if (name == "ceres_lm")
    *solver = Solver::kCeresLm;
  else if (name == "adam")
    *solver = Solver::kAdam;
  else if (name == "sgd")
    *solver = Solver::kSgd;
  else
    return false;
  return true;
}

const char* SolverName(Solver solver) {
  switch (solver) {
    case Solver::kCeresLbfgs:
      return "ceres_lbfgs";
    case Solver::kCeresLm:
      return "ceres_lm";
    case Solver::kAdam:
      return "adam";
    case Solver::kSgd:
      return "sgd";
  }
  return "?";
}

eval::CategoryMetrics EvaluateHead(network::Network* head, RotationParam param,
                                   const ClassData& data, int chunk_size) {
  const std::vector<Eigen::Matrix3d> predicted =
      PredictRotations(head, param, data.data.features, data.data.num_samples,
                       chunk_size, nullptr, &data.pose_bins);
  std::vector<double> errors(predicted.size());
  for (size_t i = 0; i < predicted.size(); ++i) {
    errors[i] = eval::GeodesicErrorDegrees(predicted[i], data.rotations[i]);
  }
  return eval::ComputeCategoryMetrics(errors);
}

bool ParseLineSearchDirection(const std::string& name,
                              ceres::LineSearchDirectionType* type) {
  static const std::pair<const char*, ceres::LineSearchDirectionType>
      kDirections[] = {{"lbfgs", ceres::LBFGS},
                       {"bfgs", ceres::BFGS},
                       {"ncg", ceres::NONLINEAR_CONJUGATE_GRADIENT},
                       {"steepest", ceres::STEEPEST_DESCENT}};
  for (const auto& [known, value] : kDirections) {
    if (name == known) {
      *type = value;
      return true;
    }
  }
  return false;
}

bool ParseHiddenSizes(const std::string& text, std::vector<int>* sizes,
                      std::string* error) {
  sizes->clear();
  if (text == "none") return true;
  std::stringstream list(text);
  std::string item;
  while (std::getline(list, item, ',')) {
    char* end = nullptr;
    const long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || v <= 0 || v > (1 << 30)) {
      *error = "'" + item + "' is not a positive integer";
      return false;
    }
    sizes->push_back(static_cast<int>(v));
  }
  return true;
}

util::OptionError FitOptions::Check() const {
  using Error = util::OptionError;
  if (hidden.empty() && solver == Solver::kCeresLm)
    return Error{"hidden", ": solver ceres_lm needs at least one hidden layer"};
  for (int h : hidden) {
    if (h <= 0)
      return Error{"hidden",
                   ": sizes must be positive, got " + std::to_string(h)};
  }
  if (!stage1 && !stage2)
    return Error{"", "both stages are disabled: nothing to train"};
  if (cost_functions::HasOwnTrainingLoss(representation)) {
    // A classification head's every loss is its cross-entropy, a matrix
    // Fisher head's its negative log-likelihood, a bin + delta head's a
    // cross-entropy plus the delta's angle: none is the angle of one Log
    // residual, which Levenberg-Marquardt and the robust log losses need.
    const std::string name = cost_functions::RotationParamName(representation);
    const std::string own_loss =
        std::string("its ") +
        cost_functions::OwnTrainingLossName(representation);
    if (solver == Solver::kCeresLm)
      return Error{"solver", ": ceres_lm needs a Log residual; fit " + name +
                                 " heads with ceres_lbfgs, adam or sgd"};
    if (stage2_loss.kind == HeadLoss::Kind::kLogRobust)
      return Error{"loss", ": " + stage2_loss.ToString() +
                               " needs a Log residual; a " + name +
                               " head trains with " + own_loss +
                               " (--loss=geodesic)"};
  }
  if (batch_size < 2)
    return Error{"batch_size", " must be at least 2 (BatchNorm), got " +
                                   std::to_string(batch_size)};
  if (!(learning_rate > 0)) return Error{"learning_rate", " must be positive"};
  if (stage1_epochs < 0 || stage2_epochs < 0 || stage1_iterations < 0 ||
      stage2_iterations < 0) {
    return Error{"", "epochs and iterations must be >= 0"};
  }
  if (chunk_size < 2) return Error{"chunk_size", " must be at least 2"};
  ceres::LineSearchDirectionType direction;
  if (!ParseLineSearchDirection(line_search_direction, &direction)) {
    return Error{"line_search_direction", ": unknown direction '" +
                                              line_search_direction +
                                              "' (lbfgs, bfgs, ncg, steepest)"};
  }
  network::LearningRateSchedule parsed_schedule;
  std::string why;
  if (!network::LearningRateSchedule::Parse(schedule, learning_rate,
                                            &parsed_schedule, &why)) {
    return Error{"schedule", ": " + why};
  }
  if (log_every < 1) return Error{"log_every", " must be >= 1"};
  if (lbfgs_segment_iterations < 1)
    return Error{"lbfgs_segment_iterations", " must be >= 1"};
  if (interrupt_after_checkpoints < 0)
    return Error{"interrupt_after_checkpoints", " must be >= 0"};
  if (!(weight_decay >= 0))
    return Error{"weight_decay",
                 " must be >= 0, got " + std::to_string(weight_decay)};
  for (double wd : weight_decay_candidates) {
    if (!(wd >= 0))
      return Error{"weight_decay_candidates",
                   " must be >= 0, got " + std::to_string(wd)};
  }
  if (patience < 0)
    return Error{"patience", " must be >= 0, got " + std::to_string(patience)};
  if (!(holdout_fraction >= 0 && holdout_fraction < 1))
    return Error{"holdout_fraction",
                 " must be in [0, 1), got " + std::to_string(holdout_fraction)};
  return Error{};
}

nlohmann::json FitOptions::ToJson() const {
  return {
      {"representation", cost_functions::RotationParamName(representation)},
      {"solver", SolverName(solver)},
      {"hidden", hidden},
      {"batch_norm", batch_norm},
      {"stage1", stage1},
      {"stage2", stage2},
      {"stage2_loss", stage2_loss.ToString()},
      {"init_from_mean", init_from_mean},
      {"init_output_scale", init_output_scale},
      {"seed", seed},
      {"stage1_epochs", stage1_epochs},
      {"stage2_epochs", stage2_epochs},
      {"batch_size", batch_size},
      {"learning_rate", learning_rate},
      {"schedule", schedule},
      {"momentum", momentum},
      {"shuffle", shuffle},
      {"weight_decay", weight_decay},
      {"weight_decay_candidates", weight_decay_candidates},
      {"select_best", select_best},
      {"patience", patience},
      {"holdout_fraction", holdout_fraction},
      {"calibrate_concentration", calibrate_concentration},
      {"stage1_iterations", stage1_iterations},
      {"stage2_iterations", stage2_iterations},
      {"line_search_direction", line_search_direction},
      {"lbfgs_rank", lbfgs_rank},
      {"chunk_size", chunk_size},
      {"lm_rounds", lm_rounds},
      {"lm_iterations", lm_iterations},
      {"lm_lbfgs_iterations", lm_lbfgs_iterations},
      {"lbfgs_segment_iterations", lbfgs_segment_iterations},
      {"log_csv", log_csv},
      {"checkpoint_dir", checkpoint_dir},
      {"interrupt_after_checkpoints", interrupt_after_checkpoints},
      {"log_every", log_every},
      {"max_wall_seconds", max_wall_seconds},
  };
}

const std::vector<std::string>& FitOptions::NonResultFields() {
  // Where the log and checkpoints go, a testing aid, and the time budget of
  // one run (a resumed run may be given more time). log_every stays: every
  // log row is a validation, which the kept iterate and patience depend on.
  static const std::vector<std::string> fields = {"log_csv", "checkpoint_dir",
                                                  "interrupt_after_checkpoints",
                                                  "max_wall_seconds"};
  return fields;
}

ClassData GatherClass(const features::FeatureCache& cache, int32_t class_id) {
  return GatherRows(cache, cache.IndicesOfClass(class_id));
}

HoldoutSplit SplitBySource(const features::FeatureCache& cache,
                           int32_t class_id, double fraction, uint64_t seed) {
  const std::vector<int64_t> rows = cache.IndicesOfClass(class_id);
  std::vector<int32_t> sources;
  for (int64_t row : rows) sources.push_back(cache.source_index[row]);
  std::sort(sources.begin(), sources.end());
  sources.erase(std::unique(sources.begin(), sources.end()), sources.end());
  const int64_t count = static_cast<int64_t>(sources.size());
  int64_t held = 0;
  if (count >= 2 && fraction > 0) {
    held = std::clamp<int64_t>(std::llround(fraction * count), 1, count - 1);
  }
  // The held-out objects: the first `held` in an order given by a hash of
  // (seed, source), so the split depends on neither row order nor the other
  // classes (splitmix64 finaliser).
  auto hash = [seed](int32_t source) {
    uint64_t z = seed * 0x9E3779B97F4A7C15ULL +
                 static_cast<uint64_t>(static_cast<uint32_t>(source));
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  };
  std::sort(sources.begin(), sources.end(), [&](int32_t a, int32_t b) {
    const uint64_t ha = hash(a), hb = hash(b);
    return ha != hb ? ha < hb : a < b;
  });
  sources.resize(held);
  std::sort(sources.begin(), sources.end());
  HoldoutSplit split;
  for (int64_t row : rows) {
    const bool out = std::binary_search(sources.begin(), sources.end(),
                                        cache.source_index[row]);
    (out ? split.holdout_rows : split.train_rows).push_back(row);
  }
  return split;
}

ClassData GatherRows(const features::FeatureCache& cache,
                     const std::vector<int64_t>& rows) {
  ClassData out;
  const int64_t d = cache.metadata.feature_dim;
  const bool consecutive =
      !rows.empty() &&
      rows.back() - rows.front() + 1 == static_cast<int64_t>(rows.size());
  if (!consecutive) out.features.resize(rows.size() * d);
  for (size_t i = 0; i < rows.size(); ++i) {
    if (!consecutive)
      std::copy_n(cache.feature_row(rows[i]), d, out.features.data() + i * d);
    out.rotations.push_back(cache.rotations[rows[i]]);
    out.data.targets.emplace_back(cache.rotations[rows[i]]);
  }
  out.data.features =
      consecutive ? cache.feature_row(rows.front()) : out.features.data();
  out.data.num_samples = static_cast<int64_t>(rows.size());
  out.data.feature_dim = d;
  return out;
}

void FitClassPoseBins(RotationParam param, uint64_t seed, ClassData* train,
                      ClassData* val) {
  if (!cost_functions::IsBinDelta(param) || train->rotations.empty()) return;
  train->pose_bins = cost_functions::FitPoseBins(
      train->rotations, cost_functions::NumPoseBins(param), seed);
  cost_functions::AssignPoseBins(train->pose_bins, &train->data.targets);
  if (val) {
    val->pose_bins = train->pose_bins;
    cost_functions::AssignPoseBins(val->pose_bins, &val->data.targets);
  }
}

std::vector<Eigen::Matrix3d> PredictRotations(
    network::Network* head, RotationParam param, const float* features,
    int64_t n, int chunk_size, std::vector<double>* outputs,
    const cost_functions::PoseBinCentres* pose_bins) {
  const int64_t d = head->input_shape().NumElements();
  const int m = cost_functions::NumOutputs(param);
  if (outputs != nullptr) outputs->resize(n * m);
  const bool was_training = head->training();
  head->SetTraining(false);
  std::vector<Eigen::Matrix3d> out(n);
  for (int64_t begin = 0; begin < n; begin += chunk_size) {
    const int rows = static_cast<int>(std::min<int64_t>(chunk_size, n - begin));
    const network::Tensor input = network::Tensor::View(
        features + begin * d, network::Shape{rows, static_cast<int>(d)});
    const network::Tensor& y = head->Forward(input);
    for (int i = 0; i < rows; ++i) {
      double o[cost_functions::kMaxOutputs];
      for (int j = 0; j < m; ++j) o[j] = y.data()[i * m + j];
      out[begin + i] = cost_functions::OutputToRotation(param, o, pose_bins);
      if (outputs != nullptr)
        std::copy_n(o, m, outputs->data() + (begin + i) * m);
    }
  }
  head->SetTraining(was_training);
  return out;
}

ConcentrationScale FitConcentrationScale(
    network::Network* head, const float* features,
    const std::vector<Eigen::Matrix3d>& rotations, int chunk_size) {
  const int64_t n = static_cast<int64_t>(rotations.size());
  CHECK_GT(n, 0);
  std::vector<double> outputs;
  PredictRotations(head, RotationParam::kMatrixFisher, features, n, chunk_size,
                   &outputs);
  std::vector<Eigen::Vector3d> s(n);
  std::vector<double> score(n);  // tr(A_i^T R_i)
  for (int64_t i = 0; i < n; ++i) {
    const Eigen::Matrix3d A =
        Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(
            outputs.data() + 9 * i);
    s[i] = so3::ComputeProperSvd(A).s;
    score[i] = A.cwiseProduct(rotations[i]).sum();
  }
  // Mean NLL at tau and its derivative.
  auto nll = [&](double tau, double* derivative) {
    double value = 0, slope = 0;
    for (int64_t i = 0; i < n; ++i) {
      Eigen::Vector3d gradient;
      value += so3::MatrixFisherLogNormaliser(tau * s[i], &gradient) -
               tau * score[i];
      slope += s[i].dot(gradient) - score[i];
    }
    if (derivative) *derivative = slope / n;
    return value / n;
  };
  ConcentrationScale out;
  out.nll_before = nll(1.0, nullptr);
  // A head kept from the MSE warm start has unit concentration (A near the
  // truth), where a sharp head needs thousands: the range is wide.
  double lo = std::log(kMinConcentrationScale),
         hi = std::log(kMaxConcentrationScale), slope = 0;
  double slope_at_hi = 0;
  nll(std::exp(lo), &slope);
  nll(std::exp(hi), &slope_at_hi);
  if (slope >= 0) {
    hi = lo;  // increasing everywhere in the range: the lower end
  } else if (slope_at_hi <= 0) {
    lo = hi;  // decreasing everywhere: the upper end
  }
  for (int iteration = 0; iteration < 60 && hi - lo > 1e-10; ++iteration) {
    const double mid = 0.5 * (lo + hi);
    nll(std::exp(mid), &slope);
    (slope < 0 ? lo : hi) = mid;
  }
  out.scale = std::exp(0.5 * (lo + hi));
  out.nll_after = nll(out.scale, nullptr);
  out.at_bound = hi - lo < 1e-9 &&
                 (std::abs(lo - std::log(kMinConcentrationScale)) < 1e-9 ||
                  std::abs(hi - std::log(kMaxConcentrationScale)) < 1e-9);
  return out;
}

void RecomputeBatchNormStatistics(network::Network* head, const float* features,
                                  int64_t n, int chunk_size) {
  const int64_t d = head->input_shape().NumElements();
  const bool was_training = head->training();
  head->SetTraining(false);
  for (int layer = 0; layer < head->num_layers(); ++layer) {
    if (head->layer(layer).type() != network::LayerType::kBatchNorm) continue;
    CHECK_GT(layer, 0);
    const int64_t channels = head->output_shape(layer - 1).NumElements();
    std::vector<double> sum(channels, 0.0), sum_sq(channels, 0.0);
    for (int64_t begin = 0; begin < n; begin += chunk_size) {
      const int rows =
          static_cast<int>(std::min<int64_t>(chunk_size, n - begin));
      const network::Tensor input = network::Tensor::View(
          features + begin * d, network::Shape{rows, static_cast<int>(d)});
      const network::Tensor& x = head->ForwardTo(input, layer - 1);
      for (int i = 0; i < rows; ++i) {
        const float* row = x.data() + i * channels;
        for (int64_t c = 0; c < channels; ++c) {
          sum[c] += row[c];
          sum_sq[c] += static_cast<double>(row[c]) * row[c];
        }
      }
    }
    const std::string& name = head->layer(layer).name();
    network::BufferT<float>* mean = head->buffer(name + ".running_mean");
    network::BufferT<float>* var = head->buffer(name + ".running_var");
    CHECK(mean && var) << "BatchNorm layer " << name
                       << " has no running statistics";
    for (int64_t c = 0; c < channels; ++c) {
      const double mu = sum[c] / n;
      // Unbiased, as PyTorch stores running_var.
      const double v = n > 1 ? (sum_sq[c] - n * mu * mu) / (n - 1) : 0.0;
      mean->value.data()[c] = static_cast<float>(mu);
      var->value.data()[c] = static_cast<float>(std::max(v, 0.0));
    }
  }
  head->SetTraining(was_training);
}

std::unique_ptr<network::Network> MakeHead(const FitOptions& options,
                                           int64_t feature_dim, uint64_t seed) {
  network::PoseHeadOptions head;
  head.input_dim = static_cast<int>(feature_dim);
  head.hidden = options.hidden;
  head.output = cost_functions::PoseOutputOf(options.representation);
  head.num_scores = cost_functions::NumOutputs(options.representation);
  head.batch_norm = options.batch_norm;
  head.seed = seed;
  return std::make_unique<network::Network>(network::PoseHeadSpec(head));
}

HeadFitResult FitHead(
    const FitOptions& options, const std::string& class_name,
    const ClassData& train, const ClassData* val, network::Network* head,
    const std::function<void(const IterationRecord&)>& on_record,
    const std::string& progress_path, const std::string& fingerprint) {
  if (train.data.num_samples < 2) {
    throw std::runtime_error("class " + class_name +
                             ": needs at least 2 training samples, has " +
                             std::to_string(train.data.num_samples));
  }
  FitContext ctx{options, class_name, train, val, head, on_record};
  ctx.progress_path = progress_path;
  ctx.fingerprint = fingerprint;
  if (!LoadProgress(ctx)) {
    if (options.init_from_mean)
      InitializeFromMeanRotation(options, train, head);
    ctx.Record("init", 0, 0.0, 0);
  }
  if (options.solver == Solver::kAdam || options.solver == Solver::kSgd) {
    RunFirstOrder(ctx);
  } else {
    RunCeres(ctx);
  }
  HeadFitResult result;
  result.selected_iteration = ctx.iteration;
  result.selection = "last iterate";
  // The kept head: the best validated iterate (its parameters, then the
  // BatchNorm statistics it was scored with).
  const bool restore_best = options.select_best && ctx.best_iteration >= 0 &&
                            !ctx.best_parameters.empty();
  if (restore_best) {
    std::copy(ctx.best_parameters.begin(), ctx.best_parameters.end(),
              head->flat_parameters().data());
    result.selected_stage = ctx.best_stage;
    result.selected_iteration = ctx.best_iteration;
    result.selection = "best validation MedErr";
  }
  // Inference uses the population statistics of the training features
  // ("precise BN"), for every solver: the running averages of a first-order
  // run lag behind its last parameters, and the Ceres objectives never
  // produce them. ceres_lm ends with an LM solve on exactly these statistics
  // (unless an earlier iterate is kept).
  if (options.solver != Solver::kCeresLm || restore_best) {
    RecomputeBatchNormStatistics(head, train.data.features,
                                 train.data.num_samples, options.chunk_size);
  }
  result.class_name = class_name;
  result.num_train = train.data.num_samples;
  result.num_val = val ? val->data.num_samples : 0;
  result.wall_seconds = ctx.Elapsed();
  result.final_train_cost = ctx.last_cost;
  result.gradient_evaluations = ctx.gradient_evaluations;
  result.stop_reason = ctx.OutOfTime()     ? "time limit"
                       : ctx.stage_stopped ? "early stop (patience)"
                                           : "finished";
  if (val && val->data.num_samples > 0) {
    const eval::CategoryMetrics metrics =
        EvaluateHead(head, options.representation, *val, options.chunk_size);
    result.val_mederr_deg = metrics.median_error_deg;
    result.val_acc_pi6 = metrics.accuracy;
  }
  // The log says which iterate was kept and why: a row with stage
  // "selected:<stage of the kept iterate>", its iteration and scores.
  if (on_record) {
    IterationRecord r;
    r.class_name = class_name;
    r.solver = SolverName(options.solver);
    r.stage = "selected:" + (restore_best ? ctx.best_stage : "last");
    r.iteration = result.selected_iteration;
    r.wall_seconds = ctx.Elapsed();
    r.train_cost = restore_best ? ctx.best_cost : ctx.last_cost;
    r.val_mederr_deg = result.val_mederr_deg;
    r.gradient_evaluations = ctx.gradient_evaluations;
    on_record(r);
  }
  return result;
}

}  // namespace posereg::train

// ---------------------------------------------------------------------------
// All heads, log, checkpoints, heads files.

namespace posereg::train {
namespace {

constexpr char kHeadsFormat[] = "posereg.heads";
constexpr int64_t kHeadsVersion = 1;

std::string CheckpointPath(const FitOptions& o, const std::string& class_name) {
  return o.checkpoint_dir + "/head_" + class_name + ".h5";
}

std::string ProgressPath(const FitOptions& o, const std::string& class_name) {
  if (o.checkpoint_dir.empty()) return "";
  return o.checkpoint_dir + "/head_" + class_name + ".progress.h5";
}

// The options' fingerprint (src/util/options_fingerprint.h) with the
// training data's shape, so that a checkpoint from other settings or data is
// not silently reused.
std::string OptionsFingerprint(const FitOptions& o, int64_t feature_dim,
                               int64_t num_train, int64_t num_val) {
  nlohmann::json j = util::ResultFingerprint(o);
  j["feature_dim"] = feature_dim;
  j["num_train"] = num_train;
  j["num_val"] = num_val;
  return j.dump();
}

}  // namespace

std::vector<HeadFitResult> FitAllHeads(const FitOptions& options,
                                       const features::FeatureCache& train,
                                       const features::FeatureCache* val,
                                       HeadSet* heads) {
  if (val) {
    if (val->metadata.feature_dim != train.metadata.feature_dim) {
      throw std::runtime_error("validation cache has feature dimension " +
                               std::to_string(val->metadata.feature_dim) +
                               ", the training cache " +
                               std::to_string(train.metadata.feature_dim));
    }
    if (val->metadata.class_names != train.metadata.class_names) {
      throw std::runtime_error(
          "validation and training caches list different classes");
    }
  }
  heads->representation = options.representation;
  heads->class_names = train.metadata.class_names;
  heads->feature_layer = train.metadata.layer;
  heads->feature_model = train.metadata.model;
  heads->feature_dim = train.metadata.feature_dim;
  heads->options = util::ResultFingerprint(options);
  heads->heads.clear();
  heads->heads.resize(train.metadata.class_names.size());
  heads->pose_bins.clear();
  heads->pose_bins.resize(train.metadata.class_names.size());
  if (!options.checkpoint_dir.empty()) {
    std::string error;
    if (!util::MakeDirectories(options.checkpoint_dir, &error))
      throw std::runtime_error(error);
  }
  util::CsvAppender log(options.log_csv, FitLogColumns());
  std::vector<HeadFitResult> results;
  for (size_t cls = 0; cls < train.metadata.class_names.size(); ++cls) {
    const std::string& name = train.metadata.class_names[cls];
    ClassData data, val_data;
    if (!val && options.holdout_fraction > 0) {
      const HoldoutSplit split =
          SplitBySource(train, static_cast<int32_t>(cls),
                        options.holdout_fraction, options.seed);
      data = GatherRows(train, split.train_rows);
      val_data = GatherRows(train, split.holdout_rows);
    } else {
      data = GatherClass(train, static_cast<int32_t>(cls));
      if (val) val_data = GatherClass(*val, static_cast<int32_t>(cls));
    }
    if (data.data.num_samples == 0) continue;
    FitClassPoseBins(options.representation, options.seed * 7919 + cls, &data,
                     &val_data);
    heads->pose_bins[cls] = data.pose_bins;
    const ClassData* val_ptr =
        val_data.data.num_samples > 0 ? &val_data : nullptr;
    // The validation rows choose the kept iterate: their count is part of
    // the settings (a checkpoint made with other validation is not reused).
    const std::string fingerprint =
        OptionsFingerprint(options, train.metadata.feature_dim,
                           data.data.num_samples, val_data.data.num_samples);
    // Resume: a finished class's checkpoint with the same settings is reused.
    if (!options.checkpoint_dir.empty() &&
        util::FileExists(CheckpointPath(options, name))) {
      util::HdfFile file(CheckpointPath(options, name),
                         util::HdfFile::Mode::kRead);
      std::string error;
      if (file.HasAttribute("/", "fingerprint") &&
          file.GetStringAttribute("/", "fingerprint") == fingerprint) {
        auto head = network::LoadNetwork<float>(file, "/head", &error);
        if (head) {
          LOG(INFO) << name << ": finished head found in "
                    << CheckpointPath(options, name);
          HeadFitResult r;
          r.class_name = name;
          r.num_train = data.data.num_samples;
          r.num_val = val_ptr ? val_data.data.num_samples : 0;
          r.wall_seconds = file.GetDoubleAttribute("/", "wall_seconds");
          r.final_train_cost = file.GetDoubleAttribute("/", "final_train_cost");
          r.gradient_evaluations =
              file.GetIntAttribute("/", "gradient_evaluations");
          r.stop_reason = "resumed from checkpoint";
          if (val_ptr) {
            const eval::CategoryMetrics metrics =
                EvaluateHead(head.get(), options.representation, val_data,
                             options.chunk_size);
            r.val_mederr_deg = metrics.median_error_deg;
            r.val_acc_pi6 = metrics.accuracy;
          }
          heads->heads[cls] = std::move(head);
          results.push_back(r);
          continue;
        }
      }
      LOG(WARNING) << CheckpointPath(options, name)
                   << " is from other settings or unreadable; training afresh";
    }
    auto head = MakeHead(options, train.metadata.feature_dim,
                         options.seed * 7919 + cls);
    LOG(INFO) << name << ": training a " << SolverName(options.solver)
              << " head on " << data.data.num_samples << " samples ("
              << (val_ptr ? std::to_string(val_data.data.num_samples)
                          : std::string("no"))
              << (val_ptr && !val ? " held-out" : "") << " validation)";
    // One fit per weight-decay candidate (the same initial head for each);
    // with several, the one with the best validation MedErr is kept, and
    // its log rows carry "wd=<lambda>/" in their stage.
    std::vector<double> candidates = options.weight_decay_candidates;
    if (candidates.empty() || !val_ptr) candidates = {options.weight_decay};
    HeadFitResult r;
    for (size_t k = 0; k < candidates.size(); ++k) {
      FitOptions candidate = options;
      candidate.weight_decay = candidates[k];
      const bool grid = candidates.size() > 1;
      const std::string prefix =
          grid ? "wd=" + util::StrFormat("%g", candidates[k]) + "/" : "";
      std::unique_ptr<network::Network> fresh =
          grid ? MakeHead(options, train.metadata.feature_dim,
                          options.seed * 7919 + cls)
               : nullptr;
      network::Network* target = grid ? fresh.get() : head.get();
      HeadFitResult attempt = FitHead(
          candidate, name, data, val_ptr, target,
          [&](const IterationRecord& rec) {
            IterationRecord row = rec;
            row.stage = prefix + rec.stage;
            log.Write(FitLogFields(row));
          },
          // (No checkpoints without a checkpoint directory.)
          options.checkpoint_dir.empty() || !grid
              ? ProgressPath(options, name)
              : ProgressPath(options, name) + "." + std::to_string(k),
          fingerprint + (grid ? "|wd" + std::to_string(k) : std::string()));
      attempt.weight_decay = candidates[k];
      if (grid) {
        LOG(INFO) << name << ": weight decay " << candidates[k]
                  << ": val MedErr " << attempt.val_mederr_deg << " deg";
      }
      if (k == 0 || attempt.val_mederr_deg < r.val_mederr_deg) {
        r = attempt;
        if (grid) head = std::move(fresh);
      }
    }
    // A log row of a step after the fit (the kept head's figures).
    auto write_summary_row = [&](const std::string& stage) {
      IterationRecord row;
      row.class_name = name;
      row.solver = SolverName(options.solver);
      row.stage = stage;
      row.iteration = r.selected_iteration;
      row.wall_seconds = r.wall_seconds;
      row.train_cost = r.final_train_cost;
      row.val_mederr_deg = r.val_mederr_deg;
      row.gradient_evaluations = r.gradient_evaluations;
      log.Write(FitLogFields(row));
    };
    if (candidates.size() > 1) {
      r.selection += ", weight decay " + util::StrFormat("%g", r.weight_decay) +
                     " of " + std::to_string(candidates.size());
      write_summary_row("selected:weight_decay=" +
                        util::StrFormat("%g", r.weight_decay));
    }
    if (options.calibrate_concentration && val_ptr &&
        cost_functions::IsProbabilistic(options.representation)) {
      const ConcentrationScale tau =
          FitConcentrationScale(head.get(), val_data.data.features,
                                val_data.rotations, options.chunk_size);
      ScaleOutputLayer(head.get(), tau.scale);
      r.concentration_scale = tau.scale;
      r.val_nll_before = tau.nll_before;
      r.val_nll_after = tau.nll_after;
      r.selection += ", concentration x " + util::StrFormat("%.4g", tau.scale) +
                     " (validation NLL " +
                     util::StrFormat("%.4f", tau.nll_before) + " -> " +
                     util::StrFormat("%.4f", tau.nll_after) + ")";
      LOG(INFO) << name << ": concentration scaled by " << tau.scale
                << " on validation: NLL " << tau.nll_before << " -> "
                << tau.nll_after;
      LOG_IF(WARNING, tau.at_bound)
          << name << ": the concentration scale is at the end of its range ("
          << tau.scale << "): the validation likelihood wants it beyond";
      write_summary_row("calibrated:concentration_scale=" +
                        util::StrFormat("%.4g", tau.scale));
    }
    LOG(INFO) << name << ": done in " << r.wall_seconds << " s, train cost "
              << r.final_train_cost
              << (r.val_mederr_deg >= 0
                      ? ", val MedErr " + std::to_string(r.val_mederr_deg) +
                            " deg"
                      : std::string());
    if (!options.checkpoint_dir.empty()) {
      const std::string path = CheckpointPath(options, name);
      const std::string tmp = util::TemporaryPathFor(path);
      {
        util::HdfFile file(tmp, util::HdfFile::Mode::kCreate);
        network::SaveNetwork(file, "/head", *head);
        file.SetAttribute("/", "fingerprint", fingerprint);
        file.SetAttribute("/", "wall_seconds", r.wall_seconds);
        file.SetAttribute("/", "final_train_cost", r.final_train_cost);
        file.SetAttribute("/", "gradient_evaluations", r.gradient_evaluations);
      }
      std::string error;
      if (!util::CommitTemporary(tmp, path, &error))
        throw std::runtime_error(error);
      // Superseded by the finished head (and so are the candidates' own).
      std::remove(ProgressPath(options, name).c_str());
      for (size_t k = 0; k < options.weight_decay_candidates.size(); ++k) {
        std::remove(
            (ProgressPath(options, name) + "." + std::to_string(k)).c_str());
      }
    }
    heads->heads[cls] = std::move(head);
    results.push_back(r);
  }
  return results;
}

void SaveHeads(const std::string& path, const HeadSet& heads) {
  std::vector<network::Network*> pointers;
  for (const auto& head : heads.heads) pointers.push_back(head.get());
  SaveHeads(path, heads, pointers);
}

void SaveHeads(const std::string& path, const HeadSet& description,
               const std::vector<network::Network*>& head_networks) {
  const HeadSet& heads = description;
  CHECK_EQ(head_networks.size(), heads.class_names.size());
  const std::string tmp = util::TemporaryPathFor(path);
  {
    util::HdfFile file(tmp, util::HdfFile::Mode::kCreate);
    file.SetAttribute("/", "format", std::string(kHeadsFormat));
    file.SetAttribute("/", "version", kHeadsVersion);
    file.SetAttribute(
        "/", "representation",
        std::string(cost_functions::RotationParamName(heads.representation)));
    file.SetAttribute("/", "feature_layer", heads.feature_layer);
    file.SetAttribute("/", "feature_model", heads.feature_model);
    file.SetAttribute("/", "feature_dim", heads.feature_dim);
    if (!heads.options.is_null())
      file.SetAttribute("/", "options", heads.options.dump());
    file.WriteStrings("/class_names", heads.class_names);
    for (size_t c = 0; c < heads.class_names.size(); ++c) {
      if (head_networks[c]) {
        network::SaveNetwork(file, "/heads/" + heads.class_names[c],
                             *head_networks[c]);
      }
      if (c < heads.pose_bins.size() && !heads.pose_bins[c].empty()) {
        std::vector<double> centres;
        for (const Eigen::Matrix3d& C : heads.pose_bins[c]) {
          for (int i = 0; i < 3; ++i) {
            for (int j = 0; j < 3; ++j) centres.push_back(C(i, j));
          }
        }
        file.Write("/pose_bins/" + heads.class_names[c],
                   {static_cast<int64_t>(heads.pose_bins[c].size()), 9},
                   centres.data());
      }
    }
  }
  std::string error;
  if (!util::CommitTemporary(tmp, path, &error))
    throw std::runtime_error(error);
}

HeadSet LoadHeads(const std::string& path) {
  try {
    util::HdfFile file(path, util::HdfFile::Mode::kRead);
    if (!file.HasAttribute("/", "format") ||
        file.GetStringAttribute("/", "format") != kHeadsFormat) {
      throw std::runtime_error(
          path + ": not a posereg heads file (attribute format != \"" +
          kHeadsFormat + "\")");
    }
    HeadSet heads;
    const std::string rep = file.GetStringAttribute("/", "representation");
    if (!cost_functions::ParseRotationParam(rep, &heads.representation)) {
      throw std::runtime_error(path + ": representation: unknown value '" +
                               rep + "'");
    }
    heads.feature_layer = file.GetStringAttribute("/", "feature_layer");
    heads.feature_model = file.GetStringAttribute("/", "feature_model");
    heads.feature_dim = file.GetIntAttribute("/", "feature_dim");
    if (file.HasAttribute("/", "options")) {
      heads.options =
          nlohmann::json::parse(file.GetStringAttribute("/", "options"),
                                nullptr, /*allow_exceptions=*/false);
      if (heads.options.is_discarded())
        throw std::runtime_error(path + ": attribute options is not JSON");
    }
    heads.class_names = file.ReadStrings("/class_names");
    heads.heads.resize(heads.class_names.size());
    for (size_t c = 0; c < heads.class_names.size(); ++c) {
      const std::string group = "/heads/" + heads.class_names[c];
      if (!file.Exists(group)) continue;
      std::string error;
      heads.heads[c] = network::LoadNetwork<float>(file, group, &error);
      if (!heads.heads[c]) throw std::runtime_error(error);
      if (heads.heads[c]->input_shape().NumElements() != heads.feature_dim) {
        throw std::runtime_error(
            path + ": " + group + ": head input size " +
            std::to_string(heads.heads[c]->input_shape().NumElements()) +
            " differs from feature_dim " + std::to_string(heads.feature_dim));
      }
      const int64_t outputs = heads.heads[c]->output_shape().NumElements();
      if (outputs != cost_functions::NumOutputs(heads.representation)) {
        throw std::runtime_error(
            path + ": " + group + ": head output size " +
            std::to_string(outputs) + " does not fit representation " + rep +
            " (" +
            std::to_string(cost_functions::NumOutputs(heads.representation)) +
            " outputs)");
      }
    }
    // A bin + delta head's centres, checked to be K rotations.
    const int bins = cost_functions::NumPoseBins(heads.representation);
    if (bins > 0) heads.pose_bins.resize(heads.class_names.size());
    for (size_t c = 0; bins > 0 && c < heads.class_names.size(); ++c) {
      if (!heads.heads[c]) continue;
      const std::string name = "/pose_bins/" + heads.class_names[c];
      if (!file.Exists(name)) {
        throw std::runtime_error(path + ": " + name +
                                 " is missing (a bin + delta head's centres)");
      }
      std::vector<int64_t> shape;
      const std::vector<double> values = file.ReadDouble(name, &shape);
      if (shape != std::vector<int64_t>{bins, 9}) {
        throw std::runtime_error(path + ": " + name + " must be " +
                                 std::to_string(bins) + " x 9");
      }
      for (int k = 0; k < bins; ++k) {
        const Eigen::Matrix3d C =
            Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(
                values.data() + 9 * k);
        if (!so3::IsRotation(C)) {
          throw std::runtime_error(path + ": " + name + ": centre " +
                                   std::to_string(k) + " is not a rotation");
        }
        heads.pose_bins[c].push_back(C);
      }
    }
    return heads;
  } catch (const util::HdfError& e) {
    throw std::runtime_error(e.what());
  }
}

}  // namespace posereg::train
