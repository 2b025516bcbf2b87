// posereg fit: one pose head per category on a feature cache.
#include <gflags/gflags.h>
#include <glog/logging.h>

#include <cstdio>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/features/feature_cache.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"

DEFINE_string(representation, "axis_angle",
              "axis_angle (FC 3, pi*tanh) or quaternion (FC 4, L2 norm)");
DEFINE_string(solver, "ceres_lbfgs", "ceres_lbfgs | ceres_lm | adam | sgd");
DEFINE_string(hidden, "4096,500",
              "Hidden layer sizes of the head, comma separated");
DEFINE_string(
    loss, "geodesic",
    "Stage-2 loss: geodesic (the paper's d_A / d_Q), mse, or "
    "log[:none|angle|huber|cauchy|softlone[:scale]] (robust Log residual; "
    "log:angle is the paper's sum of angles)");
DEFINE_bool(mse_warm_start, true, "Stage 1: minimise the MSE first");
DEFINE_bool(init_from_mean, true,
            "Start each head at its category's robust mean rotation");
DEFINE_int32(stage1_epochs, 10, "adam/sgd: epochs of stage 1 (MSE)");
DEFINE_int32(stage2_epochs, 10, "adam/sgd: epochs of stage 2");
DEFINE_int32(batch_size, 64, "adam/sgd: mini-batch size");
DEFINE_double(learning_rate, 1e-3, "adam/sgd: base learning rate");
DEFINE_string(schedule, "inverse",
              "adam/sgd: constant | inverse (lr/(1+epoch)) | step:<n>:<gamma>");
DEFINE_double(momentum, 0.9, "sgd: momentum");
DEFINE_string(weight_decay, "0",
              "Every solver: L2 (Tikhonov) term lambda/2 |W|^2 on the head's "
              "weight matrices (Ceres: in the objective; adam/sgd: weight "
              "decay). A list (e.g. 1,3,10) with a validation set: each "
              "category keeps the value with the best validation MedErr");
DEFINE_bool(select_best, true,
            "Keep the iterate with the best validation MedErr, not the last");
DEFINE_int32(patience, 10,
             "Stop a stage after this many validations (log rows) without a "
             "new best validation MedErr (0: never)");
DEFINE_double(holdout_fraction, 0.1,
              "Without --val_cache: fraction of each category's training "
              "objects (by /source_index) held out for validation (0: none)");
DEFINE_int32(stage1_iterations, 50, "ceres: iterations of stage 1 (MSE)");
DEFINE_int32(stage2_iterations, 200, "ceres_lbfgs: iterations of stage 2");
DEFINE_string(line_search, "lbfgs",
              "ceres_lbfgs: lbfgs | bfgs | ncg | steepest");
DEFINE_int32(lm_rounds, 3,
             "ceres_lm: rounds of (LM on the output layer, L-BFGS on all)");
DEFINE_int32(lm_iterations, 10, "ceres_lm: LM iterations per round");
DEFINE_int32(lm_lbfgs_iterations, 30, "ceres_lm: L-BFGS iterations per round");
DEFINE_int32(chunk_size, 1024, "ceres: samples per forward/backward chunk");
DEFINE_string(log_csv, "", "Per-iteration log CSV (default: <out>.log.csv)");
DEFINE_string(checkpoint_dir, "",
              "Checkpoints (default: <out>.ckpt): finished heads, and the "
              "unfinished head's state "
              "after every epoch / L-BFGS segment / LM solve; rerun the same "
              "command to resume");
DEFINE_int32(lbfgs_segment, 100,
             "ceres: L-BFGS runs in segments of this many iterations "
             "(checkpoint boundaries)");
DEFINE_int32(log_every, 1, "Log every n-th iteration / epoch");
DEFINE_double(max_seconds_per_head, 0,
              "Stop a head's training after this many seconds (0: no limit)");

