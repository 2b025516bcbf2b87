// Throughput of `posereg cache` (src/features/cache_builder.h) against the
// bare forward rate of the same model: for each model and augmentation,
//   bare    = rows/s of ForwardTo(layer) on a fixed random batch (the
//             model's own forward, nothing else);
//   cache   = rows/s of the pipeline (first batch to last write: decoding,
//             cropping, jitter, forward, HDF5 writes);
//   command = rows/s of the whole command (setup: dataset listing, model
//             loading, checks; then the pipeline);
//   ratio   = per repeat, cache / mean of the bare rates measured just
//             before and after it; median over the repeats whose two bare
//             rates agree within 15% (median_stable_pair_ratio), and best
//             cache / best bare (ratio). Target >= 0.85.
//   ceiling = F / (F + I): the best ratio any overlap can reach when the
//             bare forward already keeps every core busy, with F the bare
//             forward's CPU time per row and I the input thread's (decode,
//             crop, normalise). ceiling_at_decode_scale recomputes it with
//             the JPEG decoded at 1/2, 1/4, 1/8 (libjpeg's DCT scaling,
//             IMREAD_REDUCED_COLOR_*), from the decode costs of the
//             "decode" line, which times cv::imdecode on the dataset's
//             files at each scale (one thread, from memory) and the file
//             read.
// Models are random-weight networks saved with preprocessing metadata:
// data/arch/vggm_small.json (96 x 96) and data/arch/vggm.json (224 x 224);
// the dataset is rendered (src/render) as JPEG images of --image_size.
// One JSON line per case on stdout.
//
//   cache_bench [--models=vggm_small,vggm] [--augment=none,pose_jitter]
//               [--small_batch=64] [--full_batch=16] [--image_size=320]
//               [--small_objects=512] [--small_jitter_objects=24]
//               [--full_objects=160] [--full_jitter_objects=2] [--layer=fc6]
//               [--repeats=3] [--dir=/tmp/posereg_cache_bench] [--keep=1]
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "network/model_file.h"
#include "network/network.h"
#include "src/features/cache_builder.h"
#include "src/render/dataset_generator.h"
#include "src/util/openmp_wait_policy.h"

namespace posereg::bench {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> SplitCommas(const std::string& text) {
  std::vector<std::string> items;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (!item.empty()) items.push_back(item);
  }
  return items;
}

bool SaveRandomModel(const std::string& arch, const std::string& path,
                     std::string* error) {
  auto net = network::Network::FromFile(arch, error);
  if (!net) return false;
  net->InitializeParameters(5);
  network::ModelMetadata metadata;
  metadata.has_preprocessing = true;
  metadata.preprocessing.mean = {104.0, 117.0, 123.0};
  metadata.preprocessing.scale = 1.0;
  metadata.preprocessing.channel_order = "BGR";
  metadata.preprocessing.input_height = net->input_shape()[1];
  metadata.preprocessing.input_width = net->input_shape()[2];
  metadata.source = "cache_bench random init";
  return network::SaveModel(path, *net, metadata, error);
}

struct Rate {
  double rows_per_second = 0;      // wall clock
  double rows_per_cpu_second = 0;  // process CPU time (all threads)
};

// The bare forward to `layer` over `batches` batches after one warm-up
// batch, on a fixed random input.
Rate BareForwardRate(const std::string& model_path, const std::string& layer,
                     int batch, int batches, int inputs) {
  std::string error;
  auto net = network::LoadModel(model_path, layer, &error);
  if (!net) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return {};
  }
  net->SetTraining(false);
  const network::Shape& in = net->input_shape();
  // `inputs` different input batches in turn: with one, the input may stay
  // in the CPU caches between batches, which no real run has.
  std::vector<network::Tensor> input(inputs);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-100, 100);
  for (network::Tensor& t : input) {
    t.Resize(network::Shape{batch, in[0], in[1], in[2]});
    for (int64_t i = 0; i < t.size(); ++i) t[i] = u(rng);
  }
  net->Reserve(batch);
  net->ForwardTo(input[0], net->num_layers() - 1);
  const Clock::time_point start = Clock::now();
  const double cpu_start = ProcessCpuSeconds();
  float sink = 0;
  for (int b = 0; b < batches; ++b)
    sink += net->ForwardTo(input[b % inputs], net->num_layers() - 1)[0];
  const double seconds = Seconds(start, Clock::now());
  const double cpu = ProcessCpuSeconds() - cpu_start;
  if (sink == 12345.678f) std::fprintf(stderr, " ");
  return {batch * batches / seconds, batch * batches / cpu};
}

double ThreadCpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

