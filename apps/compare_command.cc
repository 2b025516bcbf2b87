// `posereg compare`: the fit solvers side by side on one training and one
// validation cache (src/train/solver_comparison.h). Each solver runs as a
// child `posereg fit` process with the same head, seed and initialisation;
// its peak memory is the child's max RSS. Outputs in --out:
//   iterations.csv   every fit's per-iteration log, with a `variant` column
//   comparison.md    the table (also comparison.csv)
//   curves.png       validation MedErr against per-head training time
//   <variant>/       the fit's heads, log, checkpoints and console output

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/fit_command.h"
#include "apps/shared_flags.h"
#include "apps/stop_signal.h"
#include "apps/subprocess.h"
#include "src/eval/line_chart.h"
#include "src/features/feature_cache.h"
#include "src/train/fit_log.h"
#include "src/train/head_fitter.h"
#include "src/train/solver_comparison.h"
#include "src/util/atomic_file.h"
#include "src/util/csv.h"
#include "src/util/shell_words.h"

namespace posereg::apps {
namespace {

struct CompareCommandOptions {
  std::string solvers = "ceres_lbfgs,ceres_lm,adam,sgd,ceres_ncg,ceres_bfgs";
  std::string fit_args;
  int64_t max_bfgs_parameters = 20000;
  std::string out;
  // --cache, --val_cache, --seed, --representation and --hidden go to
  // every fit run, as do the fit flags of --fit_args.
  FitCommandOptions fit;

