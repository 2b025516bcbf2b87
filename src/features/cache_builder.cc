#include "src/features/cache_builder.h"

#include <omp.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <opencv2/core.hpp>
#include <set>
#include <sstream>
#include <tuple>

#include "network/model_file.h"
#include "network/network.h"
#include "src/util/atomic_file.h"
#include "src/util/hdf5_file.h"
#include "src/util/openmp_wait_policy.h"
#include "src/util/options_fingerprint.h"
#include "src/util/pipeline.h"
#include "src/util/progress.h"

namespace posereg::features {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

double ProcessCpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

double ThreadCpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

// Adds the calling thread's CPU time since construction to *total.
class ThreadCpuTimer {
 public:
  explicit ThreadCpuTimer(double* total)
      : total_(total), start_(ThreadCpuSeconds()) {}
  ~ThreadCpuTimer() { *total_ += ThreadCpuSeconds() - start_; }

 private:
  double* total_;
  double start_;
};

// One batch of network inputs with their labels; allocated once, recycled.
struct Batch {
  network::Tensor input;  // [B, 3, S, S]
  std::vector<CacheSample> labels;
  int count = 0;
  // The end of the object list: this batch may be short.
  bool final = false;
  // Objects finished while this batch was filled that yielded no sample or
  // a reduced grid; committed with this batch.
  ReasonCounts skipped, notes;
  // Planned rows (grid size per object) that these objects did not yield,
  // so that the progress count reaches its total.
  int64_t progress_credit = 0;

  void Reset() {
    labels.clear();
    count = 0;
    final = false;
    skipped = ReasonCounts();
    notes = ReasonCounts();
    progress_credit = 0;
  }
};

std::string Basename(const std::string& path) {
  return fs::path(path).filename().string();
}

std::string AbsolutePath(const std::string& path) {
  std::error_code ec;
  const fs::path p = fs::absolute(path, ec);
  return ec ? path : p.lexically_normal().string();
}

std::string ClassList(const std::vector<int>& ids) {
  if (ids.empty()) return "all";
  std::vector<int> sorted = ids;
  std::sort(sorted.begin(), sorted.end());
  sorted.erase(std::unique(sorted.begin(), sorted.end()), sorted.end());
  std::string out;
  for (int id : sorted) {
    if (!out.empty()) out += ",";
    out += data::Pascal3dClasses()[id];
  }
  return out;
}

ReasonCounts FromSkipCounter(const data::SkipCounter& counter) {
  ReasonCounts out;
  for (const auto& [reason, n] : counter.counts()) out.counts[reason] = n;
  for (const std::string& e : counter.examples()) {
    if (out.examples.size() < ReasonCounts::kMaxExamples)
      out.examples.push_back(e);
  }
  return out;
}

// A fingerprint of the object list (ids, classes, boxes, resolved views;
// not paths, which differ between machines): a resumed run or a shard must
// see the same objects in the same order.
std::string ObjectsFingerprint(const std::vector<data::ObjectSample>& objects) {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&h](const void* data, size_t n) {
    const unsigned char* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  };
  for (const data::ObjectSample& o : objects) {
    mix(o.sample_id.data(), o.sample_id.size());
    mix(&o.class_id, sizeof(o.class_id));
    mix(o.bbox.data(), sizeof(double) * o.bbox.size());
    const double view[3] = {o.view.azimuth, o.view.elevation, o.view.theta};
    mix(view, sizeof(view));
    const int source = static_cast<int>(o.view.source);
    mix(&source, sizeof(source));
  }
  char hex[40];
  std::snprintf(hex, sizeof(hex), "fnv1a64:%016llx",
                static_cast<unsigned long long>(h));
  return hex;
}

// What identifies a run: two files (or a file and the current options)
// with the same identity hold the same rows.
struct RunIdentity {
  CacheMetadata metadata;
  std::map<std::string, std::string> strings;  // split, filter, ...
  std::map<std::string, int64_t> integers;     // shard_index, ...
  // The options' fingerprint (attribute `options`; null in files written
  // before it existed).
  nlohmann::json options;
};

// The identity stored in an open cache file (finished or partial).
RunIdentity ReadIdentity(const util::HdfFile& file,
                         const CacheMetadata& metadata,
                         const std::vector<std::string>& string_keys,
                         const std::vector<std::string>& integer_keys) {
  RunIdentity id;
  id.metadata = metadata;
  for (const std::string& key : string_keys) {
    id.strings[key] = file.HasAttribute("/", key)
                          ? file.GetStringAttribute("/", key)
                          : std::string("(absent)");
  }
  for (const std::string& key : integer_keys) {
    id.integers[key] =
        file.HasAttribute("/", key) ? file.GetIntAttribute("/", key) : -1;
  }
  if (file.HasAttribute("/", "options")) {
    id.options = nlohmann::json::parse(file.GetStringAttribute("/", "options"),
                                       nullptr, /*allow_exceptions=*/false);
  }
  return id;
}

const std::vector<std::string>& IdentityStringKeys() {
  static const std::vector<std::string> keys = {
      "split", "filter", "classes", "model_fingerprint", "objects_fingerprint"};
  return keys;
}
const std::vector<std::string>& IdentityIntegerKeys() {
  static const std::vector<std::string> keys = {"shard_index", "num_shards",
                                                "objects_total"};
  return keys;
}