// Rows/s after the first committed batch: the pipeline fill and the
// network's first touch of its activations are one-time costs that a long
// run amortises.
double SteadyRowsPerSecond(const features::CacheBuildReport& report,
                           int batch) {
  const double seconds = report.run_seconds - report.first_commit_seconds;
  return seconds > 0 && report.rows > batch ? (report.rows - batch) / seconds
                                            : 0;
}

// Rows/s of the whole command: setup and pipeline.
double CommandRowsPerSecond(const features::CacheBuildReport& report) {
  const double seconds = report.setup_seconds + report.run_seconds;
  return seconds > 0 ? report.rows_this_run() / seconds : 0;
}

// CPU milliseconds per image of reading the file, and of cv::imdecode at
// each DCT scale (1, 2, 4, 8), on the calling thread, over `files`.
struct DecodeCost {
  double read_ms = 0;
  std::map<int, double> decode_ms;  // scale -> ms per image
  double pixels = 0;                // mean full-size pixels per image
};

DecodeCost MeasureDecodeCost(const std::vector<std::string>& files,
                             int repeats) {
  DecodeCost cost;
  if (files.empty()) return cost;
  std::vector<std::vector<uchar>> bytes(files.size());
  double start = ThreadCpuSeconds();
  for (size_t i = 0; i < files.size(); ++i) {
    std::ifstream in(files[i], std::ios::binary);
    bytes[i].assign(std::istreambuf_iterator<char>(in),
                    std::istreambuf_iterator<char>());
  }
  cost.read_ms = 1e3 * (ThreadCpuSeconds() - start) / files.size();
  const std::pair<int, int> scales[] = {{1, cv::IMREAD_COLOR},
                                        {2, cv::IMREAD_REDUCED_COLOR_2},
                                        {4, cv::IMREAD_REDUCED_COLOR_4},
                                        {8, cv::IMREAD_REDUCED_COLOR_8}};
  const int cv_threads = cv::getNumThreads();
  cv::setNumThreads(1);  // as the cache's input thread decodes
  for (const auto& [scale, flag] : scales) {
    cv::Mat image;
    double pixels = 0;
    start = ThreadCpuSeconds();
    for (int r = 0; r < repeats; ++r) {
      for (const std::vector<uchar>& b : bytes) {
        image = cv::imdecode(b, flag);
        pixels += image.total();
      }
    }
    cost.decode_ms[scale] =
        1e3 * (ThreadCpuSeconds() - start) / (repeats * files.size());
    if (scale == 1) cost.pixels = pixels / (repeats * files.size());
  }
  cv::setNumThreads(cv_threads);
  return cost;
}

// The dataset's first `limit` JPEG files in path order.
std::vector<std::string> JpegFiles(const std::string& root, size_t limit) {
  std::vector<std::string> files;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (entry.is_regular_file() && entry.path().extension() == ".jpg")
      files.push_back(entry.path().string());
  }
  std::sort(files.begin(), files.end());
  if (files.size() > limit) files.resize(limit);
  return files;
}