  void AddFlags(FlagTable* flags) {
    AddSharedFlag(flags, "cache", &fit.cache);
    AddSharedFlag(flags, "val_cache", &fit.val_cache);
    AddSharedFlag(flags, "out", &out);
    AddSharedFlag(flags, "seed", &fit.fit.seed);
    AddRepresentationFlag(flags, &fit.fit);
    AddHiddenFlag(flags, &fit.fit);
    flags->Add("solvers", &solvers,
               "Comma-separated variants: ceres_lbfgs, ceres_lm, adam, sgd, "
               "and the other Ceres line-search directions ceres_ncg "
               "(nonlinear conjugate gradient), ceres_bfgs (dense BFGS, small "
               "heads only), ceres_steepest");
    flags->Add("fit_args", &fit_args,
               "Extra flags for every `posereg fit` run, separated by spaces; "
               "quote a value with a space as in a shell (e.g. "
               "\"--stage2_epochs=20 --schedule='step:5:0.5'\"); they are "
               "checked as fit's flags before any run");
    flags->Add("max_bfgs_parameters", &max_bfgs_parameters,
               "Skip ceres_bfgs when the head has more parameters (dense BFGS "
               "keeps a p x p matrix)");
  }
  // Empty when the options can run (CheckCompareFlags), else one line
  // naming the flag.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

struct Variant {
  std::string name;
  train::Solver solver = train::Solver::kCeresLbfgs;
  std::string line_search = "lbfgs";
};

// A fit solver by its name, or ceres_<direction> for ceres_lbfgs with
// another line-search direction (both names parsed by src/train).
bool ParseVariant(const std::string& name, Variant* variant) {
  variant->name = name;
  ceres::LineSearchDirectionType direction;
  const std::string prefix = "ceres_";
  if (train::ParseSolver(name, &variant->solver)) return true;
  if (name.rfind(prefix, 0) == 0 &&
      train::ParseLineSearchDirection(name.substr(prefix.size()), &direction)) {
    variant->solver = train::Solver::kCeresLbfgs;
    variant->line_search = name.substr(prefix.size());
    return true;
  }
  return false;
}

std::vector<std::string> Split(const std::string& text, char separator) {
  std::vector<std::string> items;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, separator)) {
    if (!item.empty()) items.push_back(item);
  }
  return items;
}

std::string LastLines(const std::string& path, int lines) {
  std::ifstream in(path);
  std::vector<std::string> all;
  std::string line;
  while (std::getline(in, line)) all.push_back(line);
  std::string out;
  for (size_t i = all.size() > static_cast<size_t>(lines) ? all.size() - lines
                                                          : 0;
       i < all.size(); ++i) {
    out += "  " + all[i] + "\n";
  }
  return out;
}

// Mean over classes of the saved heads' validation MedErr and Acc@pi/6.
void EvaluateHeads(const std::string& heads_path,
                   const features::FeatureCache& val,
                   train::SolverSummary* summary) {
  const train::HeadSet heads = train::LoadHeads(heads_path);
  double sum_mederr = 0, sum_acc = 0;
  int classes = 0;
  for (size_t c = 0; c < heads.class_names.size(); ++c) {
    if (!heads.heads[c]) continue;
    train::ClassData data = train::GatherClass(val, static_cast<int32_t>(c));
    if (data.data.num_samples == 0) continue;
    if (heads.PoseBinsOf(c)) data.pose_bins = *heads.PoseBinsOf(c);
    const eval::CategoryMetrics metrics =
        train::EvaluateHead(heads.heads[c].get(), heads.representation, data);
    sum_mederr += metrics.median_error_deg;
    sum_acc += metrics.accuracy;
    ++classes;
  }
  if (classes == 0)
    throw std::runtime_error(heads_path + ": no head has validation samples");
  summary->final_mederr_deg = sum_mederr / classes;
  summary->final_acc_pi6 = sum_acc / classes;
}

bool WriteText(const std::string& path, const std::string& text,
               std::string* error) {
  return util::WriteFileAtomically(path, text, error);
}

// The flags, checked: the variants to run and the options of every fit.
struct CompareSetup {
  std::vector<Variant> variants;
  FitCommandOptions fit;
  std::string out;
  int64_t max_bfgs_parameters = 0;
};

// The options of variant v's `posereg fit` run, in <out>/<variant>/.
FitCommandOptions VariantFit(const Variant& v, const CompareSetup& setup) {
  const std::string dir = setup.out + "/" + v.name;
  FitCommandOptions fit = setup.fit;
  fit.out = dir + "/heads.h5";
  fit.fit.log_csv = dir + "/log.csv";
  fit.fit.checkpoint_dir = dir + "/ckpt";
  fit.fit.log_every = 1;
  fit.fit.solver = v.solver;
  fit.fit.line_search_direction = v.line_search;
  return fit;
}

std::optional<std::string> CheckCompareFlags(const CompareCommandOptions& o,
                                             CompareSetup* setup) {
  if (o.fit.cache.empty())
    return "--cache is required (training feature cache)";
  if (o.fit.val_cache.empty())
    return "--val_cache is required (the curves are validation MedErr)";
  if (o.out.empty()) return "--out is required (output directory)";
  for (const std::string& name : Split(o.solvers, ',')) {
    Variant v;
    if (!ParseVariant(name, &v)) {
      return "--solvers: unknown variant '" + name +
             "' (ceres_lbfgs, ceres_lm, adam, sgd, ceres_ncg, ceres_bfgs, "
             "ceres_steepest)";
    }
    setup->variants.push_back(v);
  }
  if (setup->variants.empty()) return "--solvers is empty";
  // --fit_args are fit's own flags, parsed by fit's table onto the options
  // compare's flags have set.
  std::vector<std::string> words;
  std::string error;
  if (!util::SplitShellWords(o.fit_args, &words, &error))
    return "--fit_args: " + error;
  words.insert(words.begin(), "fit");
  std::vector<char*> argv;
  for (std::string& word : words) argv.push_back(word.data());
  setup->fit = o.fit;
  FlagTable fit_flags;
  setup->fit.AddFlags(&fit_flags);
  if (!fit_flags.Parse(static_cast<int>(argv.size()), argv.data(), nullptr,
                       &error)) {
    return "--fit_args: " + error;
  }
  for (const char* owned : {"solver", "line_search", "out", "log_csv",
                            "checkpoint_dir", "cache", "val_cache"}) {
    if (fit_flags.Given(owned)) {
      return "--fit_args may not set --" + std::string(owned) +
             "= (compare sets it for every run)";
    }
  }
  setup->out = o.out;
  setup->max_bfgs_parameters = o.max_bfgs_parameters;
  // fit's own check of the settings every run shares (naming fit's flags),
  // before any runs. It is made with the default variant: a solver's own
  // requirement (ceres_lm needs --hidden) skips that variant only.
  const std::string problem = VariantFit(Variant{"fit"}, *setup).Check();
  if (!problem.empty()) return problem;
  return std::nullopt;
}

std::string CompareCommandOptions::Check() const {
  CompareSetup unused;
  return CheckCompareFlags(*this, &unused).value_or("");
}

// Parameter count of the head every variant fits (for the dense-BFGS
// guard).
int64_t HeadParameterCount(const train::FitOptions& fit, int64_t feature_dim) {
  return train::MakeHead(fit, feature_dim, 1)->num_parameters();
}

// Runs one variant's `posereg fit` in a fresh <out>/<variant>/ (compare
// measures time, so it never resumes), adds its log rows to *all_rows and
// returns its summary (status "ok", "skipped: ..." or "failed: ...").
train::SolverSummary RunVariant(const Variant& v, const CompareSetup& setup,
                                int64_t head_parameters,
                                const features::FeatureCache& val,
                                util::CsvTable* all_rows) {
  train::SolverSummary s;
  s.name = v.name;
  if (v.name == "ceres_bfgs" && head_parameters > setup.max_bfgs_parameters) {
    s.status = "skipped: the head has " + std::to_string(head_parameters) +
               " parameters (> --max_bfgs_parameters=" +
               std::to_string(setup.max_bfgs_parameters) + ")";
    std::cout << s.status << std::endl;
    return s;
  }
  // A solver that refuses these settings (ceres_lm for a head without
  // hidden layers or with a loss of its own, e.g. matrix_fisher) is
  // reported, not run.
  if (const std::string refusal = VariantFit(v, setup).Check();
      !refusal.empty()) {
    s.status = "skipped: " + refusal;
    std::cout << s.status << std::endl;
    return s;
  }
  const std::string dir = setup.out + "/" + v.name;
  std::filesystem::remove_all(dir);
  std::string error;
  if (!util::MakeDirectories(dir, &error)) throw std::runtime_error(error);
  const std::vector<std::string> args = VariantFit(v, setup).ToArgs();
  std::cout << "running `posereg fit`" << std::flush;
  const int status = RunSubcommand(args, dir + "/fit.log", &s.peak_memory_mb);
  if (status != 0) {
    s.status = "failed: fit exited with " + std::to_string(status) + " (see " +
               dir + "/fit.log)";
    std::cout << "\n  " << s.status << "\n" << LastLines(dir + "/fit.log", 5);
    return s;
  }
  const std::vector<train::IterationRecord> records =
      train::ReadFitLog(dir + "/log.csv");
  s.curve = train::MeanValidationCurve(records);
  if (!s.curve.mederr_deg.empty())
    s.start_mederr_deg = s.curve.mederr_deg.front();
  // Per class, the last row carries its training time and evaluations.
  std::map<std::string, const train::IterationRecord*> last;
  for (const train::IterationRecord& r : records) {
    last[r.class_name] = &r;
    std::vector<std::string> fields = train::FitLogFields(r);
    fields.insert(fields.begin(), v.name);
    all_rows->AddRow(fields);
  }
  for (const auto& [name, r] : last) {
    s.seconds += r->wall_seconds;
    s.gradient_evaluations += r->gradient_evaluations;
  }
  EvaluateHeads(dir + "/heads.h5", val, &s);
  std::printf(", %.2f s, final MedErr %.2f deg, Acc@pi/6 %.3f, peak %.0f MB\n",
              s.seconds, s.final_mederr_deg, s.final_acc_pi6, s.peak_memory_mb);
  std::fflush(stdout);
  return s;
}

// curves.png: every finished variant's mean validation MedErr against time.
bool DrawCurves(const std::vector<train::SolverSummary>& summaries,
                const std::string& path, std::string* error) {
  std::vector<eval::LineSeries> series;
  for (const train::SolverSummary& s : summaries) {
    if (s.status != "ok") continue;
    eval::LineSeries line;
    line.name = s.name;
    // Log axes: the initial head at t = 0 is drawn at the first logged
    // time instead (its value holds until then).
    for (size_t i = 0; i < s.curve.seconds.size(); ++i) {
      const double t =
          s.curve.seconds[i] > 0
              ? s.curve.seconds[i]
              : (s.curve.seconds.size() > 1 ? s.curve.seconds[1] / 2 : 1e-3);
      line.Add(t, s.curve.mederr_deg[i]);
    }
    series.push_back(line);
  }
  eval::LineChartOptions chart;
  chart.title =
      "Validation MedErr (mean over categories) vs training time per head";
  chart.x_label = "training wall time per head (s, log)";
  chart.y_label = "MedErr (deg, log)";
  std::vector<unsigned char> png;
  return eval::EncodeLineChartPng(series, chart, &png, error) &&
         util::WriteFileAtomically(path, std::string(png.begin(), png.end()),
                                   error);
}

int RunCompare(int argc, char** argv) {
  CompareCommandOptions options;
  if (const int status =
          ParseAndCheckCommandOptions("compare", argc, argv, &options))
    return status;
  CompareSetup setup;
  CheckCompareFlags(options, &setup);  // checked: fills setup
  try {
    const features::FeatureCache val =
        features::ReadFeatureCache(setup.fit.val_cache);
    const features::CacheMetadata train_meta =
        features::ReadCacheMetadata(setup.fit.cache);
    if (train_meta.feature_dim != val.metadata.feature_dim) {
      return Fail(
          "compare: " + setup.fit.val_cache + " has feature dimension " +
          std::to_string(val.metadata.feature_dim) + ", " + setup.fit.cache +
          " " + std::to_string(train_meta.feature_dim));
    }
    const int64_t head_parameters =
        HeadParameterCount(setup.fit.fit, train_meta.feature_dim);
    std::string error;
    if (!util::MakeDirectories(setup.out, &error))
      return Fail("compare: " + error);
    std::vector<train::SolverSummary> summaries;
    std::vector<std::string> iteration_columns = train::FitLogColumns();
    iteration_columns.insert(iteration_columns.begin(), "variant");
    util::CsvTable all_rows(iteration_columns);
    for (size_t k = 0; k < setup.variants.size(); ++k) {
      std::cout << "[" << k + 1 << "/" << setup.variants.size() << "] "
                << setup.variants[k].name << ": ";
      summaries.push_back(RunVariant(setup.variants[k], setup, head_parameters,
                                     val, &all_rows));
      if (StopRequested()) {
        std::cerr << "\nposereg compare: stopped" << std::endl;
        return 128 + StopSignal();
      }
    }
    train::FillTimeToBest(&summaries);
    const std::string markdown = train::ComparisonMarkdown(summaries);
    if (!DrawCurves(summaries, setup.out + "/curves.png", &error) ||
        !WriteText(setup.out + "/iterations.csv", all_rows.text(), &error) ||
        !WriteText(setup.out + "/comparison.md", markdown, &error) ||
        !WriteText(setup.out + "/comparison.csv",
                   train::ComparisonCsv(summaries), &error)) {
      return Fail("compare: " + error);
    }
    std::cout << "\n"
              << markdown << "\nWrote " << setup.out
              << "/{comparison.md,comparison.csv,iterations.csv,curves.png}"
              << std::endl;
    bool any_ok = false;
    for (const auto& s : summaries) any_ok |= s.status == "ok";
    if (!any_ok) return Fail("compare: no solver finished");
  } catch (const std::exception& e) {
    return Fail(std::string("compare: ") + e.what());
  }
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    50, "compare", "Run the fit solvers side by side: curves, table, raw CSV",
    "posereg compare --cache=TRAIN.h5 --val_cache=VAL.h5 --out=DIR "
    "[--solvers=ceres_lbfgs,ceres_lm,adam,sgd,ceres_ncg,ceres_bfgs] "
    "[--fit_args=\"--stage2_epochs=20\"]",
    RunCompare);

}  // namespace posereg::apps
