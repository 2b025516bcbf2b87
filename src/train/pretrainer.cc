#include "src/train/pretrainer.h"

#include <glog/logging.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "network/architecture.h"
#include "network/kernels.h"
#include "network/model_file.h"
#include "network/optimizer.h"
#include "src/eval/metrics.h"
#include "src/features/object_sampler.h"
#include "src/train/pretrain_renderer.h"
#include "src/train/pretrain_state.h"
#include "src/util/atomic_file.h"
#include "src/util/options_fingerprint.h"
#include "src/util/pipeline.h"

namespace posereg::train {
namespace {

using Clock = std::chrono::steady_clock;
double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

std::string FormatDuration(double s) {
  char buf[32];
  if (s < 120) {
    std::snprintf(buf, sizeof(buf), "%.1fs", s);
  } else {
    std::snprintf(buf, sizeof(buf), "%dm%02ds", static_cast<int>(s) / 60,
                  static_cast<int>(s) % 60);
  }
  return buf;
}

// The settings that determine the trained weights (src/util/
// options_fingerprint.h), the architecture by its contents rather than its
// path; a checkpoint is resumed only under the same ones.
nlohmann::json Fingerprint(const PretrainOptions& o,
                           const network::ArchitectureSpec& spec) {
  nlohmann::json j = util::ResultFingerprint(o);
  j["architecture"] = network::ArchitectureToJson(spec).dump();
  return j;
}

bool WriteLogs(const PretrainOptions& o, const PretrainState& state,
               std::string* error) {
  return WritePretrainCsvs(o, state, error) &&
         WritePretrainCurves(o.curves_png, state.epochs, state.step_log, o,
                             error);
}

// Loss and accuracies of `net` (inference mode) on crops, in batches of
// input->dim(0); `input` is the reused [B, 3, S, S] buffer.
PretrainEvaluation EvaluateCrops(const std::vector<cv::Mat>& crops,
                                 const std::vector<int>& labels,
                                 const network::Preprocessing& preprocessing,
                                 const PretrainOptions& options,
                                 network::Tensor* input,
                                 network::Network* net) {
  const bool was_training = net->training();
  net->SetTraining(false);
  const int batch = input->dim(0), side = input->dim(2);
  const int64_t sample_size = 3LL * side * side;
  const int count = static_cast<int>(crops.size());
  double loss_sum = 0;
  int64_t correct = 0, category_correct = 0;
  for (int begin = 0; begin < count; begin += batch) {
    const int n = std::min(batch, count - begin);
    for (int i = 0; i < n; ++i) {
      features::NormalizeCrop(crops[begin + i], preprocessing,
                              input->data() + i * sample_size);
    }
    const network::Tensor view =
        input->ViewAs(network::Shape{n, 3, side, side});
    const network::Tensor& logits = net->Forward(view);
    const PretrainBatchScore score = ScorePretrainBatch(
        options, logits.data(), labels.data() + begin, n, nullptr);
    loss_sum += n * score.loss;
    correct += score.correct;
    category_correct += score.category_correct;
  }
  net->SetTraining(was_training);
  PretrainEvaluation e;
  e.images = count;
  e.loss = loss_sum / count;
  e.accuracy = double(correct) / count;
  e.category_accuracy = double(category_correct) / count;
  return e;
}

// The input normalisation, measured on the held-out crops (BGR):
// mean[c] over all their pixels, scale = 1 / (pooled std), where the pooled
// variance is the per-channel variance around the channel means, averaged
// over the channels (and at least 1, for a flat image).
network::Preprocessing MeasurePreprocessing(const std::vector<cv::Mat>& crops) {
  double sum[3] = {0, 0, 0}, sum_sq = 0;
  int64_t count = 0;
  for (const cv::Mat& crop : crops) {
    for (int y = 0; y < crop.rows; ++y) {
      const cv::Vec3b* row = crop.ptr<cv::Vec3b>(y);
      for (int x = 0; x < crop.cols; ++x) {
        for (int c = 0; c < 3; ++c) {
          sum[c] += row[x][c];
          sum_sq += double(row[x][c]) * row[x][c];
        }
      }
    }
    count += static_cast<int64_t>(crop.rows) * crop.cols;
  }
  network::Preprocessing p;
  p.channel_order = "BGR";
  p.mean.assign(3, 0.0);
  for (int c = 0; c < 3; ++c) p.mean[c] = sum[c] / count;
  const double mean_all = (sum[0] + sum[1] + sum[2]) / (3.0 * count);
  double variance = sum_sq / (3.0 * count) - mean_all * mean_all;
  for (int c = 0; c < 3; ++c)
    variance -= (p.mean[c] - mean_all) * (p.mean[c] - mean_all) / 3.0;
  p.scale = 1.0 / std::sqrt(std::max(variance, 1.0));
  return p;
}

// Adam or SGD (with momentum) over two groups: the weights, with the weight
// decay, and the biases (".bias" parameters), without.
std::unique_ptr<network::Optimizer> MakeOptimizer(const PretrainOptions& o,
                                                  network::Network* net) {
  std::vector<network::ParameterGroup> groups(2);
  groups[0].name = "weights";
  groups[0].weight_decay = o.weight_decay;
  groups[1].name = "biases";
  for (auto* p : net->parameters()) {
    const bool is_bias = p->name.size() >= 5 &&
                         p->name.compare(p->name.size() - 5, 5, ".bias") == 0;
    groups[is_bias ? 1 : 0].parameters.push_back(p);
  }
  if (o.optimizer == "sgd") {
    network::SgdOptions sgd;
    sgd.momentum = o.momentum;
    return std::make_unique<network::Sgd>(groups, sgd);
  }
  return std::make_unique<network::Adam>(groups, network::AdamOptions());
}

// The held-out set: rendered once per run.
struct HeldOutSet {
  std::vector<cv::Mat> crops;
  std::vector<int> labels;
};

// One training batch: its renders and the network input made from them.
struct TrainingBatch {
  network::Tensor input;  // [B, 3, S, S]
  std::vector<int> labels;
  std::vector<cv::Mat> crops;
};

// The training steps of one invocation, from state->step until every
// epoch is done, options.max_steps steps were taken or a stop was
// requested. A step: wait for its batch (the next one renders meanwhile on
// the pipeline's thread), forward, loss, backward, update; then the step
// log every log_every steps, the held-out evaluation at the end of an
// epoch, progress lines, and the checkpoint and logs every
// checkpoint_every steps and at every epoch's end.
class TrainingLoop {
 public:
  TrainingLoop(const PretrainOptions& o, const PretrainRenderer& renderer,
               const network::Preprocessing& preprocessing,
               const HeldOutSet& held_out, const std::string& fingerprint,
               Clock::time_point run_start, network::Network* net,
               network::Optimizer* optimizer, PretrainState* state)
      : o_(o),
        renderer_(renderer),
        preprocessing_(preprocessing),
        held_out_(held_out),
        fingerprint_(fingerprint),
        run_start_(run_start),
        net_(net),
        optimizer_(optimizer),
        state_(state),
        side_(net->input_shape()[1]),
        num_classes_(PretrainNumClasses(o)),
        steps_per_epoch_(o.images_per_epoch / o.batch_size),
        total_steps_(steps_per_epoch_ * o.epochs),
        first_step_(state->step) {
    std::string unused;  // Check() has parsed it
    network::LearningRateSchedule::Parse(o.schedule, o.learning_rate,
                                         &schedule_, &unused);
  }

