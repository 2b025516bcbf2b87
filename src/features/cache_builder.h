// `posereg cache`: feature caches from a PASCAL3D+-layout dataset and a
// feature network (docs/feature_cache.md).
//
// Pipeline. A producer thread walks the shard's objects in a fixed order,
// reads each image, renders the crops of its augmentation grid
// (object_sampler.h) and writes them, normalised, into a batch buffer; full
// batches go through a bounded queue to the calling thread, which runs the
// network to the requested layer and appends the features and labels to the
// cache file. So decoding and augmentation overlap the forward pass; the
// batch buffers (prefetch_batches + 2 of them) are allocated once and
// recycled.
//
// Order and resume. Rows are written in object order (ListSamples: record,
// then object), each object's samples in grid order (jitter.h), and batch b
// always holds rows [b B, (b + 1) B) of the shard's file. Only whole batches
// are committed, so an interrupted run (Ctrl-C, kill -9, --max_batches)
// leaves "<out>.partial" with a multiple of B rows; running the same command
// again reopens it, finds the object and grid position of the next row from
// the stored /source_index, and continues with batches of the same
// composition: the finished /features are then bit-identical to those of an
// uninterrupted run (the forward pass of a batch is deterministic for a
// given thread count). The batch size is stored in the file and a resumed
// run uses it.
//
// Shards. --num_shards k splits the split's object list (after filtering)
// into k contiguous, nearly equal ranges of objects; shard s takes range s.
// source_index is the object's position in the whole list, so
// MergeFeatureCaches over shards 0..k-1, in shard order, gives the same rows
// in the same order as a single unsharded run.
//
// Robustness. Options, dataset, model and layer are checked before any file
// is written; an unknown layer lists the model's layers, an input size
// mismatch names both sizes. Objects that cannot be sampled (missing or
// unreadable image, degenerate box, box outside the image) are counted as
// skips with their reasons, kept in the file (attribute `skipped`) and
// reported at the end. The output is "<out>.partial" until every row is
// written; only then is it marked complete and renamed, so a file under
// the final name is always finished.
#ifndef POSEREG_SRC_FEATURES_CACHE_BUILDER_H_
#define POSEREG_SRC_FEATURES_CACHE_BUILDER_H_

#include <atomic>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "network/architecture.h"
#include "src/features/object_sampler.h"
#include "src/util/option_error.h"

namespace posereg::features {

struct CacheBuildOptions {
  std::string dataset;  // dataset directory (data::LoadDataset)
  // Split expression ("pascal_train+imagenet_train"); empty: the filter's
  // own splits (paper, vk) or every record (viewpoint).
  std::string split;
  // Object rules: "viewpoint" (any object with a viewpoint, coarse allowed),
  // "paper" (PaperTrainFilter) or "vk" (VkTestFilter).
  std::string filter = "viewpoint";
  std::vector<int> class_ids;  // empty: the 12 classes
  std::string model;           // model file (network/model_file.h)
  std::string layer = "fc6";   // any named layer of the model
  std::string out;             // cache path
  // Augmentation; sampling.crop.output_size is taken from the model (crop
  // size 0), or must equal the model's input side.
  SamplingOptions sampling;
  int crop_size = 0;
  int batch_size = 32;
  int prefetch_batches = 2;  // ready batches the producer may run ahead
  int shard_index = 0;
  int num_shards = 1;
  bool float16 = false;  // store /features as float16
  // HDF5 chunk rows of the datasets; 0: about 1 MB of features per chunk.
  int64_t chunk_rows = 0;
  // Stop after this many batches committed in this run (0: no limit),
  // leaving a resumable partial file (quick runs, tests).
  int64_t max_batches = 0;
  int threads = 0;  // OpenMP threads of the forward pass (0: all)
  int input_nice = 0;
  bool show_progress = true;
  // When set (e.g. from a signal handler) the run stops after the batch in
  // flight, leaving a resumable partial file.
  const std::atomic<bool>* stop = nullptr;

