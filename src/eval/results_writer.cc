#include "src/eval/results_writer.h"

#include <glog/logging.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <utility>

#include "src/data/pascal3d_types.h"
#include "src/eval/plot.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "src/util/atomic_file.h"
#include "src/util/csv.h"

namespace posereg::eval {
namespace {

bool WriteBytes(const std::string& path, const char* data, size_t size,
                std::string* error) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) {
    *error = "cannot write " + path + ": " + std::strerror(errno);
    return false;
  }
  out.write(data, static_cast<std::streamsize>(size));
  out.flush();
  if (!out) {
    *error = "write failed for " + path;
    return false;
  }
  return true;
}

// One output file's final path and contents.
struct Output {
  std::string path;
  const char* data;
  size_t size;
};

// Writes every output to its temporary file, then renames them all: a
// failure leaves no half-written output.
bool WriteAll(const std::vector<Output>& outputs, std::string* error) {
  std::vector<std::string> temporaries;
  for (const Output& output : outputs) {
    const std::string tmp = util::TemporaryPathFor(output.path);
    temporaries.push_back(tmp);
    if (!WriteBytes(tmp, output.data, output.size, error)) {
      for (const std::string& t : temporaries) std::remove(t.c_str());
      return false;
    }
  }
  for (size_t i = 0; i < outputs.size(); ++i) {
    if (!util::CommitTemporary(temporaries[i], outputs[i].path, error)) {
      for (size_t j = i + 1; j < outputs.size(); ++j) {
        std::remove(temporaries[j].c_str());
      }
      return false;
    }
  }
  return true;
}

// `directory` with a trailing '/' (none for an empty directory).
std::string DirectoryPrefix(const std::string& directory) {
  return directory.empty() || directory.back() == '/' ? directory
                                                      : directory + "/";
}

bool WriteResults(const std::string& directory,
                  const std::vector<NamedReport>& runs,
                  const std::string* per_sample_csv, std::string* error) {
  if (!util::MakeDirectories(directory, error)) return false;
  std::vector<unsigned char> png;
  if (!EncodeMedianErrorChartPng(runs, &png, error)) return false;
  const std::string markdown = ResultsMarkdown(runs);
  const std::string csv = ResultsCsv(runs);
  const std::string json = ResultsJson(runs);
  const std::string base = DirectoryPrefix(directory);
  std::vector<Output> outputs = {
      {base + kResultsMarkdownFile, markdown.data(), markdown.size()},
      {base + kResultsCsvFile, csv.data(), csv.size()},
      {base + kResultsJsonFile, json.data(), json.size()},
      {base + kMedianErrorChartFile, reinterpret_cast<const char*>(png.data()),
       png.size()}};
  if (per_sample_csv != nullptr) {
    outputs.push_back({base + kPerSampleFile, per_sample_csv->data(),
                       per_sample_csv->size()});
  }
  return WriteAll(outputs, error);
}

}  // namespace

std::string PerSampleCsv(
    const std::vector<NamedReport>& runs,
    const std::vector<std::vector<PosePrediction>>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth) {
  CHECK_EQ(runs.size(), predictions.size());
  util::CsvTable table({"run", "sample_id", "class", "error_deg",
                        "pred_azimuth_deg", "pred_elevation_deg",
                        "pred_theta_deg", "true_azimuth_deg",
                        "true_elevation_deg", "true_theta_deg"});
  auto degrees = [](double radians) {
    return util::StrFormat("%.6f", so3::RadToDeg(radians));
  };
  for (size_t r = 0; r < runs.size(); ++r) {
    const std::vector<SampleError>& samples = runs[r].report.samples;
    // The report's samples are in ground-truth order (EvaluatePredictions).
    const std::vector<const PosePrediction*> matched =
        PredictionsInGroundTruthOrder(predictions[r], ground_truth);
    CHECK_EQ(samples.size(), ground_truth.size()) << runs[r].name;
    for (size_t i = 0; i < ground_truth.size(); ++i) {
      const PoseGroundTruth& truth = ground_truth[i];
      CHECK_EQ(samples[i].sample_id, truth.sample_id) << runs[r].name;
      const so3::ViewAngles<double> p =
          so3::RotationToViewpoint(matched[i]->rotation);
      const so3::ViewAngles<double> t =
          so3::RotationToViewpoint(truth.rotation);
      table.AddRow({runs[r].name, truth.sample_id,
                    data::Pascal3dClasses()[truth.class_id],
                    util::StrFormat("%.9f", samples[i].error_deg),
                    degrees(p.azimuth), degrees(p.elevation), degrees(p.theta),
                    degrees(t.azimuth), degrees(t.elevation),
                    degrees(t.theta)});
    }
  }
  return table.text();
}

bool WriteEvalResults(const std::string& directory,
                      const std::vector<NamedReport>& runs,
                      std::string* error) {
  return WriteResults(directory, runs, nullptr, error);
}

bool WriteEvalResults(
    const std::string& directory, const std::vector<NamedReport>& runs,
    const std::vector<std::vector<PosePrediction>>& predictions,
    const std::vector<PoseGroundTruth>& ground_truth, std::string* error) {
  const std::string per_sample = PerSampleCsv(runs, predictions, ground_truth);
  return WriteResults(directory, runs, &per_sample, error);
}

bool WriteDetectionEvalResults(const std::string& directory,
                               const std::vector<NamedDetectionReport>& runs,
                               std::string* error) {
  if (!util::MakeDirectories(directory, error)) return false;
  const std::string markdown = ResultsMarkdown(runs);
  const std::string csv = ResultsCsv(runs);
  const std::string json = ResultsJson(runs);
  const std::string base = DirectoryPrefix(directory);
  return WriteAll(
      {{base + kResultsMarkdownFile, markdown.data(), markdown.size()},
       {base + kResultsCsvFile, csv.data(), csv.size()},
       {base + kResultsJsonFile, json.data(), json.size()}},
      error);
}

}  // namespace posereg::eval
