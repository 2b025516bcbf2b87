// Rendering throughput: full synthetic samples (CAD instance, shading,
// anti-aliasing, background, occluders, JPEG encoding) per second at a given
// size and thread count, parallel over images as `posereg render` runs.
// Prints one JSON line per configuration:
//   {"bench": "render", "size": 224, "threads": 2, "images": 600,
//    "seconds": ..., "images_per_second": ..., "backgrounds": "procedural"}
// Usage: render_bench [--images=N] [--size=S] [--supersample=K]
//                     [--max_threads=T] [--backgrounds=DIR|auto]
// With --backgrounds the photos' loading time is printed first (one JSON
// line, "bench": "load_photos").
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "src/render/background.h"
#include "src/render/dataset_generator.h"
#include "src/render/procedural_cad.h"
#include "src/render/synthesizer.h"

namespace {

int IntFlag(int argc, char** argv, const char* name, int fallback) {
  const std::string prefix = std::string("--") + name + "=";
  for (int i = 1; i < argc; ++i)
    if (std::strncmp(argv[i], prefix.c_str(), prefix.size()) == 0)
      return std::atoi(argv[i] + prefix.size());
  return fallback;
}

std::string StringFlag(int argc, char** argv, const char* name) {
  const std::string prefix = std::string("--") + name + "=";
  for (int i = 1; i < argc; ++i)
    if (std::strncmp(argv[i], prefix.c_str(), prefix.size()) == 0)
      return argv[i] + prefix.size();
  return "";
}

}  // namespace

int main(int argc, char** argv) {
  using namespace posereg::render;
  const int images = IntFlag(argc, argv, "images", 600);
  const int size = IntFlag(argc, argv, "size", 224);
  const int supersample = IntFlag(argc, argv, "supersample", 2);
  const int max_threads = IntFlag(argc, argv, "max_threads", 2);
  std::vector<std::vector<Mesh>> cad(12);
  for (int c = 0; c < 12; ++c) cad[c] = MakeCadSet(c, 10, 1);
  const std::string photos = StringFlag(argc, argv, "backgrounds");
  BackgroundSource backgrounds;
  if (!photos.empty()) {
    std::string error;
    const auto start = std::chrono::steady_clock::now();
    if (!backgrounds.LoadPhotos(photos, &error)) {
      std::fprintf(stderr, "render_bench: %s\n", error.c_str());
      return 1;
    }
    std::printf(
        "{\"bench\": \"load_photos\", \"backgrounds\": \"%s\", "
        "\"photos\": %d, \"seconds\": %.3f, \"cached_mb\": %.1f}\n",
        photos.c_str(), backgrounds.photo_count(),
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
            .count(),
        backgrounds.photos() ? backgrounds.photos()->cached_bytes() / 1e6 : 0);
  }
  SynthOptions options;
  options.width = options.height = size;
  options.supersample = supersample;
  options.truncation_probability = 0.2;
  options.occlusion_probability = 0.2;
  const Synthesizer synth(cad, &backgrounds, options);
  RenderDatasetOptions plan;
  plan.images_per_class = (images + 11) / 12;
  std::vector<RenderJob> jobs;
  std::string error;
  if (!PlanRenderJobs(plan, &jobs, &error)) {
    std::fprintf(stderr, "render_bench: %s\n", error.c_str());
    return 1;
  }
  jobs.resize(images);
  cv::setNumThreads(1);
  for (int threads = 1; threads <= max_threads; ++threads) {
    // Warm-up (thread-local buffers), then the timed pass.
    for (int pass = 0; pass < 2; ++pass) {
      const int n = pass == 0 ? std::min(images, 4 * threads) : images;
      size_t bytes = 0;
      const auto start = std::chrono::steady_clock::now();
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) reduction(+ : bytes)
      for (int j = 0; j < n; ++j) {
        const SynthSample s =
            synth.Render(jobs[j].class_id, jobs[j].pose, jobs[j].sample_seed);
        std::vector<uchar> jpeg;
        cv::imencode(".jpg", s.image, jpeg, {cv::IMWRITE_JPEG_QUALITY, 92});
        bytes += jpeg.size();
      }
      const double seconds = std::chrono::duration<double>(
                                 std::chrono::steady_clock::now() - start)
                                 .count();
      if (pass == 1) {
        std::printf(
            "{\"bench\": \"render\", \"size\": %d, \"supersample\": %d, "
            "\"threads\": %d, \"images\": %d, \"seconds\": %.3f, "
            "\"images_per_second\": %.1f, \"mean_jpeg_bytes\": %.0f, "
            "\"backgrounds\": \"%s\"}\n",
            size, supersample, threads, n, seconds, n / seconds,
            static_cast<double>(bytes) / n,
            photos.empty() ? "procedural" : photos.c_str());
        std::fflush(stdout);
      }
    }
  }
  return 0;
}