// Empty when equal, else "field: <a> in the file, <b> now".
std::string CompareIdentity(const RunIdentity& stored, const RunIdentity& now,
                            bool compare_shard_index = true) {
  auto quote = [](const std::string& s) { return "'" + s + "'"; };
  const CacheMetadata& a = stored.metadata;
  const CacheMetadata& b = now.metadata;
  if (a.model != b.model)
    return "model: " + quote(a.model) + " in the file, " + quote(b.model) +
           " now";
  if (a.layer != b.layer)
    return "layer: " + quote(a.layer) + " in the file, " + quote(b.layer) +
           " now";
  if (a.input_size != b.input_size) {
    return "input_size: " + std::to_string(a.input_size) + " in the file, " +
           std::to_string(b.input_size) + " now";
  }
  if (a.augmentation != b.augmentation) {
    return "augmentation: " + a.augmentation + " in the file, " +
           b.augmentation + " now";
  }
  if (a.class_names != b.class_names) return "class_names differ";
  if (a.feature_dim != b.feature_dim) {
    return "feature_dim: " + std::to_string(a.feature_dim) + " in the file, " +
           std::to_string(b.feature_dim) + " now";
  }
  if (a.float16 != b.float16) {
    return std::string("float16: ") + (a.float16 ? "1" : "0") +
           " in the file, " + (b.float16 ? "1" : "0") + " now";
  }
  for (const auto& [key, value] : now.strings) {
    const auto it = stored.strings.find(key);
    const std::string old =
        it == stored.strings.end() ? "(absent)" : it->second;
    if (old != value)
      return key + ": " + quote(old) + " in the file, " + quote(value) + " now";
  }
  for (const auto& [key, value] : now.integers) {
    if (!compare_shard_index && key == "shard_index") continue;
    const auto it = stored.integers.find(key);
    const int64_t old = it == stored.integers.end() ? -1 : it->second;
    if (old != value) {
      return key + ": " + std::to_string(old) + " in the file, " +
             std::to_string(value) + " now";
    }
  }
  // Last, so that the settings above keep their own messages. A file
  // written before the attribute existed is judged by the entries above
  // alone, as it was then.
  if (stored.options.is_object() && now.options.is_object() &&
      stored.options != now.options) {
    return "options: " + util::FirstDifference(stored.options, now.options);
  }
  return "";
}

void WriteIdentity(util::HdfFile& file, const RunIdentity& id) {
  for (const auto& [key, value] : id.strings)
    file.SetAttribute("/", key, value);
  for (const auto& [key, value] : id.integers)
    file.SetAttribute("/", key, value);
  if (!id.options.is_null())
    file.SetAttribute("/", "options", id.options.dump());
}

bool ReadCountsAttribute(const util::HdfFile& file, const std::string& key,
                         ReasonCounts* out) {
  if (!file.HasAttribute("/", key)) return true;
  const nlohmann::json j =
      nlohmann::json::parse(file.GetStringAttribute("/", key), nullptr, false);
  return !j.is_discarded() && ReasonCounts::FromJson(j, out);
}

void WriteCounts(util::HdfFile& file, const CacheBuildReport& r) {
  file.SetAttribute("/", "skipped", r.skipped.ToJson().dump());
  file.SetAttribute("/", "notes", r.notes.ToJson().dump());
}

int64_t DefaultChunkRows(int64_t feature_dim, bool float16) {
  const int64_t bytes_per_row = feature_dim * (float16 ? 2 : 4);
  return std::clamp<int64_t>(
      (int64_t{1} << 20) / std::max<int64_t>(bytes_per_row, 1), 16, 4096);
}

// Everything the model check yields.
struct ModelInfo {
  std::unique_ptr<network::Network> net;
  network::Preprocessing preprocessing;
  int input_size = 0;
  int64_t feature_dim = 0;
};

bool LoadFeatureModel(const CacheBuildOptions& o, ModelInfo* info,
                      std::string* error) {
  network::ArchitectureSpec spec;
  if (!util::OptionsValid(CheckModelMatches(o, &spec), error)) return false;
  const int side = spec.input_shape[1];
  network::ModelMetadata metadata;
  if (!network::ReadModelMetadata(o.model, &metadata, error)) return false;
  if (!metadata.has_preprocessing) {
    *error = o.model +
             ": no /preprocessing (mean, scale, channel order) in the model "
             "file: the cache "
             "needs the input normalisation the network was trained with";
    return false;
  }
  const network::Preprocessing& p = metadata.preprocessing;
  if ((p.input_height > 0 && p.input_height != side) ||
      (p.input_width > 0 && p.input_width != side)) {
    *error = o.model + ": /preprocessing input size " +
             std::to_string(p.input_height) + "x" +
             std::to_string(p.input_width) +
             " does not match the network input " + spec.input_shape.ToString();
    return false;
  }
  std::string why;
  if (!p.Check(3, &why)) {
    *error = o.model + ": /preprocessing: " + why;
    return false;
  }
  if (p.channel_order != "BGR" && p.channel_order != "RGB") {
    *error = o.model + ": /preprocessing channel_order '" + p.channel_order +
             "' is not BGR or RGB";
    return false;
  }
  info->net = network::LoadModel(o.model, o.layer, error, &metadata);
  if (!info->net) return false;
  info->net->SetTraining(false);
  info->preprocessing = p;
  info->input_size = side;
  info->feature_dim = info->net->output_shape().NumElements();
  return true;
}

}  // namespace

util::OptionError CheckModelMatches(const CacheBuildOptions& o,
                                    network::ArchitectureSpec* spec_out) {
  using Error = util::OptionError;
  network::ArchitectureSpec spec;
  try {
    if (!util::FileExists(o.model))
      return Error{"", o.model + ": model file not found"};
    if (!util::IsHdf5File(o.model))
      return Error{"", o.model + ": not an HDF5 model file"};
    util::HdfFile file(o.model, util::HdfFile::Mode::kRead);
    std::string why;
    if (!network::ReadNetworkArchitecture(file, "/", &spec, &why))
      return Error{"", why};
  } catch (const std::exception& e) {
    return Error{"", o.model + ": " + e.what()};
  }
  if (spec.LayerIndex(o.layer) < 0) {
    std::string names;
    for (const auto& layer : spec.layers)
      names += (names.empty() ? "" : ", ") + layer.name;
    return Error{"layer", "=" + o.layer + " is not a layer of network '" +
                              spec.name + "' (layers: " + names + ") in " +
                              o.model};
  }
  const network::Shape& input = spec.input_shape;
  if (input.rank() != 3 || input[0] != 3) {
    return Error{"", o.model + ": network input " + input.ToString() +
                         " is not a 3-channel image [3, H, W]: not a feature "
                         "network"};
  }
  if (input[1] != input[2]) {
    return Error{"", o.model + ": network input " + input.ToString() +
                         " is not square; crops are S x S"};
  }
  const int side = input[1];
  if (o.crop_size > 0 && o.crop_size != side) {
    return Error{"crop_size", "=" + std::to_string(o.crop_size) +
                                  " does not match the input of " + o.model +
                                  " (" + std::to_string(side) + "x" +
                                  std::to_string(side) + ")"};
  }
  if (spec_out != nullptr) *spec_out = std::move(spec);
  return Error{};
}

