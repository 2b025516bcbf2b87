// `posereg demo`: the whole pipeline on the embedded synthetic default, each
// step a posereg subcommand run as a child process (apps/subprocess.h):
//   1. render   training images with real-like poses (imagenet_train), a
//               uniformly rendered set (synthetic_train), a validation set
//               with real-like poses of other objects (imagenet_val), and a
//               test set at the real PASCAL3D+ val poses when
//               ../shared/data/pascal3d is there (pascal_val; real-like
//               poses otherwise), and a fine-tuning set with real-like poses
//               (finetune_train, three times the training set: only
//               fine-tuning sees it)
//   2. cache    fc6 features of the shipped default network (training set
//               flip-augmented)
//   3. fit      one head per category with the default Ceres solver, and
//               with Adam for comparison, both bin + delta heads (24
//               pose bins per category, k-means of its training rotations,
//               and a residual rotation per bin); each keeps the iterate with
//               the best validation MedErr (imagenet_val) and stops early
//   4. finetune the features and heads end to end on all training images
//               (the fitted ones and the fine-tuning set), from the Ceres
//               heads, for a fixed number of epochs
//   5. cache    the training, validation and test sets with the fine-tuned
//               features
//   6. fit      the Ceres heads again on the fine-tuned features (the
//               end-to-end steps lose the precision of the full-batch solve;
//               the features keep what they gained)
//   7. eval     the paper-layout table: per-category mean rotation (a
//               constant baseline), fitted heads (Ceres, Adam), fine-tuned
//               (the fine-tuned features with their own heads or the
//               re-fitted ones, whichever is better on validation), and
//               fine-tuned with flip test-time augmentation
// Every choice (iterations, the kept iterate and epoch) is made on the
// validation split; the test set is used once, for the table.
// Every step resumes: rerunning the demo after an interruption continues.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

#include "apps/cache_command.h"
#include "apps/command.h"
#include "apps/finetune_command.h"
#include "apps/fit_command.h"
#include "apps/render_command.h"
#include "apps/shared_flags.h"
#include "apps/stop_signal.h"
#include "apps/subprocess.h"
#include "src/data/pascal3d_types.h"
#include "src/eval/results_writer.h"
#include "src/eval/tables.h"
#include "src/features/feature_cache.h"
#include "src/render/photo_library.h"
#include "src/train/cache_predictions.h"
#include "src/train/flip_tta.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {
namespace {

struct DemoCommandOptions {
  std::string out;
  std::string model;
  uint64_t seed = 1;
  bool tiny = false;
  std::string test_poses;