  // Names the offending field and its value, e.g. {"num_shards", "=0 must
  // be >= 1"}.
  util::OptionError Check() const;
  // Every field but stop, by its name (a new field goes here too: the
  // partial and finished files' fingerprint is this JSON,
  // src/util/options_fingerprint.h; they keep it as attribute `options`).
  nlohmann::json ToJson() const;
  // Fields of ToJson() that do not change the cache's rows.
  static const std::vector<std::string>& NonResultFields();
};

enum class BuildOutcome {
  kComplete,         // the cache was finished in this run
  kAlreadyComplete,  // <out> existed, from the same settings: nothing done
  kStopped,          // max_batches reached: partial file kept
  kInterrupted,      // options.stop was set: partial file kept
};

struct CacheBuildReport {
  BuildOutcome outcome = BuildOutcome::kComplete;
  std::string out;
  int64_t objects_total = 0;  // objects of the split after filtering
  int64_t objects = 0;        // objects of this shard
  int64_t shard_begin = 0;    // first object (index into the whole list)
  int64_t rows = 0;           // rows in the file at the end of this run
  int64_t resumed_rows = 0;   // rows found in the partial file
  int64_t batches = 0;        // batches committed in this run
  int64_t feature_dim = 0;
  int batch_size = 0;
  int input_size = 0;
  ReasonCounts filtered;       // objects the filter left out (dataset.h rules)
  ReasonCounts skipped;        // objects that yielded no sample
  ReasonCounts notes;          // objects sampled with a reduced grid
  double setup_seconds = 0;    // dataset, model, checks
  double run_seconds = 0;      // the pipeline (first batch to last write)
  double forward_seconds = 0;  // inside the network's forward
  double write_seconds = 0;    // inside HDF5 appends
  double wait_seconds = 0;     // the forward thread waiting for batches
  // CPU time of the input thread (decoding, cropping, normalising): what
  // the overlap takes from the cores the forward pass could use.
  double input_cpu_seconds = 0;
  // CPU time of the whole process over the pipeline (all threads).
  double run_cpu_seconds = 0;
  // The first batch's forward (it also touches the network's freshly
  // allocated activations: a one-time cost that the bare forward rate of a
  // warmed-up network does not include).
  double first_forward_seconds = 0;
  // From the start of the pipeline to the first committed batch.
  double first_commit_seconds = 0;
  // OMP_WAIT_POLICY as this process runs with it (see
  // src/util/openmp_wait_policy.h; "default" when unset).
  std::string omp_wait_policy;

  int64_t rows_this_run() const { return rows - resumed_rows; }
  double rows_per_second() const {
    return run_seconds > 0 ? rows_this_run() / run_seconds : 0;
  }
  // Human-readable lines: counts, throughput, skips with reasons.
  std::string Summary() const;
  // One JSON object (machine-readable summary).
  nlohmann::json ToJson() const;
};

// The options against their model file (read here): it is a feature network
// (input [3, S, S]), `layer` is one of its layers and crop_size, when set,
// is S. A problem of the file itself names no field. *spec, when given,
// receives the architecture read. BuildFeatureCache checks this too; a
// caller may check it first to report the field its own way.
util::OptionError CheckModelMatches(const CacheBuildOptions& options,
                                    network::ArchitectureSpec* spec = nullptr);

// Builds (or resumes, or finds complete) the cache described by `options`.
// False with one line in *error on bad options, dataset, model, or a write
// failure (a partial file may then remain for a later resume; never a file
// under the final name).
bool BuildFeatureCache(const CacheBuildOptions& options,
                       CacheBuildReport* report, std::string* error);

// Objects [begin, end) of shard `index` of `count` over `n` objects:
// begin = floor(index n / count).
std::pair<int64_t, int64_t> ShardRange(int64_t n, int index, int count);

struct MergeReport {
  int64_t rows = 0;
  int num_shards = 0;
  double seconds = 0;
};

// Joins complete shard caches of one sharded run into `out` (written as
// "<out>.partial", then renamed). The shards may be given in any order;
// they are joined in shard_index order and must be exactly shards
// 0..num_shards-1 of the same run: model (fingerprint), layer, input size,
// augmentation, classes, split, filter and object count must agree, or
// *error names the file and the field. Rows are copied in blocks, so memory
// stays bounded.
bool MergeFeatureCaches(const std::vector<std::string>& shards,
                        const std::string& out, MergeReport* report,
                        std::string* error);

// A 64-bit FNV-1a fingerprint of a file's bytes (size included), as hex;
// empty with *error if the file cannot be read. Stored as model_fingerprint
// so that resumed runs and merged shards are known to use the same model.
std::string FileFingerprint(const std::string& path, std::string* error);

}  // namespace posereg::features

#endif  // POSEREG_SRC_FEATURES_CACHE_BUILDER_H_
