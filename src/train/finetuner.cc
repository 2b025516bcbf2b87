#include "src/train/finetuner.h"

#include <glog/logging.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <numeric>
#include <random>
#include <set>
#include <sstream>

#include "network/model_file.h"
#include "network/optimizer.h"
#include "src/augment/crop.h"
#include "src/data/dataset.h"
#include "src/data/pascal3d_types.h"
#include "src/eval/metrics.h"
#include "src/features/object_sampler.h"
#include "src/train/batch_norm_rescale.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"
#include "src/util/hdf5_file.h"
#include "src/util/options_fingerprint.h"
#include "src/util/progress.h"

namespace posereg::train {
namespace {

using cost_functions::RotationParam;
using cost_functions::RotationTarget;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// One object's two crops (direct, mirrored) and their labels, built once
// (a bin + delta head's targets with their pose bins).
struct Sample {
  cv::Mat crop[2];
  std::vector<RotationTarget> targets;  // direct, mirrored
  int head = 0;                         // index into the model's heads
  // One of the objects whose crops give the heads' BatchNorm statistics
  // (FinetuneOptions::statistics_split).
  bool for_statistics = true;
};

// The options' fingerprint (src/util/options_fingerprint.h) and the number
// of training crops, so that a checkpoint from other settings is not resumed.
std::string Fingerprint(const FinetuneOptions& o, int64_t samples) {
  nlohmann::json j = util::ResultFingerprint(o);
  j["samples"] = samples;
  return j.dump();
}

// A batch: sample indices of one head, whether each is mirrored and, with
// box jitter, its draws (shift x, shift y, log-scale) in [-1, 1].
struct Batch {
  int head = 0;
  std::vector<int> samples;
  std::vector<uint8_t> mirrored;
  std::vector<std::array<double, 3>> jitter;
};

// The epoch's batches; depends only on (seed, epoch). The jitter draws have
// their own stream: the batches and flips are the same with or without.
std::vector<Batch> MakeBatches(const std::vector<Sample>& samples,
                               int num_heads, int batch_size, bool flip,
                               bool jitter, uint64_t seed, int epoch) {
  std::mt19937_64 rng(seed * 1000003ULL + static_cast<uint64_t>(epoch));
  std::mt19937_64 jitter_rng(~(seed * 1000003ULL + uint64_t(epoch)));
  std::vector<std::vector<int>> by_head(num_heads);
  for (int i = 0; i < static_cast<int>(samples.size()); ++i)
    by_head[samples[i].head].push_back(i);
  std::vector<Batch> batches;
  for (int h = 0; h < num_heads; ++h) {
    std::shuffle(by_head[h].begin(), by_head[h].end(), rng);
    for (size_t begin = 0; begin < by_head[h].size(); begin += batch_size) {
      const size_t end = std::min(by_head[h].size(), begin + batch_size);
      if (end - begin < 2) break;  // BatchNorm needs two rows
      Batch b;
      b.head = h;
      b.samples.assign(by_head[h].begin() + begin, by_head[h].begin() + end);
      std::bernoulli_distribution coin(0.5);
      std::uniform_real_distribution<double> unit(-1, 1);
      for (size_t k = begin; k < end; ++k) {
        b.mirrored.push_back(flip && coin(rng));
        if (jitter) {
          b.jitter.push_back(
              {unit(jitter_rng), unit(jitter_rng), unit(jitter_rng)});
        }
      }
      batches.push_back(std::move(b));
    }
  }
  std::shuffle(batches.begin(), batches.end(), rng);
  return batches;
}

// The crop re-cut by the box jitter draws `u` (FinetuneOptions::box_shift).
void JitterCrop(const cv::Mat& crop, const std::array<double, 3>& u,
                double box_shift, double box_scale, cv::Mat* out) {
  const double side = crop.cols;
  augment::CropOptions options;
  options.output_size = crop.cols;
  options.context_padding = 0;
  options.resize = augment::ResizeMode::kWarp;
  options.border = augment::BorderMode::kReplicate;
  // Pixel centres run 0..S-1, so the crop's centre is (S - 1) / 2.
  const Eigen::Vector2d centre = Eigen::Vector2d::Constant((side - 1) / 2) +
                                 box_shift * side * Eigen::Vector2d(u[0], u[1]);
  const Eigen::Vector2d size =
      Eigen::Vector2d::Constant(side * std::exp(box_scale * u[2]));
  augment::ApplyCropWarp(crop, augment::CropWarpAt(centre, size, options),
                         options, out);
}

}  // namespace

template <typename T>
double WeightedHeadLoss(RotationParam param,
                        const cost_functions::HeadLoss& loss,
                        const network::TensorT<T>& poses,
                        const std::vector<RotationTarget>& targets,
                        const std::vector<double>& weights,
                        network::TensorT<T>* grad_poses) {
  const int n = poses.dim(0);
  const int m = cost_functions::NumOutputs(param);
  CHECK_EQ(poses.dim(1), m);
  CHECK_GE(static_cast<int>(targets.size()), n);
  CHECK_GE(static_cast<int>(weights.size()), n);
  double total = 0;
  for (int i = 0; i < n; ++i) {
    double o[cost_functions::kMaxOutputs], g[cost_functions::kMaxOutputs];
    for (int j = 0; j < m; ++j) o[j] = poses.data()[i * m + j];
    const double sample_loss = cost_functions::HeadSampleLoss(
        param, loss, o, targets[i], grad_poses ? g : nullptr);
    total += weights[i] * sample_loss;
    if (grad_poses) {
      for (int j = 0; j < m; ++j)
        grad_poses->data()[i * m + j] = static_cast<T>(weights[i] * g[j] / n);
    }
  }
  return total / n;
}

template double WeightedHeadLoss<float>(RotationParam,
                                        const cost_functions::HeadLoss&,
                                        const network::TensorT<float>&,
                                        const std::vector<RotationTarget>&,
                                        const std::vector<double>&,
                                        network::TensorT<float>*);
template double WeightedHeadLoss<double>(RotationParam,
                                         const cost_functions::HeadLoss&,
                                         const network::TensorT<double>&,
                                         const std::vector<RotationTarget>&,
                                         const std::vector<double>&,
                                         network::TensorT<double>*);

nlohmann::json FinetuneOptions::ToJson() const {
  return {
      {"dataset", dataset},
      {"split", split},
      {"filter", filter},
      {"class_ids", class_ids},
      {"model", model},
      {"heads", heads},
      {"out_dir", out_dir},
      {"context_padding", context_padding},
      {"epochs", epochs},
      {"batch_size", batch_size},
      {"optimizer", optimizer},
      {"learning_rate", learning_rate},
      {"loss", loss},
      {"schedule", schedule},
      {"feature_lr_scale", feature_lr_scale},
      {"head_lr_scale", head_lr_scale},
      {"statistics_max_objects", statistics_max_objects},
      {"statistics_split", statistics_split},
      {"refresh_head_statistics", refresh_head_statistics},
      {"one_standard_error", one_standard_error},
      {"momentum", momentum},
      {"weight_decay", weight_decay},
      {"rescale_heads", rescale_heads},
      {"flip", flip},
      {"box_shift", box_shift},
      {"box_scale", box_scale},
      {"seed", seed},
      {"max_objects", max_objects},
      {"max_epochs_this_run", max_epochs_this_run},
      {"show_progress", show_progress},
      {"val_split", val_split},
      {"keep_best", keep_best},
  };
}

const std::vector<std::string>& FinetuneOptions::NonResultFields() {
  // Where the outputs go, and this invocation's epoch budget and display.
  static const std::vector<std::string> fields = {
      "out_dir", "max_epochs_this_run", "show_progress"};
  return fields;
}

util::OptionError FinetuneOptions::Check() const {
  using Error = util::OptionError;
  if (dataset.empty()) return Error{"dataset", " is required"};
  if (model.empty())
    return Error{"model",
                 " is required (the feature model the heads were fitted on)"};
  if (heads.empty()) return Error{"heads", " is required (from posereg fit)"};
  if (out_dir.empty())
    return Error{"out_dir", " is required (output directory)"};
  data::SampleFilter f;
  if (!data::SampleFilterByName(filter, &f)) {
    return Error{"filter",
                 ": unknown value '" + filter + "' (viewpoint, paper, vk)"};
  }
  if (epochs < 1)
    return Error{"epochs", " must be >= 1, got " + std::to_string(epochs)};
  if (batch_size < 2)
    return Error{"batch_size", " must be >= 2 (BatchNorm), got " +
                                   std::to_string(batch_size)};
  if (optimizer != "sgd" && optimizer != "adam") {
    return Error{"optimizer",
                 ": unknown value '" + optimizer + "' (sgd, adam)"};
  }
  if (!(learning_rate > 0)) return Error{"learning_rate", " must be positive"};
  cost_functions::HeadLoss parsed_loss;
  std::string loss_error;
  if (!cost_functions::HeadLoss::Parse(loss, &parsed_loss, &loss_error))
    return Error{"loss", ": " + loss_error};
  if (parsed_loss.kind == cost_functions::HeadLoss::Kind::kMse)
    return Error{"loss",
                 ": mse is a warm start for fit, not a fine-tuning "
                 "loss (geodesic or log:<robust>[:<scale>])"};
  if (!(feature_lr_scale >= 0))
    return Error{"feature_lr_scale", " must be >= 0"};
  if (!(head_lr_scale >= 0)) return Error{"head_lr_scale", " must be >= 0"};
  if (feature_lr_scale == 0 && head_lr_scale == 0)
    return Error{"head_lr_scale",
                 " is 0 and so is feature_lr_scale: nothing would train"};
  if (!(context_padding >= 0)) return Error{"context_padding", " must be >= 0"};
  if (!(box_shift >= 0 && box_shift <= 0.5))
    return Error{"box_shift",
                 " must be in [0, 0.5], got " + std::to_string(box_shift)};
  if (!(box_scale >= 0 && box_scale <= 1))
    return Error{"box_scale",
                 " must be in [0, 1], got " + std::to_string(box_scale)};
  if (max_objects < 0) return Error{"max_objects", " must be >= 0"};
  if (statistics_max_objects < 0)
    return Error{"statistics_max_objects", " must be >= 0"};
  if (max_epochs_this_run < 0)
    return Error{"max_epochs_this_run", " must be >= 0"};
  network::LearningRateSchedule parsed_schedule;
  std::string why;
  if (!network::LearningRateSchedule::Parse(schedule, learning_rate,
                                            &parsed_schedule, &why)) {
    return Error{"schedule", ": " + why};
  }
  return Error{};
}

bool Finetune(const FinetuneOptions& o, FinetuneResult* result,
              std::string* error) {
  *result = FinetuneResult();
  if (!util::OptionsValid(o.Check(), error)) return false;
  try {
    // The training loss (Check() has parsed it); the reported losses are
    // geodesic.
    cost_functions::HeadLoss training_loss, geodesic;
    cost_functions::HeadLoss::Parse(o.loss, &training_loss, error);
    // Heads and the feature network cut at the heads' layer.
    HeadSet heads = LoadHeads(o.heads);
    if (training_loss.kind == cost_functions::HeadLoss::Kind::kLogRobust &&
        cost_functions::HasOwnTrainingLoss(heads.representation)) {
      *error = "finetune: --finetune_loss=" + o.loss +
               " needs a Log residual; " + o.heads + " holds " +
               cost_functions::RotationParamName(heads.representation) +
               " heads, which train with their own loss "
               "(--finetune_loss=geodesic)";
      return false;
    }
    network::ModelMetadata metadata;
    std::unique_ptr<network::Network> features =
        network::LoadModel(o.model, heads.feature_layer, error, &metadata);
    if (!features) return false;
    if (features->output_shape().NumElements() != heads.feature_dim) {
      *error = o.heads + ": heads take " + std::to_string(heads.feature_dim) +
               "-dimensional features, " + o.model + " gives " +
               std::to_string(features->output_shape().NumElements()) +
               " at layer " + heads.feature_layer;
      return false;
    }
    const network::Shape input = features->input_shape();
    if (input.rank() != 3 || input[0] != 3 || input[1] != input[2]) {
      *error = o.model + ": input shape must be [3, S, S] for image crops";
      return false;
    }
    const int side = input[1];

    // The model's heads, and the PASCAL class id -> head index map.
    std::vector<std::unique_ptr<network::Network>> head_nets;
    std::vector<std::string> head_names;
    // Bin + delta heads: each head's pose bins (empty for other heads).
    std::vector<cost_functions::PoseBinCentres> head_bins;
    std::map<int, int> head_of_class;
    for (size_t c = 0; c < heads.class_names.size(); ++c) {
      if (!heads.heads[c]) continue;
      const int class_id = data::Pascal3dClassId(heads.class_names[c]);
      if (class_id < 0) {
        *error = o.heads + ": class '" + heads.class_names[c] +
                 "' is not a PASCAL3D+ category";
        return false;
      }
      if (!o.class_ids.empty() &&
          std::find(o.class_ids.begin(), o.class_ids.end(), class_id) ==
              o.class_ids.end()) {
        continue;
      }
      head_of_class[class_id] = static_cast<int>(head_nets.size());
      head_names.push_back(heads.class_names[c]);
      head_bins.push_back(heads.PoseBinsOf(c)
                              ? *heads.PoseBinsOf(c)
                              : cost_functions::PoseBinCentres());
      head_nets.push_back(std::move(heads.heads[c]));
    }
    if (head_nets.empty()) {
      *error = o.heads + ": no head for the requested classes";
      return false;
    }

    // Objects and their crops.
    data::DatasetOptions dataset_options;
    for (const auto& [class_id, h] : head_of_class) {
      dataset_options.classes.push_back(data::Pascal3dClasses()[class_id]);
    }
    data::Dataset dataset;
    if (!data::LoadDataset(o.dataset, dataset_options, &dataset, error))
      return false;
    features::SamplingOptions sampling;
    sampling.mode = features::AugmentMode::kFlip;
    sampling.crop.output_size = side;
    sampling.crop.context_padding = o.context_padding;
    features::ObjectSampler sampler(sampling, nullptr);
    // The objects of a split expression (empty: the filter's splits).
    auto list_objects = [&](const std::string& split,
                            std::vector<data::ObjectSample>* objects) {
      data::SampleFilter filter;
      data::SampleFilterByName(o.filter, &filter);
      if (!split.empty()) filter.splits = {split};
      for (const auto& [class_id, h] : head_of_class)
        filter.class_ids.push_back(class_id);
      if (!data::ListSamples(dataset, filter, objects, error, nullptr,
                             /*drop_missing_splits=*/split.empty())) {
        *error = o.dataset + ": " + *error;
        return false;
      }
      return true;
    };
    // An object's identity across split expressions.
    auto object_key = [](const data::ObjectSample& object) {
      return object.image_path + "#" + std::to_string(object.object_index);
    };
    // The statistics split's objects (empty: every training object).
    std::set<std::string> statistics_keys;
    if (!o.statistics_split.empty()) {
      std::vector<data::ObjectSample> objects;
      if (!list_objects(o.statistics_split, &objects)) return false;
      for (const auto& object : objects)
        statistics_keys.insert(object_key(object));
      if (statistics_keys.empty()) {
        *error = o.dataset + ": statistics_split=" + o.statistics_split +
                 ": no objects of the heads' classes";
        return false;
      }
    }
    // The objects of a split expression and their two crops, made as
    // `posereg cache --augment=flip` makes them; with `mark_statistics`,
    // Sample::for_statistics says whether the object is one of
    // statistics_keys (all of which must be among them).
    auto load_samples = [&](const std::string& split, const std::string& what,
                            bool mark_statistics, std::vector<Sample>* out,
                            int64_t* skipped) {
      std::vector<data::ObjectSample> objects;
      if (!list_objects(split, &objects)) return false;
      if (o.max_objects > 0 &&
          static_cast<int>(objects.size()) > o.max_objects) {
        objects.resize(o.max_objects);
      }
      std::vector<bool> for_statistics(objects.size(), true);
      if (mark_statistics && !statistics_keys.empty()) {
        size_t found = 0;
        for (size_t i = 0; i < objects.size(); ++i) {
          for_statistics[i] = statistics_keys.count(object_key(objects[i])) > 0;
          found += for_statistics[i];
        }
        if (found < statistics_keys.size() && o.max_objects == 0) {
          *error = o.dataset + ": statistics_split=" + o.statistics_split +
                   ": " + std::to_string(statistics_keys.size() - found) +
                   " of its " + std::to_string(statistics_keys.size()) +
                   " objects are not in the training split (" +
                   (split.empty() ? o.filter + " filter's splits" : split) +
                   ")";
          return false;
        }
      }
      out->reserve(objects.size());
      util::Progress progress("finetune: cropping " + what,
                              static_cast<int64_t>(objects.size()));
      for (size_t i = 0; i < objects.size(); ++i) {
        features::SkipReason skip;
        progress.Add();
        if (!sampler.Load(objects[i], static_cast<int32_t>(i), &skip)) {
          ++*skipped;
          continue;
        }
        Sample s;
        s.head = head_of_class.at(objects[i].class_id);
        s.for_statistics = for_statistics[i];
        for (int k = 0; k < 2; ++k) {
          sampler.Render(k, &s.crop[k]);
          s.targets.emplace_back(sampler.label(k).rotation);
          if (!head_bins[s.head].empty())
            cost_functions::AssignPoseBin(head_bins[s.head], &s.targets[k]);
        }
        out->push_back(std::move(s));
      }
      progress.Finish();
      return true;
    };
    std::vector<Sample> samples;
    if (!load_samples(o.split, "training objects", /*mark_statistics=*/true,
                      &samples, &result->skipped)) {
      return false;
    }
    if (samples.size() < 2) {
      *error = o.dataset + ": fewer than 2 usable objects for fine-tuning (" +
               std::to_string(result->skipped) + " skipped)";
      return false;
    }
    std::vector<Sample> val_samples;
    if (!o.val_split.empty()) {
      int64_t val_skipped = 0;
      if (!load_samples(o.val_split, "validation objects",
                        /*mark_statistics=*/false, &val_samples,
                        &val_skipped)) {
        return false;
      }
      if (val_samples.empty()) {
        *error = o.dataset + ": val_split=" + o.val_split +
                 ": no usable objects of the heads' classes";
        return false;
      }
      result->num_val_samples = static_cast<int64_t>(val_samples.size());
    }
    result->num_samples = static_cast<int64_t>(samples.size());
    result->representation = heads.representation;
    const int num_heads = static_cast<int>(head_nets.size());
    // w_c = N / (C N_c) of a set of samples (see the header).
    auto class_weights = [num_heads](const std::vector<Sample>& set) {
      std::vector<int64_t> per_head(num_heads, 0);
      for (const Sample& s : set) ++per_head[s.head];
      int present = 0;
      for (int64_t n : per_head) present += n > 0;
      std::vector<double> weight(num_heads, 0.0);
      for (int h = 0; h < num_heads; ++h) {
        if (per_head[h] > 0) {
          weight[h] = static_cast<double>(set.size()) / (present * per_head[h]);
        }
      }
      return weight;
    };
    const std::vector<double> class_weight = class_weights(samples);
    const std::vector<double> val_class_weight = class_weights(val_samples);

    // The model and the optimiser: one group for the features, one per head
    // (only the batch's head is updated in a step: the others got no
    // gradient from it).
    std::vector<network::Network*> head_pointers;
    for (auto& h : head_nets) head_pointers.push_back(h.get());
    // The heads' BatchNorm statistics as fitted: with keep_best, epoch 0 is
    // the input exactly as given, so it is scored and written with these, not
    // with statistics recomputed over the fine-tuning set (which may hold
    // other images than the fit's cache and score differently).
    std::vector<std::vector<std::vector<float>>> input_head_buffers;
    for (network::Network* h : head_pointers) {
      input_head_buffers.emplace_back();
      for (const auto* b : h->buffers()) {
        input_head_buffers.back().emplace_back(
            b->value.data(), b->value.data() + b->value.size());
      }
    }
    auto restore_input_head_statistics = [&] {
      for (size_t h = 0; h < head_pointers.size(); ++h) {
        auto& buffers = head_pointers[h]->buffers();
        for (size_t k = 0; k < buffers.size(); ++k) {
          std::copy(input_head_buffers[h][k].begin(),
                    input_head_buffers[h][k].end(), buffers[k]->value.data());
        }
      }
    };
    network::Network* feature_net = features.get();
    network::PoseModel model(std::move(features), std::move(head_nets));
    const bool train_features = o.feature_lr_scale > 0;
    feature_net->SetTrainableUpTo(feature_net->spec().layers.back().name,
                                  train_features);
    const int batch = o.batch_size;
    model.Reserve(batch);
    // One optimiser for the features and one per head: a step updates the
    // features and the batch's head only (the other heads got no gradient
    // from it), and each head's Adam bias correction counts its own steps.
    auto make_optimizer = [&](network::ParameterGroup group) {
      std::unique_ptr<network::Optimizer> optimizer;
      if (o.optimizer == "adam") {
        optimizer = std::make_unique<network::Adam>(
            std::vector<network::ParameterGroup>{group},
            network::AdamOptions());
      } else {
        network::SgdOptions sgd;
        sgd.momentum = o.momentum;
        optimizer = std::make_unique<network::Sgd>(
            std::vector<network::ParameterGroup>{group}, sgd);
      }
      return optimizer;
    };
    std::unique_ptr<network::Optimizer> feature_optimizer =
        make_optimizer({"features", feature_net->parameters(),
                        o.feature_lr_scale, o.weight_decay, !train_features});
    std::vector<std::unique_ptr<network::Optimizer>> head_optimizers;
    for (int h = 0; h < num_heads; ++h) {
      head_optimizers.push_back(make_optimizer(
          {"head_" + head_names[h], head_pointers[h]->parameters(),
           o.head_lr_scale, o.weight_decay, o.head_lr_scale == 0}));
    }
    network::LearningRateSchedule schedule;
    network::LearningRateSchedule::Parse(o.schedule, o.learning_rate, &schedule,
                                         error);

    // Buffers reused by every step.
    const int64_t crop_floats = 3LL * side * side;
    network::Tensor images(network::Shape{batch, 3, side, side});
    cv::Mat jittered;  // reused: one box-jittered training crop
    std::vector<int> class_ids(batch);
    std::vector<RotationTarget> targets;
    targets.reserve(batch);
    std::vector<double> weights(batch);
    network::Tensor grad(network::Shape{batch, model.output_dim()});
    // A head's pose bins (null: none).
    auto bins_of = [&](int head) {
      return head_bins[head].empty() ? nullptr : &head_bins[head];
    };

    // Mean weighted loss over a set (direct crops), inference mode; with
    // mederr, also the mean over its categories of their MedErr (degrees),
    // and with errors_out the errors themselves ([head][object in order]).
    auto evaluate = [&](const std::vector<Sample>& set,
                        const std::vector<double>& set_weight, double* mederr,
                        std::vector<std::vector<double>>* errors_out =
                            nullptr) {
      model.SetTraining(false);
      double total = 0;
      std::vector<std::vector<double>> errors(num_heads);
      const int m = cost_functions::NumOutputs(heads.representation);
      for (size_t begin = 0; begin < set.size(); begin += batch) {
        const int rows =
            static_cast<int>(std::min<size_t>(batch, set.size() - begin));
        targets.clear();
        for (int r = 0; r < rows; ++r) {
          const Sample& s = set[begin + r];
          features::NormalizeCrop(s.crop[0], metadata.preprocessing,
                                  images.data() + r * crop_floats);
          class_ids[r] = s.head;
          targets.push_back(s.targets[0]);
          weights[r] = set_weight[s.head];
        }
        const network::Tensor view =
            images.ViewAs(network::Shape{rows, 3, side, side});
        const network::Tensor& poses = model.Forward(view, class_ids.data());
        total +=
            rows * WeightedHeadLoss<float>(heads.representation, geodesic,
                                           poses, targets, weights, nullptr);
        if (!mederr) continue;
        for (int r = 0; r < rows; ++r) {
          double out[cost_functions::kMaxOutputs];
          for (int j = 0; j < m; ++j) out[j] = poses.data()[r * m + j];
          errors[set[begin + r].head].push_back(eval::GeodesicErrorDegrees(
              cost_functions::OutputToRotation(heads.representation, out,
                                               bins_of(set[begin + r].head)),
              set[begin + r].targets[0].rotation));
        }
      }
      if (mederr) {
        *mederr = eval::MeanMedianError(errors);
        if (!std::isfinite(*mederr)) *mederr = -1;
      }
      if (errors_out) *errors_out = std::move(errors);
      return total / set.size();
    };
    auto evaluate_loss = [&]() {
      return evaluate(samples, class_weight, nullptr);
    };

    // The heads' BatchNorm statistics: the population statistics of their
    // training crops' features at the current feature weights; with flip
    // augmentation the population holds every crop and its mirror image (as
    // the flip-augmented cache the heads were fitted on does: with the direct
    // crops alone the fitted heads' loss doubled before any step).
    const int crops_per_sample = o.flip ? 2 : 1;
    // One buffer for every head's features, reused across recomputations
    // (fresh memory is slow to touch on this machine).
    std::vector<float> head_features;
    auto recompute_head_statistics = [&]() {
      if (!o.refresh_head_statistics) return;  // fixed: the fit's statistics
      model.SetTraining(false);
      const int64_t feature_dim = heads.feature_dim;
      for (int h = 0; h < num_heads; ++h) {
        std::vector<int> objects;
        for (int i = 0; i < static_cast<int>(samples.size()); ++i) {
          if (samples[i].head == h && samples[i].for_statistics)
            objects.push_back(i);
        }
        // At most statistics_max_objects of them, evenly spaced over the
        // set (the split's parts in order): each recomputation is a
        // forward pass over these crops.
        const int64_t cap = o.statistics_max_objects;
        const int64_t n = static_cast<int64_t>(objects.size());
        const int64_t used = cap > 0 ? std::min(cap, n) : n;
        // (sample, crop) pairs of head h.
        std::vector<std::pair<int, int>> mine;
        for (int64_t j = 0; j < used; ++j) {
          const int i = objects[j * n / used];
          for (int k = 0; k < crops_per_sample; ++k) mine.emplace_back(i, k);
        }
        if (mine.empty()) continue;
        head_features.resize(mine.size() * feature_dim);
        for (size_t begin = 0; begin < mine.size(); begin += batch) {
          const int rows =
              static_cast<int>(std::min<size_t>(batch, mine.size() - begin));
          for (int r = 0; r < rows; ++r) {
            const auto [sample, k] = mine[begin + r];
            features::NormalizeCrop(samples[sample].crop[k],
                                    metadata.preprocessing,
                                    images.data() + r * crop_floats);
          }
          const network::Tensor& f = feature_net->Forward(
              images.ViewAs(network::Shape{rows, 3, side, side}));
          std::copy_n(f.data(), rows * feature_dim,
                      head_features.data() + begin * feature_dim);
        }
        RecomputeBatchNormStatistics(head_pointers[h], head_features.data(),
                                     static_cast<int64_t>(mine.size()));
      }
    };

    // Best-epoch selection on the validation objects: the weights of the
    // best epoch so far (feature network, then each head), kept in memory
    // and in the checkpoint.
    const bool validate = !val_samples.empty();
    std::vector<network::Network*> all_networks = {feature_net};
    for (network::Network* h : head_pointers) all_networks.push_back(h);
    std::vector<std::vector<float>> best_weights(all_networks.size());
    double best_val = std::numeric_limits<double>::infinity();
    int best_epoch = -1;
    // The best epoch's validation errors ([head][object]), for the paired
    // comparison of one_standard_error (empty: compare MedErr alone).
    std::vector<std::vector<double>> best_errors;
    auto snapshot = [&](int epoch, double val_mederr) {
      best_val = val_mederr;
      best_epoch = epoch;
      for (size_t i = 0; i < all_networks.size(); ++i) {
        const auto& p = all_networks[i]->flat_parameters();
        best_weights[i].assign(p.data(), p.data() + p.size());
      }
    };
    // True while the heads' statistics are those of the current weights
    // (validation refreshes them; the next epoch then need not).
    bool statistics_current = false;
    // Scores the current weights on the validation objects (the heads'
    // statistics refreshed first, as inference uses them).
    auto validate_now = [&](FinetuneEpoch* record,
                            std::vector<std::vector<double>>* errors) {
      if (!statistics_current) recompute_head_statistics();
      statistics_current = true;
      double mederr = -1;
      const double loss =
          evaluate(val_samples, val_class_weight, &mederr, errors);
      if (record) {
        record->val_loss = loss;
        record->val_mederr_deg = mederr;
      } else {
        result->initial_val_loss = loss;
        result->initial_val_mederr_deg = mederr;
      }
      return mederr;
    };

    // Resume.
    std::string error_text;
    if (!util::MakeDirectories(o.out_dir, &error_text)) {
      *error = error_text;
      return false;
    }
    const std::string checkpoint = o.out_dir + "/finetune.ckpt.h5";
    const std::string fingerprint = Fingerprint(o, result->num_samples);
    int first_epoch = 0;
    if (util::FileExists(checkpoint)) {
      util::HdfFile file(checkpoint, util::HdfFile::Mode::kRead);
      if (file.HasAttribute("/", "fingerprint") &&
          file.GetStringAttribute("/", "fingerprint") == fingerprint) {
        if (!network::LoadNetworkWeights(file, "/features", feature_net, error))
          return false;
        for (int h = 0; h < num_heads; ++h) {
          if (!network::LoadNetworkWeights(file, "/heads/" + head_names[h],
                                           head_pointers[h], error)) {
            return false;
          }
        }
        if (!network::LoadOptimizerState(file, "/optimizer/features",
                                         feature_optimizer.get(), error)) {
          return false;
        }
        for (int h = 0; h < num_heads; ++h) {
          if (!network::LoadOptimizerState(file,
                                           "/optimizer/heads/" + head_names[h],
                                           head_optimizers[h].get(), error)) {
            return false;
          }
        }
        first_epoch =
            static_cast<int>(file.GetIntAttribute("/", "epochs_done"));
        result->initial_loss = file.GetDoubleAttribute("/", "initial_loss");
        if (validate && file.HasAttribute("/", "best_epoch")) {
          best_epoch =
              static_cast<int>(file.GetIntAttribute("/", "best_epoch"));
          best_val = file.GetDoubleAttribute("/", "best_val_mederr_deg");
          result->initial_val_loss =
              file.GetDoubleAttribute("/", "initial_val_loss");
          result->initial_val_mederr_deg =
              file.GetDoubleAttribute("/", "initial_val_mederr_deg");
          for (size_t i = 0; i < all_networks.size(); ++i) {
            best_weights[i] =
                file.ReadFloat("/best/" + std::to_string(i), nullptr);
          }
          // All heads' errors or none (then MedErr alone decides).
          best_errors.assign(num_heads, {});
          for (int h = 0; h < num_heads && !best_errors.empty(); ++h) {
            const std::string name = "/best_val_errors/" + std::to_string(h);
            if (file.Exists(name)) {
              best_errors[h] = file.ReadDouble(name, nullptr);
            } else {
              best_errors.clear();
            }
          }
        }
        result->resumed = true;
        LOG(INFO) << "finetune: resuming after epoch " << first_epoch
                  << " from " << checkpoint;
      } else {
        LOG(WARNING) << checkpoint
                     << " is from other settings; starting afresh";
      }
    }
    if (!result->resumed) {
      if (validate) {
        // Epoch 0: the input heads with their own statistics.
        statistics_current = true;
        snapshot(0, validate_now(nullptr, &best_errors));
        statistics_current = false;
      }
      if (o.rescale_heads) {
        recompute_head_statistics();
        int channels = 0;
        for (network::Network* h : head_pointers)
          channels += RescaleBatchNormInputsToUnitVariance(h);
        LOG(INFO) << "finetune: rescaled " << channels
                  << " BatchNorm input channels of the heads to unit variance";
        // The rescale keeps the statistics those of the current weights.
        statistics_current = true;
      }
      result->initial_loss = evaluate_loss();
    }

    int epochs_this_run = 0;
    for (int epoch = first_epoch; epoch < o.epochs; ++epoch) {
      if (o.max_epochs_this_run > 0 && epochs_this_run >= o.max_epochs_this_run)
        break;
      if (o.stop_requested && o.stop_requested->load()) break;
      const Clock::time_point start = Clock::now();
      const std::vector<Batch> batches =
          MakeBatches(samples, num_heads, batch, o.flip,
                      o.box_shift > 0 || o.box_scale > 0, o.seed, epoch);
      const double lr = schedule.At(epoch);
      // The heads' BatchNorm runs on population statistics refreshed at
      // every epoch (inference mode, "frozen BN"), not on the statistics of
      // each small batch: the heads were fitted with full-batch statistics,
      // and a batch of a few samples would change their outputs far more
      // than the features change in an epoch.
      if (!statistics_current) recompute_head_statistics();
      statistics_current = false;  // the steps below change the weights
      model.SetTraining(true);
      for (int h = 0; h < num_heads; ++h) head_pointers[h]->SetTraining(false);
      double epoch_loss = 0;
      int64_t seen = 0;
      util::Progress progress("finetune: epoch " + std::to_string(epoch + 1) +
                                  "/" + std::to_string(o.epochs),
                              static_cast<int64_t>(samples.size()));
      for (size_t b = 0; b < batches.size(); ++b) {
        const Batch& bt = batches[b];
        const int rows = static_cast<int>(bt.samples.size());
        targets.clear();
        for (int r = 0; r < rows; ++r) {
          const Sample& s = samples[bt.samples[r]];
          const int k = bt.mirrored[r] ? 1 : 0;
          const cv::Mat* crop = &s.crop[k];
          if (!bt.jitter.empty()) {
            JitterCrop(*crop, bt.jitter[r], o.box_shift, o.box_scale,
                       &jittered);
            crop = &jittered;
          }
          features::NormalizeCrop(*crop, metadata.preprocessing,
                                  images.data() + r * crop_floats);
          class_ids[r] = s.head;
          targets.push_back(s.targets[k]);
          weights[r] = class_weight[s.head];
        }
        // Dropout masks depend only on (seed, epoch, batch): resumable.
        feature_net->SetSeed(o.seed * 7919ULL + epoch * 1000003ULL + b);
        const network::Tensor view =
            images.ViewAs(network::Shape{rows, 3, side, side});
        const network::Tensor& poses = model.Forward(view, class_ids.data());
        network::Tensor grad_view =
            grad.ViewAs(network::Shape{rows, model.output_dim()});
        const double loss =
            WeightedHeadLoss<float>(heads.representation, training_loss, poses,
                                    targets, weights, &grad_view);
        if (!std::isfinite(loss)) {
          *error = "finetune: the training loss became " +
                   std::to_string(loss) + " in epoch " +
                   std::to_string(epoch + 1) +
                   " (diverged: lower learning_rate)";
          return false;
        }
        model.Backward(grad_view);
        if (train_features) feature_optimizer->Step(lr);
        head_optimizers[bt.head]->Step(lr);
        epoch_loss += loss * rows;
        seen += rows;
        progress.Add(rows);
      }
      progress.Finish();
      FinetuneEpoch record;
      record.epoch = epoch + 1;
      record.learning_rate = lr;
      record.train_loss = epoch_loss / std::max<int64_t>(seen, 1);
      record.seconds = Seconds(start);
      record.images_per_second = seen / std::max(record.seconds, 1e-9);
      if (validate) {
        std::vector<std::vector<double>> errors;
        const double mederr = validate_now(&record, &errors);
        bool better = mederr < best_val;
        std::string margin;
        if (better && o.one_standard_error && !best_errors.empty()) {
          const eval::PairedImprovement gain =
              eval::PairedMedianErrorImprovement(best_errors, errors);
          better = gain.improvement > gain.standard_error;
          std::ostringstream text;
          text << "; " << gain.improvement << " deg better than epoch "
               << best_epoch << ", one standard error " << gain.standard_error
               << (better ? "" : ": within it, not kept");
          margin = text.str();
        }
        if (better) {
          snapshot(epoch + 1, mederr);
          best_errors = std::move(errors);
        }
        LOG(INFO) << "finetune: epoch " << epoch + 1 << " validation MedErr "
                  << mederr << " deg (best " << best_val << " at epoch "
                  << best_epoch << margin << ")";
      }
      result->epochs.push_back(record);
      ++epochs_this_run;
      // Checkpoint.
      const std::string tmp = util::TemporaryPathFor(checkpoint);
      {
        util::HdfFile file(tmp, util::HdfFile::Mode::kCreate);
        network::SaveNetwork(file, "/features", *feature_net);
        for (int h = 0; h < num_heads; ++h) {
          network::SaveNetwork(file, "/heads/" + head_names[h],
                               *head_pointers[h]);
        }
        if (!network::SaveOptimizerState(file, "/optimizer/features",
                                         *feature_optimizer, error)) {
          return false;
        }
        for (int h = 0; h < num_heads; ++h) {
          if (!network::SaveOptimizerState(file,
                                           "/optimizer/heads/" + head_names[h],
                                           *head_optimizers[h], error)) {
            return false;
          }
        }
        file.SetAttribute("/", "fingerprint", fingerprint);
        file.SetAttribute("/", "epochs_done", static_cast<int64_t>(epoch + 1));
        file.SetAttribute("/", "initial_loss", result->initial_loss);
        if (validate) {
          file.SetAttribute("/", "best_epoch",
                            static_cast<int64_t>(best_epoch));
          file.SetAttribute("/", "best_val_mederr_deg", best_val);
          file.SetAttribute("/", "initial_val_loss", result->initial_val_loss);
          file.SetAttribute("/", "initial_val_mederr_deg",
                            result->initial_val_mederr_deg);
          for (size_t i = 0; i < all_networks.size(); ++i) {
            file.Write("/best/" + std::to_string(i),
                       {static_cast<int64_t>(best_weights[i].size())},
                       best_weights[i].data());
          }
          for (size_t h = 0; h < best_errors.size(); ++h) {
            file.Write("/best_val_errors/" + std::to_string(h),
                       {static_cast<int64_t>(best_errors[h].size())},
                       best_errors[h].data());
          }
        }
      }
      if (!util::CommitTemporary(tmp, checkpoint, &error_text)) {
        *error = error_text;
        return false;
      }
      LOG(INFO) << "finetune: epoch " << epoch + 1 << " loss "
                << record.train_loss << " rad, " << record.images_per_second
                << " images/s";
      if (epoch + 1 < o.epochs && o.max_epochs_this_run > 0 &&
          epochs_this_run >= o.max_epochs_this_run) {
        return true;  // time-boxed: resumable, not finished
      }
    }
    if (static_cast<int>(result->epochs.size()) + first_epoch < o.epochs)
      return true;

    result->kept_epoch = o.epochs;
    if (validate && o.keep_best && best_epoch >= 0 && best_epoch != o.epochs) {
      for (size_t i = 0; i < all_networks.size(); ++i) {
        std::copy(best_weights[i].begin(), best_weights[i].end(),
                  all_networks[i]->flat_parameters().data());
      }
      result->kept_epoch = best_epoch;
      LOG(INFO) << "finetune: keeping epoch " << best_epoch
                << " (best validation MedErr " << best_val << " deg)";
      statistics_current = best_epoch == 0;
      if (best_epoch == 0) restore_input_head_statistics();
    }
    if (!statistics_current) recompute_head_statistics();
    result->final_loss = evaluate_loss();

    // Outputs.
    result->model_path = o.out_dir + "/model.h5";
    result->heads_path = o.out_dir + "/heads.h5";
    network::ModelMetadata out_metadata = metadata;
    out_metadata.source = "posereg finetune of " + o.model + " with heads " +
                          o.heads + ", settings " + fingerprint;
    if (!network::SaveModel(result->model_path, *feature_net, out_metadata,
                            error))
      return false;
    HeadSet description;
    description.representation = heads.representation;
    description.class_names = head_names;
    description.pose_bins = head_bins;
    description.feature_layer = heads.feature_layer;
    description.feature_model = result->model_path;
    description.feature_dim = heads.feature_dim;
    // The settings the model's source names too.
    description.options = nlohmann::json::parse(fingerprint);
    SaveHeads(result->heads_path, description, head_pointers);
    result->finished = true;
    return true;
  } catch (const std::exception& e) {
    *error = std::string("finetune: ") + e.what();
    return false;
  }
}

}  // namespace posereg::train