namespace posereg::apps {
namespace {

std::vector<int> ParseSizes(const std::string& text, std::string* error) {
  std::vector<int> sizes;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const long v = std::strtol(item.c_str(), &end, 10);
    if (item.empty() || *end != '\0' || v <= 0) {
      *error = "--hidden: '" + item + "' is not a positive integer";
      return {};
    }
    sizes.push_back(static_cast<int>(v));
  }
  return sizes;
}

int RunFit(int argc, char** argv) {
  ParseCommandFlags("fit", &argc, &argv);
  if (FLAGS_cache.empty()) return Fail("fit: --cache is required");
  if (FLAGS_out.empty()) return Fail("fit: --out is required");
  train::FitOptions o;
  std::string error;
  if (FLAGS_representation == "axis_angle") {
    o.representation = cost_functions::RotationParam::kAxisAngle;
  } else if (FLAGS_representation == "quaternion") {
    o.representation = cost_functions::RotationParam::kQuaternion;
  } else {
    return Fail("fit: --representation: unknown value '" +
                FLAGS_representation + "' (axis_angle, quaternion)");
  }
  if (!train::ParseSolver(FLAGS_solver, &o.solver)) {
    return Fail("fit: --solver: unknown value '" + FLAGS_solver +
                "' (ceres_lbfgs, ceres_lm, adam, sgd)");
  }
  if (FLAGS_hidden != "none") {
    o.hidden = ParseSizes(FLAGS_hidden, &error);
    if (!error.empty()) return Fail("fit: " + error);
  } else {
    o.hidden.clear();
  }
  if (!cost_functions::HeadLoss::Parse(FLAGS_loss, &o.stage2_loss, &error)) {
    return Fail("fit: --loss: " + error);
  }
  o.stage1 = FLAGS_mse_warm_start;
  o.init_from_mean = FLAGS_init_from_mean;
  o.stage1_epochs = FLAGS_stage1_epochs;
  o.stage2_epochs = FLAGS_stage2_epochs;
  o.batch_size = FLAGS_batch_size;
  o.learning_rate = FLAGS_learning_rate;
  o.schedule = FLAGS_schedule;
  o.momentum = FLAGS_momentum;
  {
    std::stringstream list(FLAGS_weight_decay);
    std::string item;
    while (std::getline(list, item, ',')) {
      char* end = nullptr;
      const double v = std::strtod(item.c_str(), &end);
      if (item.empty() || *end != '\0' || !(v >= 0)) {
        return Fail("fit: --weight_decay: '" + item +
                    "' is not a non-negative number");
      }
      o.weight_decay_candidates.push_back(v);
    }
    if (o.weight_decay_candidates.empty())
      return Fail("fit: --weight_decay: empty");
    o.weight_decay = o.weight_decay_candidates.front();
    if (o.weight_decay_candidates.size() == 1) o.weight_decay_candidates.clear();
  }
  o.select_best = FLAGS_select_best;
  o.patience = FLAGS_patience;
  o.holdout_fraction = FLAGS_holdout_fraction;
  o.stage1_iterations = FLAGS_stage1_iterations;
  o.stage2_iterations = FLAGS_stage2_iterations;
  o.line_search_direction = FLAGS_line_search;
  o.lm_rounds = FLAGS_lm_rounds;
  o.lm_iterations = FLAGS_lm_iterations;
  o.lm_lbfgs_iterations = FLAGS_lm_lbfgs_iterations;
  o.chunk_size = FLAGS_chunk_size;
  o.lbfgs_segment_iterations = FLAGS_lbfgs_segment;
  o.seed = FLAGS_seed;
  o.log_csv = FLAGS_log_csv.empty() ? FLAGS_out + ".log.csv" : FLAGS_log_csv;
  o.checkpoint_dir =
      FLAGS_checkpoint_dir.empty() ? FLAGS_out + ".ckpt" : FLAGS_checkpoint_dir;
  o.log_every = FLAGS_log_every;
  o.max_wall_seconds = FLAGS_max_seconds_per_head;
  if (!o.Check(&error)) return Fail("fit: " + error);
  try {
    // --cache=A.h5,B.h5 trains on the samples of both (e.g. augmented real
    // images plus rendered ones, as the paper's "both").
    std::vector<std::string> cache_paths;
    std::vector<features::FeatureCache> parts;
    for (size_t begin = 0; begin <= FLAGS_cache.size();) {
      size_t end = FLAGS_cache.find(',', begin);
      if (end == std::string::npos) end = FLAGS_cache.size();
      const std::string path = FLAGS_cache.substr(begin, end - begin);
      if (path.empty())
        return Fail("fit: --cache: empty file name in '" + FLAGS_cache + "'");
      cache_paths.push_back(path);
      parts.push_back(features::ReadFeatureCache(path));
      begin = end + 1;
    }
    const features::FeatureCache train =
        features::ConcatenateCaches(cache_paths, std::move(parts));
    features::FeatureCache val;
    if (!FLAGS_val_cache.empty())
      val = features::ReadFeatureCache(FLAGS_val_cache);
    train::HeadSet heads;
    const auto results = train::FitAllHeads(
        o, train, FLAGS_val_cache.empty() ? nullptr : &val, &heads);
    if (results.empty())
      return Fail("fit: " + FLAGS_cache + ": no class has training samples");
    train::SaveHeads(FLAGS_out, heads);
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
    std::printf("heads written to %s; per-iteration log %s\n",
                FLAGS_out.c_str(), o.log_csv.c_str());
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
POSEREG_SHARED_FLAGS("fit", "cache", "val_cache", "out", "seed");

}  // namespace posereg::apps
