// Pose-head training step benchmark: the paper's head
//   4096 -> fc1 4096 -> BN -> ReLU -> fc2 500 -> BN -> ReLU -> fc_out 3 -> pi
//   tanh
// trained with Adam on L = 0.5 sum((y - t)^2), forward + backward + Adam per
// step, batch 64 and 256, all cores. One JSON line per batch size:
//   {"bench":"head_train","impl":"posereg","batch":256,"samples_per_s":...,
//    "gflops":...,"forward_ms":...,"backward_ms":...,"adam_ms":...}
// FLOPs counted (multiply-add = 2): forward 2N(4096*4096 + 4096*500 + 500*3);
// backward = weight gradients of all three layers (the same count) plus the
// input gradients of fc2 and fc_out, 2N(4096*500 + 500*3) (fc1's input
// gradient is not needed). BatchNorm, ReLU, tanh and Adam are not counted.
// With --per_layer, one more line per layer: its forward and backward times,
// each run alone on the inputs / gradients of a training step (best of
// `steps`), and one line for Adam alone.
//   head_bench [--steps=N] [--threads=T] [--batches=64,256] [--per_layer]
#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "bench/bench_util.h"
#include "network/architecture.h"
#include "network/network.h"
#include "network/optimizer.h"

namespace {

using namespace posereg::network;
using posereg::bench::Clock;
using posereg::bench::Flag;
using posereg::bench::LoadAverage;
using posereg::bench::ProcessCpuSeconds;
using posereg::bench::Seconds;

void Run(int batch, int steps, int threads, bool per_layer) {
  PoseHeadOptions options;
  options.input_dim = 4096;
  options.hidden = {4096, 500};
  options.seed = 1;
  Network net(PoseHeadSpec(options));
  net.SetTraining(true);
  std::mt19937 rng(7);
  std::normal_distribution<float> normal;
  Tensor x(Shape{batch, 4096}), target(Shape{batch, 3});
  for (int64_t i = 0; i < x.size(); ++i) x[i] = normal(rng);
  for (int64_t i = 0; i < target.size(); ++i) target[i] = 0.5f * normal(rng);
  ParameterGroup group;
  group.name = "head";
  group.parameters = net.parameters();
  Adam adam({group}, AdamOptions());
  Tensor grad(Shape{batch, 3});

  double forward = 0, backward = 0, update = 0, cpu = 0;
  const int warmup = 3;
  for (int step = 0; step < warmup + steps; ++step) {
    const double cpu0 = ProcessCpuSeconds();
    const auto t0 = Clock::now();
    const Tensor& y = net.Forward(x);
    for (int64_t i = 0; i < y.size(); ++i) grad[i] = y[i] - target[i];
    const auto t1 = Clock::now();
    net.Backward(grad);
    const auto t2 = Clock::now();
    adam.Step(1e-4);
    const auto t3 = Clock::now();
    if (step >= warmup) {
      cpu += ProcessCpuSeconds() - cpu0;
      forward += Seconds(t0, t1);
      backward += Seconds(t1, t2);
      update += Seconds(t2, t3);
    }
  }
  const double total = forward + backward + update;
  const double n = batch;
  const double fwd_flops = 2 * n * (4096.0 * 4096 + 4096.0 * 500 + 500.0 * 3);
  const double bwd_flops = fwd_flops + 2 * n * (4096.0 * 500 + 500.0 * 3);
  const double per_step = total / steps;
  std::printf(
      "{\"bench\":\"head_train\",\"impl\":\"posereg\",\"batch\":%d,"
      "\"threads\":%d,\"steps\":%d,\"step_ms\":%.3f,\"samples_per_s\":%.1f,"
      "\"gflops\":%.2f,\"forward_ms\":%.3f,\"backward_ms\":%.3f,"
      "\"adam_ms\":%.3f,\"forward_gflops\":%.2f,\"backward_gflops\":%.2f,"
      "\"cpu_ms_per_step\":%.3f,\"load\":%.2f}\n",
      batch, threads, steps, per_step * 1e3, n / per_step,
      (fwd_flops + bwd_flops) / per_step * 1e-9, forward / steps * 1e3,
      backward / steps * 1e3, update / steps * 1e3,
      fwd_flops / (forward / steps) * 1e-9,
      bwd_flops / (backward / steps) * 1e-9, cpu / steps * 1e3, LoadAverage());
  std::fflush(stdout);
  if (!per_layer) return;
  const Tensor& y = net.Forward(x);
  for (int64_t i = 0; i < y.size(); ++i) grad[i] = y[i] - target[i];
  net.Backward(grad);
  Tensor layer_in, layer_out, layer_dx;
  for (int layer = 0; layer < net.num_layers(); ++layer) {
    // Copies, so that in-place layers do not change them between repeats.
    layer_in = layer == 0 ? x : net.output(layer - 1);
    const Tensor layer_y = net.output(layer);
    const Tensor layer_dy =
        layer == net.num_layers() - 1 ? grad : net.output_gradient(layer);
    layer_out.Resize(net.output_shape(layer).WithBatch(batch));
    layer_dx.Resize(layer_in.shape());
    double best_forward = 1e30, best_backward = 1e30;
    for (int r = 0; r < steps; ++r) {
      const auto t0 = Clock::now();
      net.layer(layer).Forward(layer_in, &layer_out);
      const auto t1 = Clock::now();
      // fc1's input gradient is not computed in training (layer 0).
      net.layer(layer).Backward(layer_in, layer_y, layer_dy,
                                layer == 0 ? nullptr : &layer_dx, true);
      const auto t2 = Clock::now();
      best_forward = std::min(best_forward, Seconds(t0, t1));
      best_backward = std::min(best_backward, Seconds(t1, t2));
    }
    std::printf(
        "{\"bench\":\"head_layer\",\"batch\":%d,\"layer\":\"%s\","
        "\"forward_ms\":%.3f,\"backward_ms\":%.3f}\n",
        batch, net.layer(layer).name().c_str(), best_forward * 1e3,
        best_backward * 1e3);
  }
  double best_adam = 1e30;
  for (int r = 0; r < steps; ++r) {
    const auto t0 = Clock::now();
    adam.Step(1e-4);
    best_adam = std::min(best_adam, Seconds(t0, Clock::now()));
  }
  std::printf(
      "{\"bench\":\"head_layer\",\"batch\":%d,\"layer\":\"adam\","
      "\"update_ms\":%.3f,\"parameters\":%lld}\n",
      batch, best_adam * 1e3, static_cast<long long>(net.num_parameters()));
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  const int threads = std::atoi(Flag(argc, argv, "threads", "0").c_str()) > 0
                          ? std::atoi(Flag(argc, argv, "threads", "0").c_str())
                          : omp_get_max_threads();
  const int steps = std::atoi(Flag(argc, argv, "steps", "20").c_str());
  omp_set_num_threads(threads);
  Eigen::setNbThreads(threads);
  std::stringstream batches(Flag(argc, argv, "batches", "64,256"));
  std::string item;
  bool per_layer = false;
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]) == "--per_layer") per_layer = true;
  while (std::getline(batches, item, ','))
    Run(std::stoi(item), steps, threads, per_layer);
  return 0;
}