// ---------------------------------------------------------------- options

nlohmann::json CacheBuildOptions::ToJson() const {
  return {
      {"dataset", dataset},
      {"split", split},
      {"filter", filter},
      {"class_ids", class_ids},
      {"model", model},
      {"layer", layer},
      {"out", out},
      {"sampling", sampling.ToJson()},
      {"crop_size", crop_size},
      {"batch_size", batch_size},
      {"prefetch_batches", prefetch_batches},
      {"shard_index", shard_index},
      {"num_shards", num_shards},
      {"float16", float16},
      {"chunk_rows", chunk_rows},
      {"max_batches", max_batches},
      {"threads", threads},
      {"input_nice", input_nice},
      {"show_progress", show_progress},
  };
}

const std::vector<std::string>& CacheBuildOptions::NonResultFields() {
  // dataset and model are paths: the identity fingerprints what they hold
  // (objects_fingerprint, model_fingerprint). A resumed run keeps the
  // partial file's batch_size. shard_index and num_shards have identity
  // entries of their own (cache-merge joins shards that differ in the one,
  // and its output says num_shards 1, as the unsharded run's). The rest is
  // where the file goes, its HDF5 chunking, this invocation's budget, and
  // how the work is scheduled and shown.
  static const std::vector<std::string> fields = {
      "dataset",          "model",      "out",        "batch_size",
      "shard_index",      "num_shards", "chunk_rows", "max_batches",
      "prefetch_batches", "threads",    "input_nice", "show_progress"};
  return fields;
}

util::OptionError CacheBuildOptions::Check() const {
  using Error = util::OptionError;
  if (dataset.empty()) return Error{"dataset", " is required"};
  if (model.empty()) return Error{"model", " is required"};
  if (out.empty()) return Error{"out", " is required"};
  if (layer.empty()) return Error{"layer", " must name a layer"};
  data::SampleFilter unused;
  if (!data::SampleFilterByName(filter, &unused)) {
    return Error{"filter",
                 "='" + filter + "' is not one of viewpoint, paper, vk"};
  }
  if (batch_size < 1 || batch_size > 65536) {
    return Error{"batch_size",
                 "=" + std::to_string(batch_size) + " must be in [1, 65536]"};
  }
  if (prefetch_batches < 1 || prefetch_batches > 64) {
    return Error{"prefetch_batches", "=" + std::to_string(prefetch_batches) +
                                         " must be in [1, 64]"};
  }
  if (num_shards < 1)
    return Error{"num_shards",
                 "=" + std::to_string(num_shards) + " must be >= 1"};
  if (shard_index < 0 || shard_index >= num_shards) {
    return Error{"shard_index", "=" + std::to_string(shard_index) +
                                    " must be in [0, " +
                                    std::to_string(num_shards) + ")"};
  }
  if (crop_size < 0)
    return Error{"crop_size",
                 "=" + std::to_string(crop_size) + " must be >= 0"};
  if (chunk_rows < 0) return Error{"chunk_rows", " must be >= 0"};
  if (max_batches < 0) return Error{"max_batches", " must be >= 0"};
  for (int id : class_ids) {
    if (id < 0 || id >= 12)
      return Error{"class_ids",
                   ": class id " + std::to_string(id) + " outside 0..11"};
  }
  SamplingOptions s = sampling;
  s.crop.output_size =
      std::max(1, crop_size > 0 ? crop_size : s.crop.output_size);
  // The crop's fields and the jitter grid by their names in SamplingOptions
  // ("context_padding must be ...", "jitter 'tilt' range ...").
  return s.Check();
}

std::pair<int64_t, int64_t> ShardRange(int64_t n, int index, int count) {
  return {n * index / count, n * (index + 1) / count};
}

std::string FileFingerprint(const std::string& path, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    *error = path + ": cannot read";
    return "";
  }
  // FNV-1a over 64-bit words (then the tail bytes and the size): a
  // fingerprint, not a cryptographic hash.
  uint64_t h = 1469598103934665603ull;
  constexpr uint64_t kPrime = 1099511628211ull;
  std::vector<char> buffer(1 << 20);
  uint64_t size = 0;
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    const size_t n = static_cast<size_t>(in.gcount());
    size += n;
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
      uint64_t word;
      std::memcpy(&word, buffer.data() + i, 8);
      h = (h ^ word) * kPrime;
    }
    for (; i < n; ++i) h = (h ^ static_cast<unsigned char>(buffer[i])) * kPrime;
  }
  h = (h ^ size) * kPrime;
  char hex[40];
  std::snprintf(hex, sizeof(hex), "fnv1a64:%016llx",
                static_cast<unsigned long long>(h));
  return hex;
}

// ----------------------------------------------------------------- report