int Main(int argc, char** argv) {
  const std::string dir =
      Flag(argc, argv, "dir",
           "/tmp/posereg_cache_bench_" + std::to_string(::getpid()));
  const std::vector<std::string> models =
      SplitCommas(Flag(argc, argv, "models", "vggm_small,vggm"));
  const std::vector<std::string> modes =
      SplitCommas(Flag(argc, argv, "augment", "none,pose_jitter"));
  const int small_batch = std::stoi(Flag(argc, argv, "small_batch", "64"));
  const int full_batch = std::stoi(Flag(argc, argv, "full_batch", "16"));
  // Objects per run: none/flip decode one image per row or two, so they
  // need many objects for many batches; pose_jitter makes 162 rows each.
  const int small_objects = std::stoi(Flag(argc, argv, "small_objects", "512"));
  const int small_jitter_objects =
      std::stoi(Flag(argc, argv, "small_jitter_objects", "24"));
  const int full_objects = std::stoi(Flag(argc, argv, "full_objects", "160"));
  const int full_jitter_objects =
      std::stoi(Flag(argc, argv, "full_jitter_objects", "2"));
  const int image_size = std::stoi(Flag(argc, argv, "image_size", "320"));
  const std::string layer = Flag(argc, argv, "layer", "fc6");
  const bool keep = Flag(argc, argv, "keep", "0") == "1";
  const int repeats = std::max(1, std::stoi(Flag(argc, argv, "repeats", "3")));
  // Input batches the bare forward cycles through (1: the same batch).
  const int bare_inputs =
      std::max(1, std::stoi(Flag(argc, argv, "bare_inputs", "1")));
  std::string error;
  fs::create_directories(dir);

  // One dataset: the 12 classes, enough images for the largest run.
  const int max_objects = std::max(
      {small_objects, small_jitter_objects, full_objects, full_jitter_objects});
  render::RenderDatasetOptions ro;
  ro.out_dir = dir + "/dataset";
  ro.images_per_class = (max_objects + 11) / 12;
  ro.seed = 21;
  ro.image_format = "jpg";
  ro.write_masks = false;
  ro.show_progress = false;
  ro.synth.width = ro.synth.height = image_size;
  render::RenderDatasetStats stats;
  if (!render::RenderDataset(ro, &stats, &error)) {
    std::fprintf(stderr, "render: %s\n", error.c_str());
    return 1;
  }

  // What decoding one image costs, at full and reduced DCT scale.
  const DecodeCost decode = MeasureDecodeCost(JpegFiles(ro.out_dir, 240), 3);
  {
    nlohmann::json j;
    j["bench"] = "decode";
    j["image_size"] = image_size;
    j["mean_pixels"] = decode.pixels;
    j["read_cpu_ms_per_image"] = decode.read_ms;
    for (const auto& [scale, ms] : decode.decode_ms)
      j["decode_cpu_ms_per_image"][std::to_string(scale)] = ms;
    std::printf("%s\n", j.dump().c_str());
    std::fflush(stdout);
  }

  for (const std::string& name : models) {
    const bool small = name == "vggm_small";
    const std::string arch =
        std::string(POSEREG_SOURCE_DIR) + "/data/arch/" + name + ".json";
    const std::string model = dir + "/" + name + ".h5";
    if (!fs::exists(model) && !SaveRandomModel(arch, model, &error)) {
      std::fprintf(stderr, "%s: %s\n", name.c_str(), error.c_str());
      return 1;
    }
    const int batch = small ? small_batch : full_batch;
    for (const std::string& mode : modes) {
      const bool jitter = mode == "pose_jitter";
      const int objects = small
                              ? (jitter ? small_jitter_objects : small_objects)
                              : (jitter ? full_jitter_objects : full_objects);
      features::CacheBuildOptions o;
      o.dataset = ro.out_dir;
      o.model = model;
      o.layer = layer;
      o.out = dir + "/" + name + "_" + mode + ".h5";
      o.batch_size = batch;
      o.show_progress = false;
      o.input_nice = std::stoi(Flag(argc, argv, "input_nice", "0"));
      if (!features::ParseAugmentMode(mode, &o.sampling.mode)) {
        std::fprintf(stderr, "--augment: unknown mode %s\n", mode.c_str());
        return 1;
      }
      // Objects: the first `objects` of the list, via shards of the whole
      // list (shard 0 of ceil(total / objects)).
      const int total = 12 * ro.images_per_class;
      o.num_shards = std::max(1, total / std::max(objects, 1));
      fs::remove(o.out);
      fs::remove(o.out + ".partial");
      // Alternate bare forward and cache runs; on a shared machine the best
      // of each is the least disturbed measurement. CPU-time rates (rows per
      // CPU-second of the whole process) depend much less on other load.
      Rate best_bare;
      double best_cache = 0, best_cache_cpu = 0;
      std::vector<double> pair_ratios;
      features::CacheBuildReport best_report;
      const double load_before = LoadAverage();
      // Each repeat: bare, cache, bare. The pair ratio divides the cache
      // rate by the mean of the two bare rates around it; a pair whose two
      // bare rates differ by more than 15% saw the machine change under it
      // (other jobs; this machine's forward rate also jumps between states)
      // and is reported but left out of the median.
      std::vector<double> stable_ratios, stable_steady_ratios,
          stable_command_ratios;
      nlohmann::json pairs = nlohmann::json::array();
      Rate bare =
          BareForwardRate(model, layer, batch, small ? 40 : 6, bare_inputs);
      for (int r = 0; r < repeats; ++r) {
        fs::remove(o.out);
        features::CacheBuildReport report;
        if (!features::BuildFeatureCache(o, &report, &error)) {
          std::fprintf(stderr, "%s %s: %s\n", name.c_str(), mode.c_str(),
                       error.c_str());
          return 1;
        }
        const Rate after =
            BareForwardRate(model, layer, batch, small ? 40 : 6, bare_inputs);
        const double rate = report.rows_per_second();
        const double mean_bare =
            0.5 * (bare.rows_per_second + after.rows_per_second);
        const double pair = mean_bare > 0 ? rate / mean_bare : 0;
        const bool stable =
            std::abs(bare.rows_per_second - after.rows_per_second) <=
            0.15 * std::max(bare.rows_per_second, after.rows_per_second);
        const double steady = SteadyRowsPerSecond(report, batch);
        const double steady_pair = mean_bare > 0 ? steady / mean_bare : 0;
        const double command = CommandRowsPerSecond(report);
        const double command_pair = mean_bare > 0 ? command / mean_bare : 0;
        pairs.push_back({{"bare_before", bare.rows_per_second},
                         {"cache", rate},
                         {"cache_steady", steady},
                         {"command", command},
                         {"bare_after", after.rows_per_second},
                         {"ratio", pair},
                         {"steady_ratio", steady_pair},
                         {"command_ratio", command_pair},
                         {"stable", stable}});
        pair_ratios.push_back(pair);
        if (stable) {
          stable_ratios.push_back(pair);
          stable_steady_ratios.push_back(steady_pair);
          stable_command_ratios.push_back(command_pair);
        }
        for (const Rate& b : {bare, after}) {
          best_bare.rows_per_second =
              std::max(best_bare.rows_per_second, b.rows_per_second);
          best_bare.rows_per_cpu_second =
              std::max(best_bare.rows_per_cpu_second, b.rows_per_cpu_second);
        }
        if (report.run_cpu_seconds > 0) {
          best_cache_cpu =
              std::max(best_cache_cpu, report.rows / report.run_cpu_seconds);
        }
        if (rate > best_cache) {
          best_cache = rate;
          best_report = report;
        }
        bare = after;
      }
      auto median = [](std::vector<double> v) {
        std::sort(v.begin(), v.end());
        return v.empty() ? 0.0 : v[v.size() / 2];
      };
      const features::CacheBuildReport& report = best_report;
      const double steady = SteadyRowsPerSecond(report, batch);
      auto ratio = [](double a, double b) { return b > 0 ? a / b : 0.0; };
      // The CPU ceiling (see the top of the file). decodes_per_row: one
      // image per object in this dataset, decoded once for all its rows.
      const double forward_cpu_ms = ratio(1e3, best_bare.rows_per_cpu_second);
      const double input_cpu_ms =
          ratio(1e3 * report.input_cpu_seconds, report.rows_this_run());
      const double decodes_per_row =
          ratio(static_cast<double>(report.objects), report.rows_this_run());
      nlohmann::json ceiling_at_scale;
      for (const auto& [scale, ms] : decode.decode_ms) {
        const double input_ms =
            std::max(0.0, input_cpu_ms +
                              decodes_per_row * (ms - decode.decode_ms.at(1)));
        ceiling_at_scale[std::to_string(scale)] =
            ratio(forward_cpu_ms, forward_cpu_ms + input_ms);
      }
      nlohmann::json j;
      j["bench"] = "cache";
      j["model"] = name;
      j["input"] = report.input_size;
      j["layer"] = layer;
      j["augment"] = mode;
      j["batch"] = batch;
      j["image_size"] = image_size;
      j["rows"] = report.rows;
      j["repeats"] = repeats;
      j["bare_inputs"] = bare_inputs;
      j["omp_wait_policy"] = util::OpenMpWaitPolicy();
      j["load_before"] = load_before;
      j["load_after"] = LoadAverage();
      j["bare_forward_rows_per_s"] = best_bare.rows_per_second;
      j["cache_rows_per_s"] = best_cache;
      j["ratio"] = ratio(best_cache, best_bare.rows_per_second);
      j["median_pair_ratio"] = median(pair_ratios);
      j["stable_pairs"] = stable_ratios.size();
      j["median_stable_pair_ratio"] = median(stable_ratios);
      j["median_stable_steady_ratio"] = median(stable_steady_ratios);
      j["median_stable_command_ratio"] = median(stable_command_ratios);
      j["bare_cores_busy"] =
          ratio(best_bare.rows_per_second, best_bare.rows_per_cpu_second);
      j["forward_cpu_ms_per_row"] = forward_cpu_ms;
      j["input_cpu_ms_per_row"] = input_cpu_ms;
      j["decodes_per_row"] = decodes_per_row;
      j["cpu_ceiling_ratio"] =
          ratio(forward_cpu_ms, forward_cpu_ms + input_cpu_ms);
      j["ceiling_at_decode_scale"] = ceiling_at_scale;
      j["pairs"] = pairs;
      j["steady_cache_rows_per_s"] = steady;
      j["steady_ratio"] = ratio(steady, best_bare.rows_per_second);
      j["bare_rows_per_cpu_s"] = best_bare.rows_per_cpu_second;
      j["cache_rows_per_cpu_s"] = best_cache_cpu;
      j["cpu_ratio"] = ratio(best_cache_cpu, best_bare.rows_per_cpu_second);
      j["report"] = report.ToJson();
      std::printf("%s\n", j.dump().c_str());
      std::fflush(stdout);
      fs::remove(o.out);
    }
  }
  if (!keep) fs::remove_all(dir);
  return 0;
}

}  // namespace
}  // namespace posereg::bench

int main(int argc, char** argv) {
  // As `posereg cache` runs (apps/main.cc), for both the cache and the bare
  // forward; OMP_WAIT_POLICY=active in the environment measures the other.
  posereg::util::ReexecWithPassiveOpenMpWait(argv);
  return posereg::bench::Main(argc, argv);
}
