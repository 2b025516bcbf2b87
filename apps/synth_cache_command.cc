// posereg synth-cache: writes a synthetic feature cache
// (src/features/synthetic_cache.h) from the shell, so that scripts, docs and
// benchmarks can make caches of any size without images:
//   f = relu(A tanh(B vec(R) + c) + d) + sigma n
// with A, B, c, d drawn from --embedding_seed. A training and a validation
// cache share the rotation-to-feature map when they share --embedding_seed
// and differ in their samples when their --sample_seed differs.
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/features/feature_cache.h"
#include "src/features/synthetic_cache.h"

namespace posereg::apps {
namespace {

struct SynthCacheCommandOptions {
  std::string out;
  bool float16 = false;
  std::string class_names = "car,chair";
  int samples_per_class = 200;
  int feature_dim = 128;
  int embedding_dim = 64;
  double noise_sigma = 0.01;
  bool uniform_rotations = false;
  bool mirror_pairs = false;
  uint64_t embedding_seed = 1;
  uint64_t sample_seed = 2;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

void SynthCacheCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "out", &out);
  AddSharedFlag(flags, "float16", &float16);
  flags->Add("class_names", &class_names, "Comma-separated class names");
  flags->Add("samples_per_class", &samples_per_class, "Samples per class");
  flags->Add("feature_dim", &feature_dim,
             "Feature dimension D (4096 for FC6-sized features)");
  flags->Add("embedding_dim", &embedding_dim,
             "Width H of the random embedding tanh(B vec(R) + c)");
  flags->Add("noise_sigma", &noise_sigma,
             "Standard deviation of the additive feature noise");
  flags->Add("uniform_rotations", &uniform_rotations,
             "Rotations uniform on SO(3) instead of PASCAL3D+-like viewpoints");
  flags->Add("mirror_pairs", &mirror_pairs,
             "Follow every sample by its mirror image's (as --augment=flip)");
  flags->Add(
      "embedding_seed", &embedding_seed,
      "Seed of the rotation-to-feature map (share it between train and val)");
  flags->Add("sample_seed", &sample_seed,
             "Seed of the rotations and the noise");
}

std::vector<std::string> SplitNames(const std::string& text) {
  std::vector<std::string> names;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) names.push_back(item);
  return names;
}

std::string SynthCacheCommandOptions::Check() const {
  if (out.empty()) return "--out is required (the cache file to write)";
  const std::vector<std::string> names = SplitNames(class_names);
  if (names.empty()) return "--class_names is empty";
  std::set<std::string> seen;
  for (const std::string& name : names) {
    if (name.empty())
      return "--class_names: empty name in '" + class_names + "'";
    if (!seen.insert(name).second)
      return "--class_names: '" + name + "' appears twice";
  }
  if (samples_per_class < 1) {
    return "--samples_per_class must be >= 1, got " +
           std::to_string(samples_per_class);
  }
  if (feature_dim < 1)
    return "--feature_dim must be >= 1, got " + std::to_string(feature_dim);
  if (embedding_dim < 1) {
    return "--embedding_dim must be >= 1, got " + std::to_string(embedding_dim);
  }
  if (!std::isfinite(noise_sigma) || noise_sigma < 0) {
    return "--noise_sigma must be a finite number >= 0, got " +
           std::to_string(noise_sigma);
  }
  return "";
}

int RunSynthCache(int argc, char** argv) {
  SynthCacheCommandOptions cmd;
  if (const int status =
          ParseAndCheckCommandOptions("synth-cache", argc, argv, &cmd))
    return status;
  features::SyntheticCacheOptions o;
  o.class_names = SplitNames(cmd.class_names);
  o.samples_per_class = cmd.samples_per_class;
  o.feature_dim = cmd.feature_dim;
  o.hidden_dim = cmd.embedding_dim;
  o.noise_sigma = cmd.noise_sigma;
  o.uniform_rotations = cmd.uniform_rotations;
  o.mirror_pairs = cmd.mirror_pairs;
  o.embedding_seed = cmd.embedding_seed;
  o.sample_seed = cmd.sample_seed;
  try {
    features::FeatureCache cache = features::MakeSyntheticCache(o);
    cache.metadata.float16 = cmd.float16;
    // Written under <out>.partial and renamed when complete.
    features::WriteFeatureCache(cmd.out, cache);
    std::printf("wrote %s: %lld samples (%zu %s x %d%s), %d-dim %s features\n",
                cmd.out.c_str(), static_cast<long long>(cache.num_samples),
                o.class_names.size(),
                o.class_names.size() == 1 ? "class" : "classes",
                o.samples_per_class, o.mirror_pairs ? " x 2 mirrored" : "",
                o.feature_dim, cmd.float16 ? "float16" : "float32");
  } catch (const std::exception& e) {
    return Fail("synth-cache: cannot write " + cmd.out + ": " + e.what());
  }
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    45, "synth-cache",
    "Write a synthetic feature cache (random embedding of the rotation plus "
    "noise)",
    "posereg synth-cache --out=TRAIN.h5 [--class_names=car,chair] "
    "[--samples_per_class=200] [--feature_dim=128] [--embedding_seed=1] "
    "[--sample_seed=2]",
    RunSynthCache);

}  // namespace posereg::apps