std::string CacheBuildReport::Summary() const {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(1);
  switch (outcome) {
    case BuildOutcome::kAlreadyComplete:
      s << "cache: " << out << " is already complete (" << rows
        << " rows); nothing to do\n";
      return s.str();
    case BuildOutcome::kComplete:
      s << "cache: wrote " << out << ": " << rows << " rows x " << feature_dim
        << " features\n";
      break;
    case BuildOutcome::kStopped:
      s << "cache: stopped after " << batches << " batches (max_batches); "
        << rows << " rows in " << out
        << ".partial: run the same command again to continue\n";
      break;
    case BuildOutcome::kInterrupted:
      s << "cache: interrupted; " << rows << " rows in " << out
        << ".partial: run the same command again to resume\n";
      break;
  }
  s << "  objects: " << objects << " in this shard (from " << shard_begin
    << "), " << objects_total << " in the split\n";
  if (resumed_rows > 0) s << "  resumed from " << resumed_rows << " rows\n";
  s << "  " << rows_this_run() << " rows in " << run_seconds
    << " s: " << rows_per_second() << " rows/s (batch " << batch_size
    << ", input " << input_size << "x" << input_size << "); forward "
    << forward_seconds << " s";
  if (forward_seconds > 0)
    s << " = " << rows_this_run() / forward_seconds << " rows/s bare";
  s << ", writing " << write_seconds << " s, waiting for input " << wait_seconds
    << " s; input thread CPU " << input_cpu_seconds << " s\n";
  if (!skipped.empty()) {
    s << "  skipped " << skipped.Total() << " objects:\n" << skipped.Summary();
  }
  if (!notes.empty())
    s << "  reduced grids (" << notes.Total() << " objects):\n"
      << notes.Summary();
  if (!filtered.empty()) {
    s << "  left out by the sample filter (" << filtered.Total()
      << " objects):\n"
      << filtered.Summary();
  }
  return s.str();
}

nlohmann::json CacheBuildReport::ToJson() const {
  const char* names[] = {"complete", "already_complete", "stopped",
                         "interrupted"};
  nlohmann::json j;
  j["outcome"] = names[static_cast<int>(outcome)];
  j["out"] = out;
  j["objects_total"] = objects_total;
  j["objects"] = objects;
  j["shard_begin"] = shard_begin;
  j["rows"] = rows;
  j["resumed_rows"] = resumed_rows;
  j["batches"] = batches;
  j["feature_dim"] = feature_dim;
  j["batch_size"] = batch_size;
  j["input_size"] = input_size;
  j["skipped"] = skipped.ToJson();
  j["notes"] = notes.ToJson();
  j["filtered"] = filtered.ToJson();
  j["setup_seconds"] = setup_seconds;
  j["run_seconds"] = run_seconds;
  j["forward_seconds"] = forward_seconds;
  j["write_seconds"] = write_seconds;
  j["wait_seconds"] = wait_seconds;
  j["input_cpu_seconds"] = input_cpu_seconds;
  j["run_cpu_seconds"] = run_cpu_seconds;
  j["first_forward_seconds"] = first_forward_seconds;
  j["first_commit_seconds"] = first_commit_seconds;
  j["omp_wait_policy"] = omp_wait_policy;
  j["rows_per_second"] = rows_per_second();
  return j;
}

// ------------------------------------------------------------------ build

namespace {

// One run of BuildFeatureCache. Its steps, in order, are the methods below
// Build(); what they share (the objects, the model, the identity, the
// writer, the resume position) are the members.
class CacheRun {
 public:
  CacheRun(const CacheBuildOptions& options, CacheBuildReport* report)
      : options_(options),
        report_(report),
        partial_(FeatureCacheWriter::PartialPath(options.out)),
        batch_size_(options.batch_size) {}

  bool Build(std::string* error) {
    const Clock::time_point setup_start = Clock::now();
    *report_ = CacheBuildReport();
    report_->out = options_.out;
    report_->omp_wait_policy = util::OpenMpWaitPolicy();
    if (!util::OptionsValid(options_.Check(), error)) return false;
    if (!ListObjects(error) || !LoadModel(error) || !LoadCad(error) ||
        !MakeIdentity(error)) {
      return false;
    }
    bool complete = false;
    if (!CheckFinishedOutput(&complete, error)) return false;
    if (complete) {
      report_->setup_seconds = SecondsSince(setup_start);
      return true;
    }
    if (!OpenWriter(error) || !FindResumePosition(error)) return false;
    bool finished = false;
    if (!RunPipeline(setup_start, &finished, error)) return false;
    return Finish(finished, error);
  }

 private:
  // The dataset's objects of the split and filter, and this shard's range.
  bool ListObjects(std::string* error) {
    data::DatasetOptions dataset_options;
    for (int id : options_.class_ids)
      dataset_options.classes.push_back(data::Pascal3dClasses()[id]);
    if (!data::LoadDataset(options_.dataset, dataset_options, &dataset_, error))
      return false;
    data::SampleFilter filter;
    data::SampleFilterByName(options_.filter, &filter);
    if (!options_.split.empty()) filter.splits = {options_.split};
    filter.class_ids = options_.class_ids;
    data::SkipCounter filtered;
    if (!data::ListSamples(dataset_, filter, &objects_, error, &filtered,
                           /*drop_missing_splits=*/options_.split.empty())) {
      *error = options_.dataset + ": " + *error;
      return false;
    }
    report_->filtered = FromSkipCounter(filtered);
    if (objects_.empty()) {
      *error = options_.dataset + ": split '" +
               (options_.split.empty() ? "(default)" : options_.split) +
               "' with filter=" + options_.filter + " has no objects" +
               (filtered.empty()
                    ? ""
                    : " (left out: " + std::to_string(filtered.Total()) + ")");
      return false;
    }
    if (objects_.size() > static_cast<size_t>(INT32_MAX)) {
      *error = options_.dataset +
               ": more objects than /source_index (int32) can hold";
      return false;
    }
    report_->objects_total = static_cast<int64_t>(objects_.size());
    std::tie(shard_begin_, shard_end_) = ShardRange(
        report_->objects_total, options_.shard_index, options_.num_shards);
    report_->shard_begin = shard_begin_;
    report_->objects = shard_end_ - shard_begin_;
    if (report_->objects == 0) {
      *error = "shard_index=" + std::to_string(options_.shard_index) + " of " +
               std::to_string(options_.num_shards) +
               " has no objects (the split has " +
               std::to_string(report_->objects_total) + "): use fewer shards";
      return false;
    }
    return true;
  }

