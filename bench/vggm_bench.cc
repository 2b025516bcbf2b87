// VGG-M forward at 224x224 (data/arch/vggm.json, all layers to fc8):
// images/s of our network against OpenCV DNN on the same (random) weights,
// in the same run. OpenCV's network is built from ours by ToOpenCvNet
// (network/importer.h), which sets the layer blobs directly. One JSON line
// per implementation and batch size:
//   {"bench":"vggm_forward","impl":"posereg"|"opencv","batch":8,
//    "images_per_s":...,"ms_per_batch":...}
// and a line with the largest difference between the two outputs.
// With --per_layer, also one line per layer with our time for that layer
// (run alone on its input from a full forward, best of the repeats) and
// OpenCV's per-layer times of one forward (Net::getPerfProfile).
//   vggm_bench [--batches=1,8] [--repeats=N] [--threads=T] [--arch=PATH]
//              [--per_layer]
#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <random>
#include <sstream>
#include <string>

#include "bench/bench_util.h"
#include "network/importer.h"
#include "network/network.h"

namespace {

using namespace posereg::network;
using posereg::bench::Clock;
using posereg::bench::Flag;
using posereg::bench::LoadAverage;
using posereg::bench::ProcessCpuSeconds;
using posereg::bench::Seconds;

}  // namespace

int main(int argc, char** argv) {
  const int flag_threads = std::atoi(Flag(argc, argv, "threads", "0").c_str());
  const int threads = flag_threads > 0 ? flag_threads : omp_get_max_threads();
  const int repeats = std::atoi(Flag(argc, argv, "repeats", "5").c_str());
  const std::string arch =
      Flag(argc, argv, "arch",
           std::string(POSEREG_SOURCE_DIR) + "/data/arch/vggm.json");
  omp_set_num_threads(threads);
  Eigen::setNbThreads(threads);
  cv::setNumThreads(threads);

  std::string error;
  auto net = Network::FromFile(arch, &error);
  if (!net) {
    std::fprintf(stderr, "vggm_bench: %s\n", error.c_str());
    return 1;
  }
  net->SetTraining(false);
  cv::dnn::Net model;
  if (!ToOpenCvNet(*net, &model, &error)) {
    std::fprintf(stderr, "vggm_bench: %s\n", error.c_str());
    return 1;
  }
  model.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  model.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);

  std::stringstream batches(Flag(argc, argv, "batches", "1,8"));
  std::string item;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> pixel(-120.f, 120.f);
  while (std::getline(batches, item, ',')) {
    const int batch = std::stoi(item);
    Tensor x(net->input_shape().WithBatch(batch));
    for (int64_t i = 0; i < x.size(); ++i) x[i] = pixel(rng);
    std::vector<int> dims = x.shape().ToVector();
    cv::Mat blob(static_cast<int>(dims.size()), dims.data(), CV_32F, x.data());

    // Warm up both (allocation, OpenCV's network setup), then time.
    net->Forward(x);
    model.setInput(blob);
    cv::Mat theirs = model.forward().clone();
    double ours_best = 1e30, theirs_best = 1e30;
    double ours_cpu = 0, theirs_cpu = 0;  // mean CPU seconds per batch
    for (int r = 0; r < repeats; ++r) {
      const double c0 = ProcessCpuSeconds();
      auto t0 = Clock::now();
      net->Forward(x);
      auto t1 = Clock::now();
      const double c1 = ProcessCpuSeconds();
      model.setInput(blob);
      theirs = model.forward().clone();
      auto t2 = Clock::now();
      const double c2 = ProcessCpuSeconds();
      ours_best = std::min(ours_best, Seconds(t0, t1));
      theirs_best = std::min(theirs_best, Seconds(t1, t2));
      ours_cpu += (c1 - c0) / repeats;
      theirs_cpu += (c2 - c1) / repeats;
    }
    const Tensor& ours = net->Forward(x);
    double max_diff = 0, max_abs = 0;
    for (int64_t i = 0; i < ours.size(); ++i) {
      max_diff = std::max(max_diff,
                          std::abs(double(ours[i]) - theirs.ptr<float>()[i]));
      max_abs = std::max(max_abs, std::abs(double(theirs.ptr<float>()[i])));
    }
    for (int impl = 0; impl < 2; ++impl) {
      const double t = impl == 0 ? ours_best : theirs_best;
      const double cpu = impl == 0 ? ours_cpu : theirs_cpu;
      std::printf(
          "{\"bench\":\"vggm_forward\",\"impl\":\"%s\",\"batch\":%d,"
          "\"threads\":%d,\"repeats\":%d,\"best_ms_per_batch\":%.2f,"
          "\"images_per_s\":%.2f,\"mean_cpu_ms_per_batch\":%.2f,"
          "\"load\":%.2f}\n",
          impl == 0 ? "posereg" : "opencv", batch, threads, repeats, t * 1e3,
          batch / t, cpu * 1e3, LoadAverage());
    }
    std::printf(
        "{\"bench\":\"vggm_forward\",\"check\":\"output_agreement\","
        "\"batch\":%d,\"max_abs_diff\":%.3g,\"max_abs_output\":%.3g,"
        "\"speedup_vs_opencv\":%.3f,\"cpu_time_ratio_opencv_over_ours\":%.3f}"
        "\n",
        batch, max_diff, max_abs, theirs_best / ours_best,
        theirs_cpu / ours_cpu);
    std::fflush(stdout);
    if (Flag(argc, argv, "per_layer", "") == "" &&
        std::string(argc > 1 ? argv[argc - 1] : "") != "--per_layer")
      continue;
    // Each layer timed alone on its input from a full forward (copied, so
    // that in-place layers do not change it between repeats).
    net->Forward(x);
    Tensor layer_in, layer_out;
    for (int layer = 0; layer < net->num_layers(); ++layer) {
      layer_in = layer == 0 ? x : net->output(layer - 1);
      layer_out.Resize(net->output_shape(layer).WithBatch(batch));
      double best = 1e30;
      for (int r = 0; r < repeats; ++r) {
        auto t0 = Clock::now();
        net->layer(layer).Forward(layer_in, &layer_out);
        best = std::min(best, Seconds(t0, Clock::now()));
      }
      std::printf(
          "{\"bench\":\"vggm_forward_layer\",\"impl\":\"posereg\","
          "\"batch\":%d,\"layer\":\"%s\",\"ms\":%.2f}\n",
          batch, net->layer(layer).name().c_str(), best * 1e3);
    }
    // OpenCV's own per-layer times of its last forward (getPerfProfile;
    // its layer names follow ours, and it may fuse a ReLU into the layer
    // before it, as we do).
    model.setInput(blob);
    model.forward();
    std::vector<double> timings;
    model.getPerfProfile(timings);
    const std::vector<cv::String> names = model.getLayerNames();
    for (size_t i = 0; i < timings.size() && i < names.size(); ++i) {
      std::printf(
          "{\"bench\":\"vggm_forward_layer\",\"impl\":\"opencv\","
          "\"batch\":%d,\"layer\":\"%s\",\"ms\":%.2f}\n",
          batch, names[i].c_str(), timings[i] * 1e3 / cv::getTickFrequency());
    }
    std::fflush(stdout);
  }
  return 0;
}
