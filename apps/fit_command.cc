// posereg fit: one pose head per category on a feature cache.
#include "apps/fit_command.h"

#include <glog/logging.h>

#include <cstdio>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/features/feature_cache.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {
namespace {

// "a,b,c" of non-negative numbers: the first into *value, all of them into
// *candidates when there are several (a weight-decay grid).
bool ParseWeightDecay(const std::string& text, double* value,
                      std::vector<double>* candidates, std::string* error) {
  std::vector<double> values;
  if (!ParseNumberList(text, &values, error)) return false;
  for (const double v : values) {
    if (!(v >= 0)) {
      *error = "'" + ShowNumberList({v}) + "' is not a non-negative number";
      return false;
    }
  }
  if (values.empty()) {
    *error = "empty";
    return false;
  }
  *value = values.front();
  candidates->clear();
  if (values.size() > 1) *candidates = values;
  return true;
}

}  // namespace

void AddRepresentationFlag(FlagTable* flags, train::FitOptions* fit) {
  AddEnumFlag(flags, "representation", &fit->representation,
              cost_functions::ParseRotationParam,
              cost_functions::RotationParamName,
              cost_functions::RotationParamNames(),
              "axis_angle (FC 3, pi*tanh), quaternion (FC 4, L2 norm), 6d "
              "(FC 6, Gram-Schmidt), svd (FC 9, nearest rotation), the "
              "classifications bins24 / bins360 (FC 3 x B: azimuth, "
              "elevation, theta bins, softmax cross-entropy), or "
              "matrix_fisher (FC 9: a matrix Fisher distribution, "
              "negative log-likelihood; predicts its mode)");
}

void AddHiddenFlag(FlagTable* flags, train::FitOptions* fit) {
  train::FitOptions& o = *fit;
  flags->AddCustom("hidden",
                   {"string",
                    [&o](const std::string& text, std::string* error) {
                      return train::ParseHiddenSizes(text, &o.hidden, error);
                    },
                    [&o] {
                      std::string text;
                      for (int h : o.hidden)
                        text += (text.empty() ? "" : ",") + std::to_string(h);
                      return text.empty() ? std::string("none") : text;
                    }},
                   "Hidden layer sizes of the head, comma separated");
}

void FitCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "cache", &cache);
  AddSharedFlag(flags, "val_cache", &val_cache);
  AddSharedFlag(flags, "out", &out);
  train::FitOptions& o = fit;
  AddRepresentationFlag(flags, &o);
  AddEnumFlag(flags, "solver", &o.solver, train::ParseSolver, train::SolverName,
              "ceres_lbfgs, ceres_lm, adam, sgd",
              "ceres_lbfgs | ceres_lm | adam | sgd");
  AddHiddenFlag(flags, &o);
  flags->AddCustom(
      "loss",
      {"string",
       [&o](const std::string& text, std::string* error) {
         return cost_functions::HeadLoss::Parse(text, &o.stage2_loss, error);
       },
       [&o] { return o.stage2_loss.ToString(); }},
      "Stage-2 loss: geodesic (the paper's d_A / d_Q), mse, or "
      "log[:none|angle|huber|cauchy|softlone[:scale]] (robust Log residual; "
      "log:angle is the paper's sum of angles)");
  flags->Add("mse_warm_start", &o.stage1, "Stage 1: minimise the MSE first");
  flags->Add("init_from_mean", &o.init_from_mean,
             "Start each head at its category's robust mean rotation");
  flags->Add("stage1_epochs", &o.stage1_epochs,
             "adam/sgd: epochs of stage 1 (MSE)");
  flags->Add("stage2_epochs", &o.stage2_epochs, "adam/sgd: epochs of stage 2");
  flags->Add("batch_size", &o.batch_size, "adam/sgd: mini-batch size");
  flags->Add("learning_rate", &o.learning_rate, "adam/sgd: base learning rate");
  flags->Add("schedule", &o.schedule,
             "adam/sgd: constant | inverse (lr/(1+epoch)) | step:<n>:<gamma>");
  flags->Add("momentum", &o.momentum, "sgd: momentum");
  flags->Add("shuffle", &o.shuffle,
             "adam/sgd: a new row order every epoch (false: cache order, for "
             "parity checks)");
  flags->AddCustom(
      "weight_decay",
      {"string",
       [&o](const std::string& text, std::string* error) {
         return ParseWeightDecay(text, &o.weight_decay,
                                 &o.weight_decay_candidates, error);
       },
       [&o] {
         return o.weight_decay_candidates.empty()
                    ? ShowNumberList({o.weight_decay})
                    : ShowNumberList(o.weight_decay_candidates);
       }},
      "Every solver: L2 (Tikhonov) term lambda/2 |W|^2 on the head's weight "
      "matrices (Ceres: in the objective; adam/sgd: weight decay). A list "
      "(e.g. 1,3,10) with a validation set: each category keeps the value "
      "with the best validation MedErr");
  flags->Add("select_best", &o.select_best,
             "Keep the iterate with the best validation MedErr, not the last");
  flags->Add("patience", &o.patience,
             "Stop a stage after this many validations (log rows) without a "
             "new best validation MedErr (0: never)");
  flags->Add("holdout_fraction", &o.holdout_fraction,
             "Without --val_cache: fraction of each category's training "
             "objects (by /source_index) held out for validation (0: none)");
  flags->Add("calibrate_concentration", &o.calibrate_concentration,
             "matrix_fisher heads with validation rows: scale the kept "
             "head's concentration to minimise the validation negative "
             "log-likelihood (the mode is unchanged)");
  flags->Add("stage1_iterations", &o.stage1_iterations,
             "ceres: iterations of stage 1 (MSE)");
  flags->Add("stage2_iterations", &o.stage2_iterations,
             "ceres_lbfgs: iterations of stage 2");
  flags->Add("line_search", &o.line_search_direction,
             "ceres_lbfgs: lbfgs | bfgs | ncg | steepest");
  flags->Add("lm_rounds", &o.lm_rounds,
             "ceres_lm: rounds of (LM on the output layer, L-BFGS on all)");
  flags->Add("lm_iterations", &o.lm_iterations,
             "ceres_lm: LM iterations per round");
  flags->Add("lm_lbfgs_iterations", &o.lm_lbfgs_iterations,
             "ceres_lm: L-BFGS iterations per round");
  flags->Add("chunk_size", &o.chunk_size,
             "ceres: samples per forward/backward chunk");
  flags->Add("log_csv", &o.log_csv,
             "Per-iteration log CSV (default: <out>.log.csv)");
  flags->Add("checkpoint_dir", &o.checkpoint_dir,
             "Checkpoints (default: <out>.ckpt): finished heads, and the "
             "unfinished head's state after every epoch / L-BFGS segment / LM "
             "solve; rerun the same command to resume");
  flags->Add("lbfgs_segment", &o.lbfgs_segment_iterations,
             "ceres: L-BFGS runs in segments of this many iterations "
             "(checkpoint boundaries)");
  flags->Add("log_every", &o.log_every, "Log every n-th iteration / epoch");
  flags->Add("max_seconds_per_head", &o.max_wall_seconds,
             "Stop a head's training after this many seconds (0: no limit)");
  AddSharedFlag(flags, "seed", &o.seed);
  flags->SetsField("mse_warm_start", "stage1");
  flags->SetsField("loss", "stage2_loss");
  flags->SetsField("weight_decay", "weight_decay_candidates");
  flags->SetsField("line_search", "line_search_direction");
  flags->SetsField("lbfgs_segment", "lbfgs_segment_iterations");
  flags->SetsField("max_seconds_per_head", "max_wall_seconds");
}