  // False with *error when the loss diverges; *stopped when the run ended
  // before the last step (the checkpoint is then written).
  bool Run(bool* stopped, std::string* error) {
    const int batch = o_.batch_size;
    // Buffers, allocated once: two batches, so that the next one renders
    // while the network trains on the current one.
    std::vector<TrainingBatch> batches(2);
    for (TrainingBatch& b : batches) {
      b.input.Resize(network::Shape{batch, 3, side_, side_});
      b.labels.resize(batch);
      b.crops.resize(batch);
    }
    grad_.Resize(network::Shape{batch, num_classes_});
    val_input_.Resize(network::Shape{batch, 3, side_, side_});
    const int64_t end_step =
        o_.max_steps > 0 ? std::min(total_steps_, first_step_ + o_.max_steps)
                         : total_steps_;
    util::BufferPipeline<TrainingBatch> renders(
        util::Pointers(batches),
        [&](util::BufferPipeline<TrainingBatch>& pipeline) {
          for (int64_t s = first_step_; s < end_step; ++s) {
            TrainingBatch* b = pipeline.Acquire();
            if (!b) return;
            RenderBatch(s, b);
            if (!pipeline.Deliver(b)) return;
          }
        });
    *stopped = false;
    net_->SetTraining(true);
    while (state_->step < total_steps_) {
      if ((o_.max_steps > 0 && steps_this_run_ >= o_.max_steps) ||
          (o_.stop_requested && o_.stop_requested->load())) {
        *stopped = true;
        break;
      }
      const auto wait_start = Clock::now();
      TrainingBatch* current = renders.Next();
      epoch_render_seconds_ += SecondsSince(wait_start);
      CHECK(current) << "the render pipeline ended before step "
                     << state_->step;
      const bool ok = Step(*current, error);
      renders.Release(current);
      if (!ok) return false;
      if ((state_->step % steps_per_epoch_ == 0 ||
           state_->step % o_.checkpoint_every == 0) &&
          !SaveState(SecondsSince(run_start_), error)) {
        return false;
      }
    }
    return !*stopped || SaveState(SecondsSince(run_start_), error);
  }