  void AddFlags(FlagTable* flags) {
    AddSharedFlag(flags, "out", &out);
    AddSharedFlag(flags, "model", &model);
    AddSharedFlag(flags, "seed", &seed);
    flags->Add("tiny", &tiny,
               "A scaled-down demo (3 categories, few images and iterations) "
               "for tests");
    flags->Add("test_poses", &test_poses,
               "Test poses CSV (default: "
               "../shared/data/pascal3d/voc12val_easy_poses.csv when present, "
               "else real-like sampled poses)");
  }
  // Empty when the options can run, else one line naming the flag.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

std::string DefaultModel() {
  const char* data_dir = std::getenv("POSEREG_DATA_DIR");
  return std::string(data_dir ? data_dir : POSEREG_SOURCE_DIR "/data") +
         "/models/vggm_small.h5";
}

std::string DefaultPoseList() {
  const char* shared = std::getenv("POSEREG_SHARED_DIR");
  const std::string path =
      std::string(shared ? shared : POSEREG_SOURCE_DIR "/../shared") +
      "/data/pascal3d/voc12val_easy_poses.csv";
  return util::FileExists(path) ? path : "";
}

// The head (256, 64) and the Ceres fit's weight decay (10) were chosen on
// the validation split (imagenet_val) of the aeroplane, car and chair
// subset, never on the test set: Ceres L-BFGS mean val MedErr 42.1 deg
// (1024,256, decay 1e-3), 35.8 (1024,256, 0.1); at 256,64 (2x faster)
// 39.6 (decay 0), 35.8 (0.1), 32.0 (1), 30.5 (3), 29.7 (10), 42.0 (30);
// Adam 27.3 at either size (docs/solvers.md). A single value lost to the
// constant on bottle and dining table (the fit kept the mean-rotation
// start), so each category picks its decay from 0.1, 1, 10 on validation.
struct Scale {
  std::vector<int> class_ids;  // empty: the 12 classes
  int train_per_class, uniform_per_class, val_per_class, test_per_class;
  std::string hidden;
  int stage1_iterations, stage2_iterations;
  int finetune_per_class;
  int finetune_epochs;
};

std::string DemoCommandOptions::Check() const {
  const std::string model_path = model.empty() ? DefaultModel() : model;
  if (!util::FileExists(model_path)) {
    return "--model: " + model_path +
           " not found (the default network ships in data/models/; see "
           "data/models/README.md, or give --model=)";
  }
  return "";
}

// One step of the demo: a command's arguments (its options struct's
// ToArgs), run as a child.
struct Step {
  std::string title;
  std::vector<std::string> args;
};

// The demo's commands in order, writing under `out` (the dataset in
// out/data).
bool DemoSteps(const DemoCommandOptions& demo, const Scale& scale,
               const std::string& out, const std::string& model,
               const std::string& pose_list, std::vector<Step>* result,
               std::string* error) {
  const std::string data = out + "/data";
  // Every step is a command's options struct, run as a child (ToArgs).
  using render::SamplerKind;
  auto render = [&](int per_class, SamplerKind sampler,
                    const std::string& split, const std::string& source,
                    uint64_t seed) {
    RenderCommandOptions o;
    o.render.classes = scale.class_ids;
    o.render.out_dir = data;
    o.render.images_per_class = per_class;
    o.render.sampler = sampler;
    o.render.synth.width = 128;  // --size
    o.render.split = split;
    o.render.source = source;
    o.render.seed = seed;
    // Photographs behind the objects (Render for CNN's recipe for renders
    // that transfer to photos; the network was pretrained on them too):
    // the Debian photo packages scripts/install_deps.sh installs, else the
    // procedural clutter (docs/render.md).
    o.render.backgrounds_dir = render::kAutoBackgrounds;
    return o;
  };
  RenderCommandOptions render_test = render(
      scale.test_per_class, SamplerKind::kReal, "val", "pascal", /*seed=*/3);
  if (!pose_list.empty()) {
    render_test.render.pose_list = pose_list;
    render_test.render.images_per_class =
        render::RenderDatasetOptions().images_per_class;
  }
  using features::AugmentMode;
  auto cache = [&](const std::string& split, const std::string& filter,
                   const std::string& model_path, AugmentMode augment,
                   const std::string& file) {
    CacheCommandOptions o;
    o.build.dataset = data;
    o.build.split = split;
    o.build.filter = filter;
    o.build.model = model_path;
    o.build.layer = "fc6";
    o.build.sampling.mode = augment;
    o.build.out = out + "/" + file;
    return o;
  };
  FitCommandOptions fit_ceres;
  fit_ceres.cache = out + "/train_fc6.h5";
  fit_ceres.val_cache = out + "/val_fc6.h5";
  fit_ceres.out = out + "/heads.h5";
  fit_ceres.fit.solver = train::Solver::kCeresLbfgs;
  if (!train::ParseHiddenSizes(scale.hidden, &fit_ceres.fit.hidden, error)) {
    *error = "hidden: " + *error;
    return false;
  }
  // The head's output and the weight decays, chosen on validation
  // (imagenet_val, 12 categories, this fit's settings otherwise). Ceres
  // L-BFGS mean MedErr (deg), seeds 1 and 2: axis-angle 14.12 (seed 1), 6D
  // 10.49 / 10.80, SVD 10.39 / 10.57 with decays 1, 10 (session 10); on
  // session 13's caches SVD 10.20 (seed 1) and bin + delta (24 k-means pose
  // bins, docs/fitting.md) 13.1 with decays 1, 10, 9.44 with 0.1, 1 and
  // 8.94 / 9.44 / 8.93 (seeds 1-3) with 0.01, 0.1, 1 (each value kept by
  // some category). Adam (seed 1): 14.51, 11.62, 11.42; bin + delta 9.0.
  fit_ceres.fit.weight_decay = 0.1;
  fit_ceres.fit.weight_decay_candidates = {0.01, 0.1, 1};
  fit_ceres.fit.representation = cost_functions::RotationParam::kBinDelta24;
  fit_ceres.fit.stage1_iterations = scale.stage1_iterations;
  fit_ceres.fit.stage2_iterations = scale.stage2_iterations;
  // Validated every iteration (the best-iterate selection and the early
  // stop see only logged iterations): over seeds 1-3 on session 13's caches
  // bin + delta scored 8.96 +- 0.17 deg on validation against 9.07 +- 0.29
  // when every 5th iteration was (docs/heads.md).
  fit_ceres.fit.log_every = 1;
  fit_ceres.fit.seed = demo.seed;
  FitCommandOptions fit_adam;
  fit_adam.cache = fit_ceres.cache;
  fit_adam.val_cache = fit_ceres.val_cache;
  fit_adam.out = out + "/heads_adam.h5";
  fit_adam.fit.solver = train::Solver::kAdam;
  fit_adam.fit.hidden = fit_ceres.fit.hidden;
  fit_adam.fit.representation = fit_ceres.fit.representation;
  fit_adam.fit.log_every = 1;
  fit_adam.fit.seed = demo.seed;
  FinetuneCommandOptions finetune;
  finetune.finetune.dataset = data;
  // Fine-tuning trains the whole network, which on the fitted heads' 560
  // images per category only fits them: on the demo's data (Ceres heads at
  // 14.50 deg validation MedErr) every variant rose to 14.8-15.2 (Adam 3e-5,
  // features 1x, 0.1x, heads frozen, box jitter; docs/fitting.md). With
  // 1440 more renders per category it fell to 14.28 after 2 epochs (3rd:
  // 14.35). Over photo backgrounds (session 9; Ceres heads at 14.12) the
  // validation MedErr went 15.02, 14.16, 14.02, 14.13 over 4 epochs (the
  // validation loss fell every epoch): 3 epochs (the last one is kept since
  // session 14, for the heads fitted again below).
  finetune.finetune.split = "imagenet_train+synthetic_train+finetune_train";
  // The heads' BatchNorm statistics from the fit's cache's objects: at
  // unchanged weights they are the fitted ones (an epoch at lr 1e-12 scores
  // the fitted 10.39 deg; over the whole split's mix 10.92), so each epoch
  // is scored with the function its steps trained from (docs/fitting.md).
  finetune.finetune.statistics_split = "imagenet_train+synthetic_train";
  finetune.finetune.model = model;
  finetune.finetune.heads = out + "/heads.h5";
  finetune.finetune.out_dir = out + "/finetuned";
  finetune.finetune.epochs = scale.finetune_epochs;
  finetune.finetune.val_split = "imagenet_val";
  finetune.finetune.seed = demo.seed;
  // Adam at a small rate: on the demo's validation split (heads fitted on
  // 240 images per category) SGD at 1e-4..1e-3 raised the validation MedErr
  // (22.4 -> 23.1..30.0 deg after 1-2 epochs), Adam at 3e-5 lowered it
  // (22.43 -> 22.32 after 3 epochs; at 1e-4: 23.1). docs/fitting.md.
  finetune.finetune.optimizer = "adam";
  finetune.finetune.learning_rate = 3e-5;
  // The last epoch's features, whose heads are fitted again below: on
  // session 13's demo data (bin + delta Ceres heads, validation MedErr
  // 8.83), 3 epochs took the end-to-end heads to 9.34 while the Ceres heads
  // re-fitted on the fine-tuned fc6 scored 8.43 (seed 1; docs/fitting.md).
  finetune.finetune.keep_best = false;
  FitCommandOptions refit = fit_ceres;
  refit.cache = out + "/train_fc6_finetuned.h5";
  refit.val_cache = out + "/val_fc6_finetuned.h5";
  refit.out = out + "/finetuned/heads_refit.h5";
  const std::string finetuned_model = out + "/finetuned/model.h5";

  std::vector<Step> steps = {
      {"render training images (real-like poses)",
       render(scale.train_per_class, SamplerKind::kReal, "train", "imagenet", 1)
           .ToArgs()},
      {"render a uniformly sampled set",
       render(scale.uniform_per_class, SamplerKind::kUniform, "train",
              "synthetic", 2)
           .ToArgs()},
      {"render a validation set (real-like poses, other objects)",
       render(scale.val_per_class, SamplerKind::kReal, "val", "imagenet", 4)
           .ToArgs()},
      {"render a fine-tuning set (real-like poses)",
       render(scale.finetune_per_class, SamplerKind::kReal, "train", "finetune",
              5)
           .ToArgs()},
      {pose_list.empty()
           ? "render the test set (real-like poses)"
           : "render the test set at the PASCAL3D+ val poses of " + pose_list,
       render_test.ToArgs()},
      {"cache training features (fc6, flip augmentation)",
       cache("imagenet_train+synthetic_train", "viewpoint", model,
             AugmentMode::kFlip, "train_fc6.h5")
           .ToArgs()},
      {"cache validation features", cache("imagenet_val", "viewpoint", model,
                                          AugmentMode::kNone, "val_fc6.h5")
                                        .ToArgs()},
      {"cache test features",
       cache("pascal_val", "vk", model, AugmentMode::kFlip, "test_fc6.h5")
           .ToArgs()},
      {"fit one head per category (ceres_lbfgs, MSE warm start then geodesic)",
       fit_ceres.ToArgs()},
      // The paper's first-order solver on the same cache, for comparison:
      // on this small training set its mini-batch noise generalises better
      // than a full-batch Ceres solve (docs/solvers.md).
      {"fit the same heads with Adam, for comparison", fit_adam.ToArgs()},
      {"fine-tune features and heads end to end (Adam, small rate)",
       finetune.ToArgs()},
      {"cache training features with the fine-tuned network",
       cache("imagenet_train+synthetic_train", "viewpoint", finetuned_model,
             AugmentMode::kFlip, "train_fc6_finetuned.h5")
           .ToArgs()},
      {"cache validation features with the fine-tuned network",
       cache("imagenet_val", "viewpoint", finetuned_model, AugmentMode::kNone,
             "val_fc6_finetuned.h5")
           .ToArgs()},
      {"cache test features with the fine-tuned network",
       cache("pascal_val", "vk", finetuned_model, AugmentMode::kFlip,
             "test_fc6_finetuned.h5")
           .ToArgs()},
      {"fit the Ceres heads again on the fine-tuned features", refit.ToArgs()},
  };
  for (Step& step : steps) {
    const std::vector<std::string> common = Common().ToArgs();
    step.args.insert(step.args.end(), common.begin(), common.end());
  }
  *result = std::move(steps);
  return true;
}

// Runs the steps; 0, or the status the demo exits with.
int RunDemoSteps(const std::vector<Step>& steps, Clock::time_point start) {
  for (size_t k = 0; k < steps.size(); ++k) {
    const Clock::time_point step_start = Clock::now();
    std::cout << "\n[demo " << k + 1 << "/" << steps.size() + 1 << "] "
              << steps[k].title << std::endl;
    const int status = RunSubcommand(steps[k].args, "");
    if (StopRequested()) {
      std::cerr << "posereg demo: stopped in step " << k + 1
                << "; rerun `posereg demo` with the same flags to resume"
                << std::endl;
      return 128 + StopSignal();
    }
    if (status != 0) {
      std::string command = "posereg";
      for (const std::string& a : steps[k].args) command += " " + a;
      return Fail("demo: step " + std::to_string(k + 1) + " failed (exit " +
                  std::to_string(status) + "): " + command +
                  "\nrerun `posereg demo` with the same flags to resume");
    }
    std::printf("[demo %zu/%zu] done in %.1f s (total %.1f s)\n", k + 1,
                steps.size() + 1, Seconds(step_start), Seconds(start));
  }

  return 0;
}

// The last step: the validation table, then the test table (the test set
// used once), written to out/results_val and out/results.
int EvaluateDemo(const std::string& out, const std::string& pose_list,
                 size_t num_steps, Clock::time_point start) {
  const std::string data = out + "/data";
  std::string error;
  std::cout << "\n[demo " << num_steps + 1 << "/" << num_steps + 1
            << "] evaluate on the test set" << std::endl;
  try {
    const features::FeatureCache train =
        features::ReadFeatureCache(out + "/train_fc6.h5");
    const features::FeatureCache test =
        features::ReadFeatureCache(out + "/test_fc6.h5");
    const features::FeatureCache test_ft =
        features::ReadFeatureCache(out + "/test_fc6_finetuned.h5");
    // Evaluate the un-mirrored test samples (the test cache is flip-augmented
    // for the TTA row).
    const std::vector<train::MirrorPair> pairs = train::FindMirrorPairs(test);
    const std::vector<train::MirrorPair> pairs_ft =
        train::FindMirrorPairs(test_ft);
    if (pairs.empty() || pairs.size() != pairs_ft.size()) {
      return Fail("demo: the test caches have no (or different) mirror pairs");
    }
    const auto truth = train::DirectRows(
        train::CacheGroundTruth(test, out + "/test_fc6.h5"), pairs);
    const train::HeadSet fitted = train::LoadHeads(out + "/heads.h5");
    const train::HeadSet adam = train::LoadHeads(out + "/heads_adam.h5");
    // The end-to-end fine-tuned heads, and the Ceres heads fitted again on
    // the fine-tuned features (the "fine-tuned" row).
    const std::string end_to_end_path = out + "/finetuned/heads.h5";
    const std::string refit_path = out + "/finetuned/heads_refit.h5";
    const train::HeadSet end_to_end = train::LoadHeads(end_to_end_path);
    const train::HeadSet refit = train::LoadHeads(refit_path);
    // The fine-tuned row's heads: whichever of the two scores the lower mean
    // validation MedErr on the fine-tuned features, kept only if it beats the
    // fitted heads on the shipped network by more than one bootstrap standard
    // error of the paired difference (the one-standard-error rule of the
    // fine-tuning's epochs); else the row is the fitted heads.
    bool use_refit = true;
    bool keep_finetuned = true;
    // The validation split, on which every choice was made, first.
    {
      const features::FeatureCache val =
          features::ReadFeatureCache(out + "/val_fc6.h5");
      const features::FeatureCache val_ft =
          features::ReadFeatureCache(out + "/val_fc6_finetuned.h5");
      const auto val_truth = train::CacheGroundTruth(val, out + "/val_fc6.h5");
      const std::vector<
          std::pair<std::string, std::vector<eval::PosePrediction>>>
          val_runs = {
              {"category mean rotation",
               train::PredictCategoryMeanRotation(train, val,
                                                  out + "/train_fc6.h5")},
              {"fc6 + ceres_lbfgs heads",
               train::PredictCacheWithHeads(fitted, out + "/heads.h5", val,
                                            "validation")},
              {"fc6 + adam heads",
               train::PredictCacheWithHeads(adam, out + "/heads_adam.h5", val,
                                            "validation")},
              {"fine-tuned end to end (its own heads)",
               train::PredictCacheWithHeads(end_to_end, end_to_end_path, val_ft,
                                            "validation")},
              {"fine-tuned, Ceres heads re-fitted",
               train::PredictCacheWithHeads(refit, refit_path, val_ft,
                                            "validation")},
          };
      std::vector<eval::NamedReport> val_reports;
      for (const auto& [name, predictions] : val_runs) {
        if (auto problem = eval::CheckPredictionsMatch(predictions, val_truth))
          return Fail("demo: validation: " + name + ": " + *problem);
        val_reports.push_back(
            {name, eval::EvaluatePredictions(predictions, val_truth)});
      }
      if (!eval::WriteEvalResults(out + "/results_val", val_reports, &error))
        return Fail("demo: " + error);
      const size_t fitted_row = 1, end_to_end_row = val_runs.size() - 2;
      use_refit = val_reports[end_to_end_row + 1].report.mean_median_error_deg <
                  val_reports[end_to_end_row].report.mean_median_error_deg;
      const eval::PairedImprovement gain = eval::PairedMedianErrorImprovement(
          eval::ErrorsByCategory(val_reports[fitted_row].report),
          eval::ErrorsByCategory(
              val_reports[end_to_end_row + (use_refit ? 1 : 0)].report));
      keep_finetuned = gain.improvement > gain.standard_error;
      std::cout << "\nValidation (imagenet_val: real-like poses of other "
                   "objects; the fine-tuning's validation is in its step "
                   "above):\n"
                << eval::ResultsMarkdown(val_reports) << "\nThe fine-tuned "
                << "row below: "
                << (!keep_finetuned ? "the fitted Ceres heads"
                    : use_refit     ? "the re-fitted Ceres heads"
                                    : "its own heads")
                << (keep_finetuned ? " on the fine-tuned features" : "")
                << " (on validation the better fine-tuned heads are "
                << gain.improvement << " deg better than the fitted ones, "
                << "one standard error " << gain.standard_error
                << (keep_finetuned ? ")" : ": within it)") << "\n\nTest ("
                << truth.size() << " objects, used once):\n";
    }
    const auto fitted_all =
        train::PredictCacheWithHeads(fitted, out + "/heads.h5", test, "test");
    const auto adam_all = train::PredictCacheWithHeads(
        adam, out + "/heads_adam.h5", test, "test");
    // The fine-tuned row's predictions with the mirror pairs of their cache.
    const auto ft_all = !keep_finetuned
                            ? fitted_all
                            : train::PredictCacheWithHeads(
                                  use_refit ? refit : end_to_end,
                                  use_refit ? refit_path : end_to_end_path,
                                  test_ft, "test (fine-tuned features)");
    const std::vector<train::MirrorPair>& ft_pairs =
        keep_finetuned ? pairs_ft : pairs;
    const std::vector<eval::PosePrediction> ft_tta =
        train::FuseMirrorPredictions(ft_all, ft_pairs);
    const std::vector<std::pair<std::string, std::vector<eval::PosePrediction>>>
        runs = {
            {"category mean rotation",
             train::DirectRows(train::PredictCategoryMeanRotation(
                                   train, test, out + "/train_fc6.h5"),
                               pairs)},
            {"fc6 + ceres_lbfgs heads", train::DirectRows(fitted_all, pairs)},
            {"fc6 + adam heads", train::DirectRows(adam_all, pairs)},
            {"fine-tuned", train::DirectRows(ft_all, ft_pairs)},
            {"fine-tuned + flip TTA", ft_tta},
        };
    std::vector<eval::NamedReport> reports;
    for (const auto& [name, predictions] : runs) {
      if (auto problem = eval::CheckPredictionsMatch(predictions, truth)) {
        return Fail("demo: " + name + ": " + *problem);
      }
      reports.push_back({name, eval::EvaluatePredictions(predictions, truth)});
    }
    if (!eval::WriteEvalResults(out + "/results", reports, &error))
      return Fail("demo: " + error);
    std::cout << "\n" << eval::ResultsMarkdown(reports);
    std::printf(
        "\nposereg demo finished in %.1f s (%zu test objects%s).\n"
        "Tables: %s/results/results.{md,csv,json}; per-category MedErr chart: "
        "%s/results/medErr.png\n"
        "Models: fitted heads %s/heads.h5 (Ceres) and %s/heads_adam.h5; "
        "fine-tuned network "
        "and heads %s/finetuned/ (model.h5, heads.h5 end to end, "
        "heads_refit.h5 the Ceres heads re-fitted on its features)\n"
        "Dataset: %s (PASCAL3D+ layout; `posereg render "
        "--contact_sheet=sheet.png "
        "--dataset=%s` draws it)\n",
        Seconds(start), truth.size(),
        pose_list.empty() ? ", real-like poses"
                          : ", at the PASCAL3D+ val poses",
        out.c_str(), out.c_str(), out.c_str(), out.c_str(), out.c_str(),
        data.c_str(), data.c_str());
  } catch (const std::exception& e) {
    return Fail(std::string("demo: ") + e.what());
  }
  return 0;
}

int RunDemo(int argc, char** argv) {
  DemoCommandOptions demo;
  if (const int status = ParseAndCheckCommandOptions("demo", argc, argv, &demo))
    return status;
  const Clock::time_point start = Clock::now();
  const std::string out = demo.out.empty() ? "posereg_demo" : demo.out;
  const std::string model = demo.model.empty() ? DefaultModel() : demo.model;
  const std::vector<int> tiny_classes = {data::Pascal3dClassId("car"),
                                         data::Pascal3dClassId("chair"),
                                         data::Pascal3dClassId("bus")};
  const Scale scale =
      demo.tiny
          ? Scale{tiny_classes, 300, 60, 40, 40, "256,64", 50, 150, 900, 2}
          : Scale{{}, 480, 80, 80, 60, "256,64", 50, 150, 1440, 3};
  std::string pose_list = demo.test_poses;
  if (pose_list.empty() && !demo.tiny) pose_list = DefaultPoseList();
  std::string error;
  if (!util::MakeDirectories(out, &error)) return Fail("demo: " + error);
  std::vector<Step> steps;
  if (!DemoSteps(demo, scale, out, model, pose_list, &steps, &error))
    return Fail("demo: " + error);
  if (const int status = RunDemoSteps(steps, start)) return status;
  return EvaluateDemo(out, pose_list, steps.size(), start);
}

}  // namespace

POSEREG_COMMAND(5, "demo",
                "The whole pipeline on the synthetic default: render, cache, "
                "fit, fine-tune, "
                "evaluate",
                "posereg demo [--out=posereg_demo] [--tiny]", RunDemo);

}  // namespace posereg::apps