std::string FitCommandOptions::Check() const {
  if (cache.empty()) return "--cache is required";
  if (out.empty()) return "--out is required";
  return FlagsExplain(*this, Resolved().Check());
}

train::FitOptions FitCommandOptions::Resolved() const {
  train::FitOptions o = fit;
  if (o.log_csv.empty()) o.log_csv = out + ".log.csv";
  if (o.checkpoint_dir.empty()) o.checkpoint_dir = out + ".ckpt";
  return o;
}

namespace {

int RunFit(int argc, char** argv) {
  FitCommandOptions options;
  if (const int status =
          ParseAndCheckCommandOptions("fit", argc, argv, &options))
    return status;
  const train::FitOptions o = options.Resolved();
  const std::string& cache = options.cache;
  const std::string& val_cache = options.val_cache;
  const std::string& out = options.out;
  try {
    // --cache=A.h5,B.h5 trains on the samples of both (e.g. augmented real
    // images plus rendered ones, as the paper's "both").
    std::vector<std::string> cache_paths;
    std::vector<features::FeatureCache> parts;
    for (size_t begin = 0; begin <= cache.size();) {
      size_t end = cache.find(',', begin);
      if (end == std::string::npos) end = cache.size();
      const std::string path = cache.substr(begin, end - begin);
      if (path.empty())
        return Fail("fit: --cache: empty file name in '" + cache + "'");
      cache_paths.push_back(path);
      parts.push_back(features::ReadFeatureCache(path));
      begin = end + 1;
    }
    const features::FeatureCache train =
        features::ConcatenateCaches(cache_paths, std::move(parts));
    features::FeatureCache val;
    if (!val_cache.empty()) val = features::ReadFeatureCache(val_cache);
    train::HeadSet heads;
    const auto results = train::FitAllHeads(
        o, train, val_cache.empty() ? nullptr : &val, &heads);
    if (results.empty())
      return Fail("fit: " + cache + ": no class has training samples");
    train::SaveHeads(out, heads);
    std::printf(
        "| class | train | val | val MedErr (deg) | val Acc@pi/6 | seconds "
        "| kept | stop |\n");
    std::printf("|---|---:|---:|---:|---:|---:|---|---|\n");
    for (const auto& r : results) {
      const std::string kept =
          r.selected_stage.empty()
              ? r.selection
              : r.selection + " (" + r.selected_stage + " iteration " +
                    std::to_string(r.selected_iteration) + ")";
      std::printf(
          "| %s | %lld | %lld | %s | %s | %.1f | %s | %s |\n",
          r.class_name.c_str(), static_cast<long long>(r.num_train),
          static_cast<long long>(r.num_val),
          r.val_mederr_deg >= 0 ? std::to_string(r.val_mederr_deg).c_str()
                                : "-",
          r.val_acc_pi6 >= 0 ? std::to_string(r.val_acc_pi6).c_str() : "-",
          r.wall_seconds, kept.c_str(), r.stop_reason.c_str());
    }
    std::printf("heads written to %s; per-iteration log %s\n", out.c_str(),
                o.log_csv.c_str());
  } catch (const std::exception& e) {
    return Fail(std::string("fit: ") + e.what());
  }
  return 0;
}

}  // namespace

POSEREG_COMMAND(40, "fit",
                "Train one pose head per category on a feature cache",
                "posereg fit --cache=TRAIN.h5[,MORE.h5] [--val_cache=VAL.h5] "
                "--solver=ceres_lbfgs "
                "--representation=axis_angle --out=HEADS.h5",
                RunFit);

}  // namespace posereg::apps