  // The network to the layer, and the sampling at its input size.
  bool LoadModel(std::string* error) {
    if (!LoadFeatureModel(options_, &model_, error)) return false;
    sampling_ = options_.sampling;
    sampling_.crop.output_size = model_.input_size;
    if (sampling_.crop.border == augment::BorderMode::kConstant ||
        sampling_.crop.resize == augment::ResizeMode::kKeepAspectPad) {
      // Fill with the model's mean (BGR order), so fills are 0 at the input.
      const auto& mean = model_.preprocessing.mean;
      if (mean.size() == 3) {
        const bool rgb = model_.preprocessing.channel_order == "RGB";
        sampling_.crop.border_value =
            rgb ? cv::Scalar(mean[2], mean[1], mean[0])
                : cv::Scalar(mean[0], mean[1], mean[2]);
      }
    }
    report_->input_size = model_.input_size;
    report_->feature_dim = model_.feature_dim;
    return true;
  }

  // CAD models for the azimuth homographies, read here (not in the
  // producer thread) so that a missing CAD file is an error up front.
  bool LoadCad(std::string* error) {
    cad_ = std::make_unique<CadLibrary>(dataset_.root);
    if (!sampling_.HasAzimuthShifts()) return true;
    std::set<int> classes;
    for (int64_t i = shard_begin_; i < shard_end_; ++i)
      classes.insert(objects_[i].class_id);
    for (int c : classes) {
      if (!cad_->LoadClass(c, error)) {
        *error +=
            " (azimuth jitter needs the CAD models; use a grid without azimuth "
            "shifts, e.g. azimuth=0, to cache without them)";
        return false;
      }
    }
    return true;
  }

  bool MakeIdentity(std::string* error) {
    CacheMetadata& metadata = identity_.metadata;
    metadata.model = Basename(options_.model);
    metadata.layer = options_.layer;
    metadata.input_size = model_.input_size;
    metadata.augmentation = sampling_.ToJson().dump();
    for (const char* name : data::Pascal3dClasses())
      metadata.class_names.push_back(name);
    metadata.feature_dim = model_.feature_dim;
    metadata.float16 = options_.float16;
    identity_.strings["split"] =
        options_.split.empty() ? "(filter default)" : options_.split;
    identity_.strings["filter"] = options_.filter;
    identity_.strings["classes"] = ClassList(options_.class_ids);
    identity_.strings["model_fingerprint"] =
        FileFingerprint(options_.model, error);
    if (identity_.strings["model_fingerprint"].empty()) return false;
    identity_.strings["objects_fingerprint"] = ObjectsFingerprint(objects_);
    identity_.integers["shard_index"] = options_.shard_index;
    identity_.integers["num_shards"] = options_.num_shards;
    identity_.integers["objects_total"] = report_->objects_total;
    identity_.options = util::ResultFingerprint(options_);
    return true;
  }

  // *complete when options.out is a finished cache of this run (the report
  // then says so); an error when it is one of another run.
  bool CheckFinishedOutput(bool* complete, std::string* error) {
    *complete = false;
    try {
      if (!util::FileExists(options_.out)) return true;
      util::HdfFile file(options_.out, util::HdfFile::Mode::kRead);
      const RunIdentity stored =
          ReadIdentity(file, ReadCacheMetadata(options_.out),
                       IdentityStringKeys(), IdentityIntegerKeys());
      const std::string diff = CompareIdentity(stored, identity_);
      if (!diff.empty()) {
        *error = options_.out + ": exists from a run with other settings (" +
                 diff + "); delete it or choose another output file";
        return false;
      }
      report_->outcome = BuildOutcome::kAlreadyComplete;
      report_->rows = file.GetIntAttribute("/", "num_samples");
      report_->resumed_rows = report_->rows;
      ReadCountsAttribute(file, "skipped", &report_->skipped);
      ReadCountsAttribute(file, "notes", &report_->notes);
      *complete = true;
      return true;
    } catch (const std::exception& e) {
      *error = options_.out + ": exists but is not a readable feature cache (" +
               e.what() + "); delete it or choose another output file";
      return false;
    }
  }

  // The writer: the partial file of this run resumed (with its batch size:
  // batches must keep their composition), or a new one. An unreadable
  // partial file is replaced; one of another run is an error.
  bool OpenWriter(std::string* error) {
    if (util::FileExists(partial_)) {
      std::string unreadable;
      try {
        util::HdfFile file(partial_, util::HdfFile::Mode::kRead);
        const RunIdentity stored =
            ReadIdentity(file, ReadCacheMetadata(partial_),
                         IdentityStringKeys(), IdentityIntegerKeys());
        const std::string diff = CompareIdentity(stored, identity_);
        if (!diff.empty()) {
          *error = partial_ +
                   ": partial cache from a run with other settings (" + diff +
                   "); delete it to start afresh";
          return false;
        }
        if (file.HasAttribute("/", "batch_size")) {
          batch_size_ =
              static_cast<int>(file.GetIntAttribute("/", "batch_size"));
        }
        if (!ReadCountsAttribute(file, "skipped", &report_->skipped) ||
            !ReadCountsAttribute(file, "notes", &report_->notes)) {
          unreadable = "bad skipped/notes attribute";
        }
      } catch (const std::exception& e) {
        unreadable = e.what();
      }
      if (!unreadable.empty()) {
        std::fprintf(stderr,
                     "posereg cache: %s is unreadable (%s); starting afresh\n",
                     partial_.c_str(), unreadable.c_str());
        std::remove(partial_.c_str());
        report_->skipped = ReasonCounts();
        report_->notes = ReasonCounts();
        batch_size_ = options_.batch_size;
      } else {
        if (batch_size_ != options_.batch_size && options_.show_progress) {
          std::fprintf(stderr,
                       "posereg cache: resuming with the interrupted run's "
                       "batch size %d (batch_size=%d ignored: batches must "
                       "keep their composition)\n",
                       batch_size_, options_.batch_size);
        }
        try {
          writer_ =
              FeatureCacheWriter::Resume(options_.out, identity_.metadata);
        } catch (const std::exception& e) {
          *error = e.what();
          return false;
        }
      }
    }
    if (batch_size_ < 1) {
      *error = partial_ + ": batch_size attribute " +
               std::to_string(batch_size_) + " is invalid";
      return false;
    }
    report_->batch_size = batch_size_;
    if (writer_) return true;
    try {
      const fs::path parent = fs::path(options_.out).parent_path();
      if (!parent.empty() && !util::MakeDirectories(parent.string(), error))
        return false;
      const int64_t chunk_rows =
          options_.chunk_rows > 0
              ? options_.chunk_rows
              : DefaultChunkRows(model_.feature_dim, options_.float16);
      writer_ = FeatureCacheWriter::Create(options_.out, identity_.metadata,
                                           chunk_rows);
      util::HdfFile& file = writer_->file();
      WriteIdentity(file, identity_);
      file.SetAttribute("/", "generator", std::string("posereg cache"));
      file.SetAttribute("/", "dataset", AbsolutePath(options_.dataset));
      file.SetAttribute("/", "model_path", AbsolutePath(options_.model));
      file.SetAttribute("/", "batch_size", int64_t{batch_size_});
      file.SetAttribute("/", "shard_begin", shard_begin_);
      file.SetAttribute("/", "shard_objects", report_->objects);
      file.SetAttribute("/", "filtered", report_->filtered.ToJson().dump());
      WriteCounts(file, *report_);
      file.Flush();
    } catch (const std::exception& e) {
      *error = partial_ + ": cannot create the cache: " + e.what();
      return false;
    }
    return true;
  }