 private:
  // Images of a step depend on (seed, epoch, index in the epoch) only.
  void RenderBatch(int64_t step, TrainingBatch* b) const {
    const int epoch = static_cast<int>(step / steps_per_epoch_);
    const int64_t index0 = (step % steps_per_epoch_) * o_.batch_size;
    const int64_t sample_size = 3LL * side_ * side_;
#pragma omp parallel for schedule(dynamic, 1) num_threads(o_.render_threads)
    for (int i = 0; i < o_.batch_size; ++i) {
      b->labels[i] =
          renderer_.RenderTraining(o_.seed, epoch, index0 + i, &b->crops[i]);
      features::NormalizeCrop(b->crops[i], preprocessing_,
                              b->input.data() + i * sample_size);
    }
  }

  double LearningRateAt(int64_t step) const {
    const int epoch = static_cast<int>(step / steps_per_epoch_);
    double lr = schedule_.At(epoch);
    if (step < o_.warmup_steps) lr *= double(step + 1) / o_.warmup_steps;
    return lr;
  }

  // One optimisation step on `batch`, then its book-keeping.
  bool Step(const TrainingBatch& batch, std::string* error) {
    const int64_t step = state_->step;
    const int epoch = static_cast<int>(step / steps_per_epoch_);
    net_->SetSeed(
        PretrainSeed({o_.seed, pretrain_stream::kDropout, uint64_t(step)}));
    const network::Tensor& logits = net_->Forward(batch.input);
    const PretrainBatchScore score = ScorePretrainBatch(
        o_, logits.data(), batch.labels.data(), o_.batch_size, grad_.data());
    const double loss = score.loss;
    if (!std::isfinite(loss)) {
      *error = "training diverged at step " + std::to_string(step + 1) +
               " (loss " + std::to_string(loss) +
               "); lower learning_rate (now " +
               std::to_string(o_.learning_rate) + ")";
      return false;
    }
    const int64_t correct = score.correct;
    net_->Backward(grad_);
    const double lr = LearningRateAt(step);
    optimizer_->Step(lr);
    ++state_->step;
    ++steps_this_run_;
    state_->epoch.Add(loss, correct, o_.batch_size);
    state_->window.Add(loss, correct, o_.batch_size);
    if (state_->step % o_.log_every == 0) LogWindow(epoch, lr);
    if (state_->step % steps_per_epoch_ == 0) EndEpoch(epoch, lr);
    if (o_.show_progress &&
        (SecondsSince(last_print_) >= 5 || state_->step == total_steps_)) {
      PrintProgress(epoch, loss, lr);
    }
    return true;
  }

