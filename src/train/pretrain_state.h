// What a `posereg pretrain` run keeps between invocations: the checkpoint
// (weights, optimiser state and PretrainState in one HDF5 file, written
// atomically) that a resumed run starts from, and the two CSV logs (per
// epoch, per log_every steps) that ReadPretrainLogs reads back.
#ifndef POSEREG_SRC_TRAIN_PRETRAIN_STATE_H_
#define POSEREG_SRC_TRAIN_PRETRAIN_STATE_H_

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "network/network.h"
#include "network/optimizer.h"
#include "src/train/pretrainer.h"

namespace posereg::train {

// Counters of a window of steps (an epoch, a log row).
struct PretrainCounters {
  double loss_sum = 0;  // sum over steps of the batch mean loss
  int64_t steps = 0;
  int64_t correct = 0;
  int64_t images = 0;
  void Add(double loss, int64_t right, int64_t n) {
    loss_sum += loss;
    ++steps;
    correct += right;
    images += n;
  }
  double loss() const { return steps ? loss_sum / steps : 0; }
  double accuracy() const { return images ? double(correct) / images : 0; }
};

// Everything besides weights and optimiser state that a resumed run needs.
struct PretrainState {
  int64_t step = 0;  // global steps done
  PretrainCounters epoch;
  PretrainCounters window;
  double epoch_seconds = 0;  // of the current epoch, in earlier runs
  double epoch_render_seconds = 0;
  double total_seconds = 0;
  std::vector<PretrainEpochStats> epochs;
  std::vector<PretrainStepLog> step_log;
};

// Writes the checkpoint of a run whose settings are `fingerprint` (its
// JSON text). Throws std::runtime_error on a write failure.
void SaveCheckpoint(const std::string& path, const std::string& fingerprint,
                    network::Network& net, network::Optimizer& optimizer,
                    const PretrainState& state);

// Restores a checkpoint into *net, *optimizer and *state; false with one
// line in *error when it is not a checkpoint of this version or was written
// with other settings than `fingerprint` (naming the first that differs).
bool LoadCheckpoint(const std::string& path, const nlohmann::json& fingerprint,
                    network::Network* net, network::Optimizer* optimizer,
                    PretrainState* state, std::string* error);

// The epoch and step logs of `state`, at o.log_csv and o.steps_csv.
bool WritePretrainCsvs(const PretrainOptions& o, const PretrainState& state,
                       std::string* error);

}  // namespace posereg::train

#endif  // POSEREG_SRC_TRAIN_PRETRAIN_STATE_H_