  // Resume position: the object and grid index of the next row, from the
  // last row's source object and how many rows it already has.
  bool FindResumePosition(std::string* error) {
    const int64_t resumed_rows = writer_->num_samples();
    report_->resumed_rows = resumed_rows;
    if (resumed_rows == 0) return true;
    std::vector<int32_t> source_index;
    try {
      source_index = writer_->file().ReadInt32("/source_index", nullptr);
    } catch (const std::exception& e) {
      *error = partial_ + ": cannot read /source_index to resume: " + e.what();
      return false;
    }
    source_index.resize(resumed_rows);
    const int32_t last = source_index.back();
    int64_t k = 0;
    while (k < resumed_rows && source_index[resumed_rows - 1 - k] == last) ++k;
    if (last < shard_begin_ || last >= shard_end_) {
      *error =
          partial_ + ": /source_index[" + std::to_string(resumed_rows - 1) +
          "] = " + std::to_string(last) + " outside this shard's objects [" +
          std::to_string(shard_begin_) + ", " + std::to_string(shard_end_) +
          "); delete it to start afresh";
      return false;
    }
    start_object_ = last - shard_begin_;
    start_sample_ = static_cast<int>(k);
    return true;
  }

  // The producer (decoding, augmentation, normalisation), on the pipeline's
  // thread: fills full batches in object order, the last one marked final.
  // A problem it finds ends the stream with *producer_error set, after the
  // batches already delivered.
  void Produce(util::BufferPipeline<Batch>& pipeline, int grid_size,
               std::string* producer_error) {
    const ThreadCpuTimer cpu_timer(&report_->input_cpu_seconds);
    if (options_.input_nice > 0) {
      setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)),
                  options_.input_nice);
    }
    const int side = model_.input_size;
    const int64_t sample_size = 3 * static_cast<int64_t>(side) * side;
    try {
      ObjectSampler sampler(sampling_, cad_.get());
      Batch* batch = pipeline.Acquire();
      if (!batch) return;
      batch->Reset();
      cv::Mat crop;
      for (int64_t p = start_object_; p < report_->objects; ++p) {
        if (pipeline.stopped()) return;
        const data::ObjectSample& object = objects_[shard_begin_ + p];
        const int32_t source_index = static_cast<int32_t>(shard_begin_ + p);
        const int first = p == start_object_ ? start_sample_ : 0;
        SkipReason skip;
        if (!sampler.Load(object, source_index, &skip)) {
          if (first > 0) {
            *producer_error = partial_ + ": object " + object.sample_id +
                              " has rows in the partial file but now fails (" +
                              skip.reason + ": " + skip.detail +
                              "); the dataset changed: delete it";
            return;
          }
          batch->skipped.Add(skip.reason, skip.detail);
          batch->progress_credit += grid_size;
          continue;
        }
        if (first > sampler.size()) {
          *producer_error =
              partial_ + ": object " + object.sample_id + " has " +
              std::to_string(first) + " rows in the partial file but yields " +
              std::to_string(sampler.size()) + " samples now; delete it";
          return;
        }
        if (sampler.has_note() && first == 0) {
          batch->notes.Add(sampler.note().reason, sampler.note().detail);
        }
        batch->progress_credit += grid_size - sampler.size();
        for (int k = first; k < sampler.size(); ++k) {
          sampler.Render(k, &crop);
          NormalizeCrop(crop, model_.preprocessing,
                        batch->input.data() + batch->count * sample_size);
          batch->labels.push_back(sampler.label(k));
          if (++batch->count == batch_size_) {
            if (!pipeline.Deliver(batch)) return;
            batch = pipeline.Acquire();
            if (!batch) return;
            batch->Reset();
          }
        }
      }
      batch->final = true;
      pipeline.Deliver(batch);
    } catch (const std::exception& e) {
      *producer_error = std::string("producer: ") + e.what();
    }
  }

  // The consumer, on the calling thread: the forward pass of every batch
  // and its rows appended, until the final batch (*finished), max_batches
  // or a stop request. Throws what the network or the writer throw.
  void Consume(util::BufferPipeline<Batch>& pipeline, util::Progress* progress,
               Clock::time_point run_start, bool* finished) {
    const int side = model_.input_size;
    while (true) {
      const Clock::time_point wait_start = Clock::now();
      Batch* batch = pipeline.Next();
      if (!batch) return;
      report_->wait_seconds += SecondsSince(wait_start);
      // Only full batches are committed, except the last of the list.
      CHECK(batch->count == batch_size_ || batch->final);
      report_->skipped.Merge(batch->skipped);
      report_->notes.Merge(batch->notes);
      util::HdfFile& file = writer_->file();
      WriteCounts(file, *report_);
      if (batch->count > 0) {
        const Clock::time_point forward_start = Clock::now();
        const network::Tensor input = network::Tensor::View(
            batch->input.data(), network::Shape{batch->count, 3, side, side});
        const network::Tensor& features =
            model_.net->ForwardTo(input, model_.net->num_layers() - 1);
        const double forward_seconds = SecondsSince(forward_start);
        if (report_->batches == 0)
          report_->first_forward_seconds = forward_seconds;
        report_->forward_seconds += forward_seconds;
        const Clock::time_point write_start = Clock::now();
        writer_->Append(batch->labels, features.data());
        report_->write_seconds += SecondsSince(write_start);
      } else {
        file.Flush();
      }
      ++report_->batches;
      if (report_->batches == 1)
        report_->first_commit_seconds = SecondsSince(run_start);
      progress->Add(batch->count + batch->progress_credit);
      const bool last = batch->final;
      pipeline.Release(batch);
      if (last) {
        *finished = true;
        return;
      }
      if (options_.max_batches > 0 &&
          report_->batches >= options_.max_batches) {
        report_->outcome = BuildOutcome::kStopped;
        return;
      }
      if (options_.stop && options_.stop->load()) {
        report_->outcome = BuildOutcome::kInterrupted;
        return;
      }
    }
  }

  // The batches (allocated and touched once), the thread settings, and the
  // producer and the consumer until one of them ends the run.
  bool RunPipeline(Clock::time_point setup_start, bool* finished,
                   std::string* error) {
    const int side = model_.input_size;
    const int num_buffers = options_.prefetch_batches + 2;
    std::vector<Batch> buffers(num_buffers);
    for (Batch& b : buffers) {
      b.input.Resize(network::Shape{batch_size_, 3, side, side});
      std::memset(b.input.data(), 0,
                  sizeof(float) * b.input.size());  // touch once
      b.labels.reserve(batch_size_);
    }
    const int threads_before = omp_get_max_threads();
    if (options_.threads > 0) omp_set_num_threads(options_.threads);
    model_.net->Reserve(batch_size_);
    const int cv_threads = cv::getNumThreads();
    cv::setNumThreads(1);  // crops are small; leave the cores to the forward

    const int grid_size = sampling_.Grid().SampleCount();
    util::Progress::SetEnabled(options_.show_progress);
    util::Progress progress("cache", report_->objects * grid_size,
                            start_object_ * grid_size + start_sample_);
    std::string producer_error, consumer_error;
    report_->setup_seconds = SecondsSince(setup_start);
    const Clock::time_point run_start = Clock::now();
    const double run_cpu_start = ProcessCpuSeconds();
    {
      util::BufferPipeline<Batch> pipeline(
          util::Pointers(buffers), [&](util::BufferPipeline<Batch>& p) {
            Produce(p, grid_size, &producer_error);
          });
      try {
        Consume(pipeline, &progress, run_start, finished);
      } catch (const std::exception& e) {
        consumer_error = partial_ + ": " + e.what();
      }
      pipeline.Finish();  // joins the producer: its timer and error are final
    }
    report_->run_seconds = SecondsSince(run_start);
    report_->run_cpu_seconds = ProcessCpuSeconds() - run_cpu_start;
    cv::setNumThreads(cv_threads);
    if (options_.threads > 0) omp_set_num_threads(threads_before);
    report_->rows = writer_->num_samples();
    if (!consumer_error.empty() || !producer_error.empty()) {
      writer_.reset();
      *error = !consumer_error.empty() ? consumer_error : producer_error;
      return false;
    }
    if (*finished) progress.Finish();
    return true;
  }

  // A finished run's file completed (renamed from the partial one); an
  // unfinished one left resumable.
  bool Finish(bool finished, std::string* error) {
    if (!finished && report_->outcome == BuildOutcome::kComplete) {
      // The producer stopped without a final batch: only through stop.
      report_->outcome = BuildOutcome::kInterrupted;
    }
    if (!finished) {
      writer_.reset();  // closes the partial file, resumable
      return true;
    }
    if (report_->rows == 0) {
      writer_.reset();
      std::remove(partial_.c_str());
      *error = options_.out + ": no samples: all " +
               std::to_string(report_->objects) + " objects were skipped:\n" +
               report_->skipped.Summary();
      return false;
    }
    try {
      writer_->Finish();
    } catch (const std::exception& e) {
      *error = e.what();
      return false;
    }
    report_->outcome = BuildOutcome::kComplete;
    return true;
  }

  const CacheBuildOptions& options_;
  CacheBuildReport* report_;
  const std::string partial_;  // options.out's partial file
  data::Dataset dataset_;
  std::vector<data::ObjectSample> objects_;  // of the split, all shards
  int64_t shard_begin_ = 0, shard_end_ = 0;  // this shard's objects
  ModelInfo model_;
  SamplingOptions sampling_;
  std::unique_ptr<CadLibrary> cad_;
  RunIdentity identity_;
  std::unique_ptr<FeatureCacheWriter> writer_;
  int batch_size_;            // the partial file's when resuming
  int64_t start_object_ = 0;  // resume position within the shard
  int start_sample_ = 0;
};

}  // namespace