  // A row of the step log: the window's means since the last row.
  void LogWindow(int epoch, double lr) {
    PretrainStepLog row;
    row.step = state_->step;
    row.epoch = epoch + 1;
    row.learning_rate = lr;
    row.loss = state_->window.loss();
    row.accuracy = state_->window.accuracy();
    const double window_seconds = SecondsSince(window_clock_);
    row.images_per_second =
        window_seconds > 0 ? state_->window.images / window_seconds : 0;
    state_->step_log.push_back(row);
    state_->window = PretrainCounters();
    window_clock_ = Clock::now();
  }

  // The epoch's row, with the held-out evaluation.
  void EndEpoch(int epoch, double lr) {
    PretrainEpochStats stats;
    stats.epoch = epoch + 1;
    stats.steps = state_->step;
    stats.learning_rate = lr;
    stats.train_loss = state_->epoch.loss();
    stats.train_accuracy = state_->epoch.accuracy();
    const double seconds = state_->epoch_seconds + SecondsSince(epoch_clock_);
    stats.seconds = seconds;
    stats.images_per_second = o_.images_per_epoch / seconds;
    stats.render_fraction =
        (state_->epoch_render_seconds + epoch_render_seconds_) / seconds;
    const PretrainEvaluation e =
        EvaluateCrops(held_out_.crops, held_out_.labels, preprocessing_, o_,
                      &val_input_, net_);
    stats.val_loss = e.loss;
    stats.val_accuracy = e.accuracy;
    stats.val_category_accuracy = e.category_accuracy;
    state_->epochs.push_back(stats);
    state_->epoch = PretrainCounters();
    state_->epoch_seconds = 0;
    state_->epoch_render_seconds = 0;
    epoch_render_seconds_ = 0;
    epoch_clock_ = Clock::now();
    if (!o_.show_progress) return;
    std::fprintf(
        stderr,
        "pretrain: epoch %d/%d  train loss %.4f acc %.4f  held-out loss "
        "%.4f acc %.4f%s (chance %.4f)  %.1fs  %.1f img/s  render wait "
        "%.0f%%\n",
        stats.epoch, o_.epochs, stats.train_loss, stats.train_accuracy,
        stats.val_loss, stats.val_accuracy,
        o_.target != PretrainTarget::kCategory
            ? (" category acc " +
               std::to_string(stats.val_category_accuracy).substr(0, 6))
                  .c_str()
            : "",
        PretrainChanceAccuracy(o_), stats.seconds, stats.images_per_second,
        100 * stats.render_fraction);
  }

  void PrintProgress(int epoch, double loss, double lr) {
    last_print_ = Clock::now();
    const double elapsed = SecondsSince(run_start_);
    const double rate = (state_->step - first_step_) / std::max(elapsed, 1e-9);
    const double eta = (total_steps_ - state_->step) / std::max(rate, 1e-9);
    std::fprintf(stderr,
                 "pretrain: step %lld/%lld (%.1f%%) epoch %d  %.1f img/s  "
                 "elapsed %s  eta %s  loss %.4f  acc %.4f  lr %.3g\n",
                 static_cast<long long>(state_->step),
                 static_cast<long long>(total_steps_),
                 100.0 * state_->step / total_steps_, epoch + 1,
                 rate * o_.batch_size, FormatDuration(elapsed).c_str(),
                 FormatDuration(eta).c_str(), loss,
                 state_->epoch.steps ? state_->epoch.accuracy()
                                     : state_->epochs.back().train_accuracy,
                 lr);
  }

  // The checkpoint and the logs, with this run's clocks folded into the
  // state (the epoch so far, and `run_seconds` of this invocation).
  bool SaveState(double run_seconds, std::string* error) {
    PretrainState saved = *state_;
    saved.epoch_seconds = state_->epoch_seconds + SecondsSince(epoch_clock_);
    saved.epoch_render_seconds =
        state_->epoch_render_seconds + epoch_render_seconds_;
    saved.total_seconds = state_->total_seconds + run_seconds;
    SaveCheckpoint(o_.checkpoint, fingerprint_, *net_, *optimizer_, saved);
    return WriteLogs(o_, saved, error);
  }

