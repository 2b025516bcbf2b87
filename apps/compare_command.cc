// `posereg compare`: the fit solvers side by side on one training and one
// validation cache (src/train/solver_comparison.h). Each solver runs as a
// child `posereg fit` process with the same head, seed and initialisation;
// its peak memory is the child's max RSS. Outputs in --out:
//   iterations.csv   every fit's per-iteration log, with a `variant` column
//   comparison.md    the table (also comparison.csv)
//   curves.png       validation MedErr against per-head training time
//   <variant>/       the fit's heads, log, checkpoints and console output

#include <gflags/gflags.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "apps/subprocess.h"
#include "src/eval/line_chart.h"
#include "src/features/feature_cache.h"
#include "src/so3/distance.h"
#include "src/train/fit_log.h"
#include "src/train/head_fitter.h"
#include "src/train/solver_comparison.h"
#include "src/util/atomic_file.h"
#include "src/util/csv.h"

DEFINE_string(solvers, "ceres_lbfgs,ceres_lm,adam,sgd,ceres_ncg,ceres_bfgs",
              "Comma-separated variants: ceres_lbfgs, ceres_lm, adam, sgd, and "
              "the other Ceres line-search directions ceres_ncg (nonlinear "
              "conjugate gradient), ceres_bfgs (dense BFGS, small heads only), "
              "ceres_steepest");
DEFINE_string(fit_args, "",
              "Extra flags passed to every `posereg fit` run, space separated "
              "(e.g. \"--stage2_epochs=20 --stage2_iterations=300\")");
DEFINE_int64(max_bfgs_parameters, 20000,
             "Skip ceres_bfgs when the head has more parameters (dense BFGS "
             "keeps a p x p matrix)");
// Defined by `fit` (apps/fit_command.cc); compare passes them on.
DECLARE_string(representation);
DECLARE_string(hidden);

