// The network of the `posereg pretrain` tests (tests/train/pretrainer_test.cc
// for the library, tests/apps/pretrain_cli_test.cc for the command).
#ifndef POSEREG_TESTS_TRAIN_PRETRAIN_TEST_ARCHITECTURE_H_
#define POSEREG_TESTS_TRAIN_PRETRAIN_TEST_ARCHITECTURE_H_

#include <gtest/gtest.h>

#include <string>

#include "src/util/atomic_file.h"

namespace posereg::test_util {

// A small network of the same kind (conv, ReLU, LRN, max pool, inner
// product, dropout) on 32 x 32 crops, so a run takes a few seconds.
inline constexpr char kTinyPretrainArchitecture[] = R"({
  "name": "tiny",
  "input": [3, 32, 32],
  "seed": 0,
  "layers": [
    {"name": "conv1", "type": "convolution", "num_output": 16, "kernel": 5, "stride": 2, "pad": 2,
     "weight_init": {"type": "kaiming_normal"}, "bias_init": {"type": "constant", "value": 0.0}},
    {"name": "relu1", "type": "relu"},
    {"name": "norm1", "type": "lrn", "local_size": 5, "alpha": 0.0005, "beta": 0.75, "k": 2},
    {"name": "pool1", "type": "max_pool", "kernel": 3, "stride": 2, "pad": 0, "round": "ceil"},
    {"name": "conv2", "type": "convolution", "num_output": 32, "kernel": 3, "stride": 1, "pad": 1,
     "weight_init": {"type": "kaiming_normal"}, "bias_init": {"type": "constant", "value": 0.0}},
    {"name": "relu2", "type": "relu"},
    {"name": "pool5", "type": "max_pool", "kernel": 3, "stride": 2, "pad": 0, "round": "ceil"},
    {"name": "fc6", "type": "inner_product", "num_output": 64,
     "weight_init": {"type": "kaiming_normal"}, "bias_init": {"type": "constant", "value": 0.0}},
    {"name": "relu6", "type": "relu"},
    {"name": "drop6", "type": "dropout", "ratio": 0.5},
    {"name": "fc8", "type": "inner_product", "num_output": 5,
     "weight_init": {"type": "kaiming_normal"}, "bias_init": {"type": "constant", "value": 0.0}}
  ]
})";

// kTinyPretrainArchitecture written to <dir>/tiny.json, its path in
// *architecture.
inline void WriteTinyPretrainArchitecture(const std::string& dir,
                                          std::string* architecture) {
  std::string error;
  *architecture = dir + "/tiny.json";
  ASSERT_TRUE(util::WriteFileAtomically(*architecture,
                                        kTinyPretrainArchitecture, &error))
      << error;
}

}  // namespace posereg::test_util

#endif  // POSEREG_TESTS_TRAIN_PRETRAIN_TEST_ARCHITECTURE_H_