  const PretrainOptions& o_;
  const PretrainRenderer& renderer_;
  const network::Preprocessing& preprocessing_;
  const HeldOutSet& held_out_;
  const std::string fingerprint_;  // JSON text
  const Clock::time_point run_start_;
  network::Network* net_;
  network::Optimizer* optimizer_;
  PretrainState* state_;
  const int side_, num_classes_;
  const int64_t steps_per_epoch_, total_steps_, first_step_;
  network::LearningRateSchedule schedule_;
  network::Tensor grad_;       // [B, classes]
  network::Tensor val_input_;  // [B, 3, S, S], for the held-out set
  int64_t steps_this_run_ = 0;
  Clock::time_point last_print_ = Clock::now() - std::chrono::seconds(10);
  Clock::time_point epoch_clock_ = Clock::now();
  Clock::time_point window_clock_ = Clock::now();
  double epoch_render_seconds_ = 0;  // this run's, in the current epoch
};

// Writes the trained network with the preprocessing it was trained with.
bool SaveTrainedModel(const PretrainOptions& o, network::Network& net,
                      network::Preprocessing preprocessing,
                      const std::string& fingerprint, std::string* error) {
  const int side = net.input_shape()[1];
  network::ModelMetadata metadata;
  metadata.has_preprocessing = true;
  preprocessing.input_height = side;
  preprocessing.input_width = side;
  preprocessing.context_padding = o.context_padding;
  metadata.preprocessing = preprocessing;
  std::ostringstream source;
  source << "posereg pretrain: " << PretrainTargetName(o.target) << " ("
         << PretrainOutputLayout(o) << "), crop context_padding "
         << o.context_padding << " warp, settings " << fingerprint;
  metadata.source = source.str();
  return network::SaveModel(o.out, net, metadata, error);
}

}  // namespace

uint64_t PretrainSeed(std::initializer_list<uint64_t> values) {
  // h <- SplitMix64(h ^ v): the finaliser is a bijection, so for a fixed
  // prefix distinct values give distinct seeds, and prefixes collide only by
  // chance (2^-64). (util::DeriveSeed's shift-xor accumulation loses bits
  // and maps e.g. 16 x 12800 (epoch, index) pairs to ~14k distinct seeds.)
  uint64_t h = 0x243F6A8885A308D3ull;
  for (uint64_t v : values) {
    uint64_t state = h ^ v;
    h = util::SplitMix64(&state);
  }
  return h;
}

void PretrainOptions::ResolvePaths() {
  if (checkpoint.empty()) checkpoint = out + ".ckpt.h5";
  if (log_csv.empty()) log_csv = out + ".log.csv";
  if (steps_csv.empty()) steps_csv = out + ".steps.csv";
  if (curves_png.empty()) curves_png = out + ".curves.png";
}

nlohmann::json PretrainOptions::ToJson() const {
  return {
      {"architecture", architecture},
      {"out", out},
      {"checkpoint", checkpoint},
      {"log_csv", log_csv},
      {"steps_csv", steps_csv},
      {"curves_png", curves_png},
      {"target", PretrainTargetName(target)},
      {"cad_per_class", cad_per_class},
      {"view_bins", view_bins},
      {"elevation_bins", elevation_bins},
      {"theta_bins", theta_bins},
      {"cad_seed", cad_seed},
      {"render_size", render_size},
      {"supersample", supersample},
      {"uniform_fraction", uniform_fraction},
      {"occlusion_probability", occlusion_probability},
      {"truncation_probability", truncation_probability},
      {"backgrounds_dir", backgrounds_dir},
      {"context_padding", context_padding},
      {"box_shift", box_shift},
      {"box_scale", box_scale},
      {"flip_probability", flip_probability},
      {"render_threads", render_threads},
      {"epochs", epochs},
      {"images_per_epoch", images_per_epoch},
      {"val_images", val_images},
      {"batch_size", batch_size},
      {"optimizer", optimizer},
      {"learning_rate", learning_rate},
      {"schedule", schedule},
      {"dropout", dropout},
      {"warmup_steps", warmup_steps},
      {"momentum", momentum},
      {"weight_decay", weight_decay},
      {"seed", seed},
      {"checkpoint_every", checkpoint_every},
      {"log_every", log_every},
      {"max_steps", max_steps},
      {"show_progress", show_progress},
  };
}

const std::vector<std::string>& PretrainOptions::NonResultFields() {
  // Output paths, how the work is spread and recorded (every render has its
  // own seed stream, and a run resumed at any checkpoint equals an
  // uninterrupted one), and this invocation's step budget and display.
  static const std::vector<std::string> fields = {
      "out",        "checkpoint",     "log_csv",   "steps_csv",
      "curves_png", "render_threads", "log_every", "checkpoint_every",
      "max_steps",  "show_progress"};
  return fields;
}

util::OptionError PretrainOptions::Check() const {
  using Error = util::OptionError;
  auto in_unit = [](double v) { return std::isfinite(v) && v >= 0 && v <= 1; };
  if (architecture.empty()) return Error{"architecture", ": no file given"};
  if (out.empty()) return Error{"out", " is required (model file)"};
  if (view_bins < 1 || view_bins > 72)
    return Error{"view_bins",
                 " must be in [1, 72], got " + std::to_string(view_bins)};
  if (elevation_bins < 1 || elevation_bins > 36)
    return Error{"elevation_bins",
                 " must be in [1, 36], got " + std::to_string(elevation_bins)};
  if (theta_bins < 1 || theta_bins > 36)
    return Error{"theta_bins",
                 " must be in [1, 36], got " + std::to_string(theta_bins)};
  if (cad_per_class < 1 || cad_per_class > 100)
    return Error{"cad_per_class",
                 " must be in [1, 100], got " + std::to_string(cad_per_class)};
  if (render_size < 32 || render_size > 1024)
    return Error{"render_size",
                 " must be in [32, 1024], got " + std::to_string(render_size)};
  if (supersample < 1 || supersample > 4)
    return Error{"supersample",
                 " must be in [1, 4], got " + std::to_string(supersample)};
  if (!in_unit(uniform_fraction))
    return Error{"uniform_fraction",
                 " must be in [0, 1], got " + std::to_string(uniform_fraction)};
  if (!in_unit(occlusion_probability))
    return Error{
        "occlusion_probability",
        " must be in [0, 1], got " + std::to_string(occlusion_probability)};
  if (!in_unit(truncation_probability))
    return Error{
        "truncation_probability",
        " must be in [0, 1], got " + std::to_string(truncation_probability)};
  if (!in_unit(flip_probability))
    return Error{"flip_probability",
                 " must be in [0, 1], got " + std::to_string(flip_probability)};
  if (!(std::isfinite(context_padding) && context_padding >= 0 &&
        context_padding <= 1))
    return Error{"context_padding",
                 " must be in [0, 1], got " + std::to_string(context_padding)};
  if (!(std::isfinite(box_shift) && box_shift >= 0 && box_shift <= 0.5))
    return Error{"box_shift",
                 " must be in [0, 0.5], got " + std::to_string(box_shift)};
  if (!(std::isfinite(box_scale) && box_scale >= 0 && box_scale <= 1))
    return Error{"box_scale",
                 " must be in [0, 1], got " + std::to_string(box_scale)};
  if (render_threads < 1 || render_threads > 64)
    return Error{"render_threads",
                 " must be in [1, 64], got " + std::to_string(render_threads)};
  if (epochs < 1)
    return Error{"epochs", " must be >= 1, got " + std::to_string(epochs)};
  if (batch_size < 1 || batch_size > 4096)
    return Error{"batch_size",
                 " must be in [1, 4096], got " + std::to_string(batch_size)};
  if (images_per_epoch < batch_size || images_per_epoch % batch_size != 0)
    return Error{"images_per_epoch",
                 " must be a positive multiple of batch_size (" +
                     std::to_string(batch_size) + "), got " +
                     std::to_string(images_per_epoch)};
  if (val_images < eval::kNumCategories)
    return Error{"val_images", " must be >= 12 (one per category), got " +
                                   std::to_string(val_images)};
  if (optimizer != "sgd" && optimizer != "adam")
    return Error{"optimizer", " must be sgd or adam, got '" + optimizer + "'"};
  if (!(std::isfinite(learning_rate) && learning_rate > 0 &&
        learning_rate < 10))
    return Error{"learning_rate",
                 " must be in (0, 10), got " + std::to_string(learning_rate)};
  network::LearningRateSchedule parsed;
  std::string schedule_error;
  if (!network::LearningRateSchedule::Parse(schedule, learning_rate, &parsed,
                                            &schedule_error))
    return Error{"schedule", ": " + schedule_error};
  if (!(std::isfinite(dropout) && dropout < 1))
    return Error{"dropout",
                 " must be < 1 (negative: the architecture's), got " +
                     std::to_string(dropout)};
  if (warmup_steps < 0)
    return Error{"warmup_steps",
                 " must be >= 0, got " + std::to_string(warmup_steps)};
  if (!(std::isfinite(momentum) && momentum >= 0 && momentum < 1))
    return Error{"momentum",
                 " must be in [0, 1), got " + std::to_string(momentum)};
  if (!(std::isfinite(weight_decay) && weight_decay >= 0 && weight_decay < 1))
    return Error{"weight_decay",
                 " must be in [0, 1), got " + std::to_string(weight_decay)};
  if (checkpoint_every < 1)
    return Error{"checkpoint_every",
                 " must be >= 1, got " + std::to_string(checkpoint_every)};
  if (log_every < 1)
    return Error{"log_every",
                 " must be >= 1, got " + std::to_string(log_every)};
  if (max_steps < 0)
    return Error{"max_steps",
                 " must be >= 0, got " + std::to_string(max_steps)};
  return Error{};
}

bool PretrainArchitecture(const PretrainOptions& options,
                          network::ArchitectureSpec* spec, std::string* error) {
  network::ArchitectureSpec file_spec;
  if (!network::LoadArchitecture(options.architecture, &file_spec, error))
    return false;
  const network::Shape& input = file_spec.input_shape;
  if (input.rank() != 3 || input[0] != 3 || input[1] != input[2]) {
    *error = options.architecture + ": input must be [3, S, S] (a square " +
             "colour image), got " + input.ToString();
    return false;
  }
  if (file_spec.layers.empty() ||
      file_spec.layers.back().type != network::LayerType::kInnerProduct) {
    *error = options.architecture +
             ": the last layer must be an inner_product (the classifier)";
    return false;
  }
  nlohmann::json json = network::ArchitectureToJson(file_spec);
  // The classifier: one output per class, initialised N(0, 0.01^2) as
  // Caffe's VGG/AlexNet fc8 (Kaiming's variance would start the softmax far
  // from uniform: an initial loss of ~8 instead of ln 96 = 4.6).
  nlohmann::json& classifier = json["layers"].back();
  classifier["num_output"] = PretrainNumClasses(options);
  classifier["weight_init"] = {{"type", "gaussian"}, {"std", 0.01}};
  if (options.dropout >= 0) {
    for (auto& layer : json["layers"]) {
      if (layer["type"] == "dropout") layer["ratio"] = options.dropout;
    }
  }
  // Parsing again re-runs the validation and shape inference.
  return network::ParseArchitecture(json, options.architecture, spec, error);
}

bool Pretrain(const PretrainOptions& options_in, PretrainResult* result,
              std::string* error) {
  const auto run_start = Clock::now();
  PretrainOptions o = options_in;
  o.ResolvePaths();
  if (!util::OptionsValid(o.Check(), error)) return false;
  network::ArchitectureSpec spec;
  if (!PretrainArchitecture(o, &spec, error)) return false;
  const int side = spec.input_shape[1];
  const int num_classes = PretrainNumClasses(o);
  const nlohmann::json fingerprint = Fingerprint(o, spec);
  const std::string fingerprint_text = fingerprint.dump();
  *result = PretrainResult();
  result->num_classes = num_classes;

  try {
    PretrainRenderer renderer(o, side);
    if (!renderer.LoadBackgrounds(error)) return false;

    // The held-out set, rendered once; it also gives the preprocessing.
    HeldOutSet held_out;
    {
      const auto start = Clock::now();
      RenderHeldOut(renderer, o.seed, o.val_images, &held_out.crops,
                    &held_out.labels);
      if (o.show_progress) {
        std::fprintf(stderr, "pretrain: %d held-out renders in %.1fs\n",
                     o.val_images, SecondsSince(start));
      }
    }
    const network::Preprocessing preprocessing =
        MeasurePreprocessing(held_out.crops);
    result->mean = preprocessing.mean;
    result->scale = preprocessing.scale;

    network::Network net(spec);
    net.InitializeParameters(PretrainSeed({o.seed, pretrain_stream::kInit}));
    net.Reserve(o.batch_size);
    const std::unique_ptr<network::Optimizer> optimizer =
        MakeOptimizer(o, &net);

    PretrainState state;
    result->total_steps =
        static_cast<int64_t>(o.images_per_epoch / o.batch_size) * o.epochs;
    if (util::FileExists(o.checkpoint)) {
      if (!LoadCheckpoint(o.checkpoint, fingerprint, &net, optimizer.get(),
                          &state, error))
        return false;
      result->resumed = true;
      if (o.show_progress) {
        std::fprintf(stderr, "pretrain: resuming from %s at step %lld/%lld\n",
                     o.checkpoint.c_str(), static_cast<long long>(state.step),
                     static_cast<long long>(result->total_steps));
      }
    }

    TrainingLoop loop(o, renderer, preprocessing, held_out, fingerprint_text,
                      run_start, &net, optimizer.get(), &state);
    bool stopped = false;
    if (!loop.Run(&stopped, error)) return false;
    result->steps = state.step;
    result->epochs = state.epochs;
    result->step_log = state.step_log;
    result->seconds = SecondsSince(run_start);
    result->total_seconds = state.total_seconds + result->seconds;
    if (stopped) return true;  // the loop wrote the checkpoint

    if (!SaveTrainedModel(o, net, preprocessing, fingerprint_text, error))
      return false;
    PretrainState saved = state;
    saved.total_seconds = result->total_seconds;
    if (!WriteLogs(o, saved, error)) return false;
    std::remove(o.checkpoint.c_str());  // superseded by the model
    result->finished = true;
  } catch (const std::exception& e) {
    *error = e.what();
    return false;
  }
  return true;
}

bool EvaluatePretrainedNetwork(const PretrainOptions& options,
                               const network::Preprocessing& preprocessing,
                               int num_images, uint64_t seed,
                               network::Network* net,
                               PretrainEvaluation* result, std::string* error) {
  const network::Shape& input = net->input_shape();
  if (input.rank() != 3 || input[0] != 3 || input[1] != input[2]) {
    *error = "network input must be [3, S, S], got " + input.ToString();
    return false;
  }
  const int num_classes = PretrainNumClasses(options);
  if (net->output_shape() != network::Shape{num_classes}) {
    *error = "network output " + net->output_shape().ToString() +
             " does not match the " + PretrainTargetName(options.target) +
             " target's " + std::to_string(num_classes) + " classes";
    return false;
  }
  if (preprocessing.mean.size() != 3 || preprocessing.channel_order != "BGR") {
    *error = "preprocessing must have 3 means in BGR order";
    return false;
  }
  if (num_images < 1) {
    *error = "num_images must be >= 1";
    return false;
  }
  try {
    PretrainRenderer renderer(options, input[1]);
    if (!renderer.LoadBackgrounds(error)) return false;
    std::vector<cv::Mat> crops;
    std::vector<int> labels;
    RenderHeldOut(renderer, seed, num_images, &crops, &labels);
    network::Tensor buffer(
        network::Shape{std::min(num_images, 64), 3, input[1], input[2]});
    *result =
        EvaluateCrops(crops, labels, preprocessing, options, &buffer, net);
  } catch (const std::exception& e) {
    *error = e.what();
    return false;
  }
  return true;
}

}  // namespace posereg::train