namespace posereg::apps {
namespace {

struct Variant {
  std::string name;
  std::vector<std::string> fit_flags;
};

bool ParseVariant(const std::string& name, Variant* variant) {
  variant->name = name;
  if (name == "ceres_lbfgs" || name == "ceres_lm" || name == "adam" ||
      name == "sgd") {
    variant->fit_flags = {"--solver=" + name};
  } else if (name == "ceres_ncg" || name == "ceres_bfgs" ||
             name == "ceres_steepest") {
    variant->fit_flags = {"--solver=ceres_lbfgs",
                          "--line_search=" + name.substr(6)};
  } else {
    return false;
  }
  return true;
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
    const train::ClassData data =
        train::GatherClass(val, static_cast<int32_t>(c));
    if (data.data.num_samples == 0) continue;
    const auto predicted =
        train::PredictRotations(heads.heads[c].get(), heads.representation,
                                data.data.features, data.data.num_samples);
    std::vector<double> errors(predicted.size());
    for (size_t i = 0; i < predicted.size(); ++i) {
      errors[i] =
          so3::RadToDeg(so3::GeodesicDistance(predicted[i], data.rotations[i]));
    }
    std::sort(errors.begin(), errors.end());
    const size_t n = errors.size();
    sum_mederr +=
        n % 2 ? errors[n / 2] : 0.5 * (errors[n / 2 - 1] + errors[n / 2]);
    sum_acc += std::count_if(errors.begin(), errors.end(),
                             [](double e) { return e <= 30.0; }) /
               static_cast<double>(n);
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

int RunCompare(int argc, char** argv) {
  ParseCommandFlags("compare", &argc, &argv);
  if (FLAGS_cache.empty())
    return Fail("compare: --cache is required (training feature cache)");
  if (FLAGS_val_cache.empty()) {
    return Fail(
        "compare: --val_cache is required (the curves are validation MedErr)");
  }
  if (FLAGS_out.empty())
    return Fail("compare: --out is required (output directory)");
  std::vector<Variant> variants;
  for (const std::string& name : Split(FLAGS_solvers, ',')) {
    Variant v;
    if (!ParseVariant(name, &v)) {
      return Fail("compare: --solvers: unknown variant '" + name +
                  "' (ceres_lbfgs, ceres_lm, adam, sgd, ceres_ncg, ceres_bfgs, "
                  "ceres_steepest)");
    }
    variants.push_back(v);
  }
  if (variants.empty()) return Fail("compare: --solvers is empty");
  const std::vector<std::string> extra = Split(FLAGS_fit_args, ' ');
  for (const std::string& arg : extra) {
    for (const char* owned :
         {"--solver=", "--line_search=", "--out=", "--log_csv=",
          "--checkpoint_dir=", "--cache=", "--val_cache="}) {
      if (arg.rfind(owned, 0) == 0) {
        return Fail("compare: --fit_args may not set " + std::string(owned) +
                    " (compare sets it for every run)");
      }
    }
  }
  try {
    const features::FeatureCache val =
        features::ReadFeatureCache(FLAGS_val_cache);
    const features::CacheMetadata train_meta =
        features::ReadCacheMetadata(FLAGS_cache);
    if (train_meta.feature_dim != val.metadata.feature_dim) {
      return Fail("compare: " + FLAGS_val_cache + " has feature dimension " +
                  std::to_string(val.metadata.feature_dim) + ", " +
                  FLAGS_cache + " " + std::to_string(train_meta.feature_dim));
    }
    // Parameter count of one head, for the dense-BFGS guard.
    train::FitOptions head_options;
    head_options.representation =
        FLAGS_representation == "quaternion"
            ? cost_functions::RotationParam::kQuaternion
            : cost_functions::RotationParam::kAxisAngle;
    head_options.hidden.clear();
    if (FLAGS_hidden != "none") {
      for (const std::string& h : Split(FLAGS_hidden, ',')) {
        head_options.hidden.push_back(std::atoi(h.c_str()));
      }
    }
    for (int h : head_options.hidden) {
      if (h <= 0)
        return Fail("compare: --hidden: '" + FLAGS_hidden +
                    "' is not a size list");
    }
    const int64_t head_parameters =
        train::MakeHead(head_options, train_meta.feature_dim, 1)
            ->num_parameters();

    std::string error;
    if (!util::MakeDirectories(FLAGS_out, &error))
      return Fail("compare: " + error);
    std::vector<train::SolverSummary> summaries;
    std::vector<std::string> iteration_columns = train::FitLogColumns();
    iteration_columns.insert(iteration_columns.begin(), "variant");
    util::CsvTable all_rows(iteration_columns);
    for (size_t k = 0; k < variants.size(); ++k) {
      const Variant& v = variants[k];
      train::SolverSummary s;
      s.name = v.name;
      std::cout << "[" << k + 1 << "/" << variants.size() << "] " << v.name
                << ": ";
      if (v.name == "ceres_bfgs" &&
          head_parameters > FLAGS_max_bfgs_parameters) {
        s.status = "skipped: the head has " + std::to_string(head_parameters) +
                   " parameters (> --max_bfgs_parameters=" +
                   std::to_string(FLAGS_max_bfgs_parameters) + ")";
        std::cout << s.status << std::endl;
        summaries.push_back(s);
        continue;
      }
      // A fresh directory: compare measures time, so it never resumes.
      const std::string dir = FLAGS_out + "/" + v.name;
      std::filesystem::remove_all(dir);
      if (!util::MakeDirectories(dir, &error)) return Fail("compare: " + error);
      std::vector<std::string> args = {
          "--cache=" + FLAGS_cache,
          "--val_cache=" + FLAGS_val_cache,
          "--out=" + dir + "/heads.h5",
          "--log_csv=" + dir + "/log.csv",
          "--checkpoint_dir=" + dir + "/ckpt",
          "--representation=" + FLAGS_representation,
          "--hidden=" + FLAGS_hidden,
          "--seed=" + std::to_string(FLAGS_seed),
          "--log_every=1"};
      args.insert(args.end(), v.fit_flags.begin(), v.fit_flags.end());
      args.insert(args.end(), extra.begin(), extra.end());
      std::cout << "running `posereg fit`" << std::flush;
      args.insert(args.begin(), "fit");
      const int status =
          RunSubcommand(args, dir + "/fit.log", &s.peak_memory_mb);
      if (status != 0) {
        s.status = "failed: fit exited with " + std::to_string(status) +
                   " (see " + dir + "/fit.log)";
        std::cout << "\n  " << s.status << "\n"
                  << LastLines(dir + "/fit.log", 5);
        summaries.push_back(s);
        continue;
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
        all_rows.AddRow(fields);
      }
      for (const auto& [name, r] : last) {
        s.seconds += r->wall_seconds;
        s.gradient_evaluations += r->gradient_evaluations;
      }
      EvaluateHeads(dir + "/heads.h5", val, &s);
      std::printf(
          ", %.2f s, final MedErr %.2f deg, Acc@pi/6 %.3f, peak %.0f MB\n",
          s.seconds, s.final_mederr_deg, s.final_acc_pi6, s.peak_memory_mb);
      std::fflush(stdout);
      summaries.push_back(s);
    }
    train::FillTimeToBest(&summaries);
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
    if (!eval::EncodeLineChartPng(series, chart, &png, &error) ||
        !util::WriteFileAtomically(FLAGS_out + "/curves.png",
                                   std::string(png.begin(), png.end()),
                                   &error) ||
        !WriteText(FLAGS_out + "/iterations.csv", all_rows.text(), &error)) {
      return Fail("compare: " + error);
    }
    const std::string markdown = train::ComparisonMarkdown(summaries);
    if (!WriteText(FLAGS_out + "/comparison.md", markdown, &error) ||
        !WriteText(FLAGS_out + "/comparison.csv",
                   train::ComparisonCsv(summaries), &error)) {
      return Fail("compare: " + error);
    }
    std::cout << "\n"
              << markdown << "\nWrote " << FLAGS_out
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
POSEREG_SHARED_FLAGS("compare", "cache", "val_cache", "out", "seed",
                     "representation", "hidden");

}  // namespace posereg::apps