bool BuildFeatureCache(const CacheBuildOptions& options,
                       CacheBuildReport* report, std::string* error) {
  CacheRun run(options, report);
  return run.Build(error);
}

// ------------------------------------------------------------------ merge

bool MergeFeatureCaches(const std::vector<std::string>& shards,
                        const std::string& out, MergeReport* report,
                        std::string* error) {
  const Clock::time_point start = Clock::now();
  *report = MergeReport();
  if (shards.empty()) {
    *error = "cache-merge: no shard files given";
    return false;
  }
  if (out.empty()) {
    *error = "cache-merge: no output file given";
    return false;
  }
  if (util::FileExists(out)) {
    *error = out + ": exists; delete it or choose another output file";
    return false;
  }
  struct Shard {
    std::string path;
    RunIdentity identity;
    int64_t rows = 0;
    ReasonCounts skipped, notes, filtered;
    std::string dataset;
  };
  std::vector<Shard> list;
  std::vector<std::string> string_keys = IdentityStringKeys();
  for (const std::string& path : shards) {
    Shard shard;
    shard.path = path;
    try {
      if (!util::FileExists(path)) {
        *error = path + ": not found";
        return false;
      }
      util::HdfFile file(path, util::HdfFile::Mode::kRead);
      const CacheMetadata metadata = ReadCacheMetadata(path);
      if (!file.HasAttribute("/", "complete") ||
          file.GetIntAttribute("/", "complete") != 1) {
        *error = path + ": not a complete cache (attribute complete != 1)";
        return false;
      }
      for (const char* key : {"shard_index", "num_shards", "objects_total"}) {
        if (!file.HasAttribute("/", key)) {
          *error = path + ": attribute " + key +
                   " missing: not a shard written by posereg cache";
          return false;
        }
      }
      shard.identity =
          ReadIdentity(file, metadata, string_keys, IdentityIntegerKeys());
      shard.rows = file.GetIntAttribute("/", "num_samples");
      if (file.Shape("/features")[0] != shard.rows) {
        *error = path + ": /features has " +
                 std::to_string(file.Shape("/features")[0]) +
                 " rows, num_samples says " + std::to_string(shard.rows);
        return false;
      }
      if (!ReadCountsAttribute(file, "skipped", &shard.skipped) ||
          !ReadCountsAttribute(file, "notes", &shard.notes) ||
          !ReadCountsAttribute(file, "filtered", &shard.filtered)) {
        *error = path +
                 ": attribute skipped/notes/filtered is not valid JSON counts";
        return false;
      }
      if (file.HasAttribute("/", "dataset"))
        shard.dataset = file.GetStringAttribute("/", "dataset");
    } catch (const std::exception& e) {
      *error = path + ": " + e.what();
      return false;
    }
    list.push_back(std::move(shard));
  }
  for (size_t i = 1; i < list.size(); ++i) {
    const std::string diff = CompareIdentity(list[0].identity, list[i].identity,
                                             /*compare_shard_index=*/false);
    if (!diff.empty()) {
      *error = list[i].path + ": does not belong to the run of " +
               list[0].path + " (" + diff +
               ", with 'in the file' = " + list[0].path + ")";
      return false;
    }
  }
  const int64_t num_shards = list[0].identity.integers.at("num_shards");
  std::sort(list.begin(), list.end(), [](const Shard& a, const Shard& b) {
    return a.identity.integers.at("shard_index") <
           b.identity.integers.at("shard_index");
  });
  for (size_t i = 0; i < list.size(); ++i) {
    const int64_t index = list[i].identity.integers.at("shard_index");
    if (i > 0 && index == list[i - 1].identity.integers.at("shard_index")) {
      *error = list[i].path + ": shard_index " + std::to_string(index) +
               " also in " + list[i - 1].path;
      return false;
    }
  }
  if (static_cast<int64_t>(list.size()) != num_shards) {
    std::string missing;
    std::set<int64_t> present;
    for (const Shard& s : list)
      present.insert(s.identity.integers.at("shard_index"));
    for (int64_t i = 0; i < num_shards; ++i) {
      if (!present.count(i))
        missing += (missing.empty() ? "" : ", ") + std::to_string(i);
    }
    *error = "cache-merge: the run has " + std::to_string(num_shards) +
             " shards, " + std::to_string(list.size()) + " given" +
             (missing.empty() ? "" : " (missing shard_index " + missing + ")");
    return false;
  }

  // Copy the rows in blocks.
  const CacheMetadata& metadata = list[0].identity.metadata;
  RunIdentity merged = list[0].identity;
  merged.integers["shard_index"] = 0;
  merged.integers["num_shards"] = 1;
  ReasonCounts skipped, notes;
  for (const Shard& s : list) {
    skipped.Merge(s.skipped);
    notes.Merge(s.notes);
  }
  std::remove(FeatureCacheWriter::PartialPath(out).c_str());
  try {
    const fs::path parent = fs::path(out).parent_path();
    if (!parent.empty() && !util::MakeDirectories(parent.string(), error))
      return false;
    auto writer = FeatureCacheWriter::Create(
        out, metadata,
        DefaultChunkRows(metadata.feature_dim, metadata.float16));
    util::HdfFile& file = writer->file();
    WriteIdentity(file, merged);
    file.SetAttribute("/", "generator", std::string("posereg cache-merge"));
    if (!list[0].dataset.empty())
      file.SetAttribute("/", "dataset", list[0].dataset);
    file.SetAttribute("/", "merged_shards", num_shards);
    file.SetAttribute("/", "shard_begin", int64_t{0});
    file.SetAttribute("/", "shard_objects", merged.integers["objects_total"]);
    file.SetAttribute("/", "filtered", list[0].filtered.ToJson().dump());
    file.SetAttribute("/", "skipped", skipped.ToJson().dump());
    file.SetAttribute("/", "notes", notes.ToJson().dump());
    const int64_t block = std::max<int64_t>(
        1,
        (int64_t{8} << 20) / (4 * std::max<int64_t>(metadata.feature_dim, 1)));
    std::vector<CacheSample> samples;
    std::vector<float> features;
    for (const Shard& s : list) {
      util::HdfFile in(s.path, util::HdfFile::Mode::kRead);
      for (int64_t begin = 0; begin < s.rows; begin += block) {
        const int64_t count = std::min(block, s.rows - begin);
        ReadCacheRows(in, begin, count, &samples, &features);
        writer->Append(samples, features.data());
      }
      report->rows += s.rows;
    }
    writer->Finish();
  } catch (const std::exception& e) {
    *error = FeatureCacheWriter::PartialPath(out) + ": " + e.what();
    std::remove(FeatureCacheWriter::PartialPath(out).c_str());
    return false;
  }
  report->num_shards = static_cast<int>(num_shards);
  report->seconds = SecondsSince(start);
  return true;
}

}  // namespace posereg::features
