#include "src/train/batch_norm_rescale.h"

#include <glog/logging.h>

#include <cmath>

namespace posereg::train {

int RescaleBatchNormInputsToUnitVariance(network::Network* net) {
  int rescaled = 0;
  for (int layer = 1; layer < net->num_layers(); ++layer) {
    if (net->layer(layer).type() != network::LayerType::kBatchNorm ||
        net->layer(layer - 1).type() != network::LayerType::kInnerProduct) {
      continue;
    }
    const std::string& bn = net->layer(layer).name();
    const std::string& fc = net->layer(layer - 1).name();
    network::ParameterT<float>* gamma = net->parameter(bn + ".weight");
    network::ParameterT<float>* weight = net->parameter(fc + ".weight");
    network::ParameterT<float>* bias =
        net->parameter(fc + ".bias");  // may be absent
    network::BufferT<float>* mean = net->buffer(bn + ".running_mean");
    network::BufferT<float>* var = net->buffer(bn + ".running_var");
    // Without a scale parameter the epsilon cannot be compensated exactly.
    if (!gamma || !weight || !mean || !var) continue;
    const int channels = static_cast<int>(var->value.size());
    CHECK_EQ(weight->shape[0], channels) << fc << " feeds " << bn;
    const int64_t inputs = weight->shape[1];
    const double eps = net->layer(layer).spec().epsilon;
    for (int c = 0; c < channels; ++c) {
      const double v = var->value.data()[c];
      if (!(v > 0)) continue;  // a constant channel: nothing to scale by
      const double s = 1.0 / std::sqrt(v);
      float* row = weight->value.data() + c * inputs;
      for (int64_t i = 0; i < inputs; ++i)
        row[i] = static_cast<float>(s * row[i]);
      if (bias)
        bias->value.data()[c] = static_cast<float>(s * bias->value.data()[c]);
      mean->value.data()[c] = static_cast<float>(s * mean->value.data()[c]);
      var->value.data()[c] = 1.0f;
      gamma->value.data()[c] =
          static_cast<float>(gamma->value.data()[c] * std::sqrt(1.0 + eps) /
                             (s * std::sqrt(v + eps)));
      ++rescaled;
    }
  }
  return rescaled;
}

}  // namespace posereg::train
