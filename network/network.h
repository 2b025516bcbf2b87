// A sequential network built from an ArchitectureSpec (data/arch/*.json).
//
//   std::string error;
//   auto net = Network::FromFile("data/arch/vggm.json", &error);  // or null
//   net->SetTraining(false);
//   const Tensor& fc6 = net->Forward(images, "fc6");   // [N, 4096]
//
//   // training step (no allocation after the first step at this batch size)
//   const Tensor& y = net->Forward(x);
//   ... loss, dL/dy into grad_y ...
//   net->Backward(grad_y);     // parameter gradients of trainable layers
//   optimizer.Step(...);
//
// Memory: every activation, gradient and workspace is allocated once for the
// largest batch seen (Reserve), and reused for every smaller batch. ReLU layers
// run in place on the previous layer's output when that layer's backward does
// not read its output (conv, inner product, batch norm, pooling), as in Caffe.
// Consequently output(i) of a layer followed by an in-place ReLU holds the
// ReLU's output once the ReLU has run (stop the forward at the layer itself,
// Forward(x, "fc6"), to read its pre-ReLU output). Such a ReLU is fused into
// the layer's forward when the layer can (convolution, inner product, batch
// norm: LayerT::CanFuseRelu) and the forward goes past it: the same values,
// one pass over the activation and one parallel region fewer.
//
// Parameters live in one flat buffer (flat_parameters()), gradients in a
// second one of the same layout; each ParameterT holds views into them.
// Backward writes (does not accumulate) the gradients.
//
// Templated on the scalar: Network (float) in production, NetworkT<double>
// for gradient tests and double evaluation.
#ifndef POSEREG_NETWORK_NETWORK_H_
#define POSEREG_NETWORK_NETWORK_H_

#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "network/architecture.h"
#include "network/layers.h"
#include "network/tensor.h"

namespace posereg::network {

template <typename T>
class NetworkT {
 public:
  // What the constructor puts in the parameters and buffers.
  enum class Init {
    kFromSeed,  // per their InitSpec, from spec.seed
    // Zeros, for a network whose every parameter and buffer is about to be
    // read from a file (LoadNetwork): drawing VGG-M's 100 M random values
    // only to overwrite them took a third of `posereg cache`'s start-up.
    kZeros,
  };
  // `spec` must be valid (as produced by ParseArchitecture or PoseHeadSpec);
  // CHECK-fails otherwise.
  explicit NetworkT(const ArchitectureSpec& spec, Init init = Init::kFromSeed);
  // Parse + build; on bad input returns null and one line in *error.
  static std::unique_ptr<NetworkT> FromJson(const nlohmann::json& json,
                                            const std::string& source,
                                            std::string* error);
  static std::unique_ptr<NetworkT> FromFile(const std::string& path,
                                            std::string* error);
  // Like FromFile, cut after `last_layer` (the later layers are not built).
  static std::unique_ptr<NetworkT> FromFile(const std::string& path,
                                            const std::string& last_layer,
                                            std::string* error);

  NetworkT(const NetworkT&) = delete;
  NetworkT& operator=(const NetworkT&) = delete;

  const ArchitectureSpec& spec() const { return spec_; }
  int num_layers() const { return static_cast<int>(layers_.size()); }
  LayerT<T>& layer(int i) { return *layers_[i]; }
  const LayerT<T>& layer(int i) const { return *layers_[i]; }
  // Index of a named layer; CHECK-fails on an unknown name.
  int LayerIndex(const std::string& name) const;
  const Shape& input_shape() const { return spec_.input_shape; }  // per sample
  const Shape& output_shape(int layer) const {                    // per sample
    return layers_[layer]->output_shape();
  }
  const Shape& output_shape() const { return output_shape(num_layers() - 1); }

  // ---- memory
  // Allocates activations and forward workspaces for batches of up to
  // max_batch (Forward does this on demand). Gradient buffers and backward
  // workspaces are allocated by the first Backward at that capacity.
  void Reserve(int max_batch);
  int reserved_batch() const { return reserved_batch_; }

  // ---- modes
  // Training: batch statistics in BatchNorm (and running-stat updates),
  // random masks in Dropout. Inference: running statistics, identity dropout.
  void SetTraining(bool training);
  bool training() const { return training_; }
  // Reseeds every dropout layer (layer i gets seed + i).
  void SetSeed(uint64_t seed);
  // Frozen layers get no parameter gradients; Backward stops below the lowest
  // trainable layer unless the input gradient is requested.
  void SetTrainable(const std::string& layer, bool trainable);
  // Sets layers [0, last_layer] (inclusive) trainable or frozen.
  void SetTrainableUpTo(const std::string& last_layer, bool trainable);
  bool trainable(int layer) const { return trainable_[layer]; }
  // Whether Backward computes dL/dinput (e.g. a head feeding its gradient
  // into a feature network). Default false.
  void SetComputeInputGradient(bool compute);

  // ---- forward / backward
  // input: [N, input_shape...] or any shape with N = dim(0) and the same
  // per-sample size (e.g. [N, 4096, 1, 1] for a [4096] net). The input must
  // stay alive and unchanged until Backward. Returns the output of the last
  // layer run: [N, output_shape(last)...].
  const TensorT<T>& Forward(const TensorT<T>& input);
  const TensorT<T>& Forward(const TensorT<T>& input,
                            const std::string& last_layer);
  const TensorT<T>& ForwardTo(const TensorT<T>& input, int last_layer);
  // Activation of layer i from the last Forward (see the in-place note).
  const TensorT<T>& output(int layer) const { return activations_[layer]; }
  const TensorT<T>& output(const std::string& layer) const {
    return activations_[LayerIndex(layer)];
  }
  int last_forward_layer() const { return last_forward_; }

  // grad_output = dL/d(output of the last forwarded layer), same shape.
  // Writes the gradients of trainable layers' parameters and, if requested,
  // input_gradient().
  void Backward(const TensorT<T>& grad_output);
  const TensorT<T>& input_gradient() const { return input_gradient_; }
  // dL/d(output of layer i) from the last Backward (not for the last layer,
  // whose gradient is the caller's grad_output).
  const TensorT<T>& output_gradient(int layer) const {
    return gradients_[layer];
  }

  // ---- parameters
  std::vector<ParameterT<T>*>& parameters() { return parameters_; }
  // Null when there is no such parameter ("fc6.weight", "bn1.bias", ...).
  ParameterT<T>* parameter(const std::string& name);
  // Parameters of layers [first_layer, last_layer] (both inclusive), e.g. to
  // build optimiser parameter groups.
  std::vector<ParameterT<T>*> LayerParameters(int first_layer, int last_layer);
  // BatchNorm running statistics etc. (saved with models, not trained).
  std::vector<BufferT<T>*>& buffers() { return buffers_; }
  BufferT<T>* buffer(const std::string& name);
  // All parameters packed densely in parameters() order: a vector of exactly
  // num_parameters() elements (parameter k starts at the sum of the sizes of
  // parameters 0..k-1). Gradients use the same layout.
  TensorT<T>& flat_parameters() { return flat_values_; }
  TensorT<T>& flat_gradients() { return flat_grads_; }
  int64_t num_parameters() const;  // sum of parameter sizes
  void ZeroGradients() { flat_grads_.SetZero(); }
  // Reinitialises all parameters per their InitSpec, and resets buffers.
  void InitializeParameters(uint64_t seed);
  // Copies parameter values and buffers from a network with the same
  // parameter names and shapes, converting the scalar.
  template <typename U>
  void CopyParametersFrom(NetworkT<U>& other) {
    CHECK_EQ(parameters_.size(), other.parameters().size());
    for (size_t i = 0; i < parameters_.size(); ++i) {
      CHECK_EQ(parameters_[i]->name, other.parameters()[i]->name);
      CHECK(parameters_[i]->shape == other.parameters()[i]->shape);
      ConvertTensor(other.parameters()[i]->value, &parameters_[i]->value);
    }
    CHECK_EQ(buffers_.size(), other.buffers().size());
    for (size_t i = 0; i < buffers_.size(); ++i)
      ConvertTensor(other.buffers()[i]->value, &buffers_[i]->value);
  }

 private:
  void ReserveBackward();
  void SetBatchShapes(int batch, int last_layer);

  ArchitectureSpec spec_;
  std::vector<std::unique_ptr<LayerT<T>>> layers_;
  std::vector<bool> in_place_;   // layer i writes into activations_[i-1]
  std::vector<bool> fuse_relu_;  // layer i+1 is an in-place ReLU fused into i
  std::vector<bool> trainable_;
  std::vector<TensorT<T>> activations_;  // [N, output_shape(i)...]
  std::vector<TensorT<T>> gradients_;    // dL/d activations_[i]
  TensorT<T> input_view_;                // the caller's input, reshaped
  TensorT<T> input_gradient_;
  TensorT<T> flat_values_, flat_grads_;
  std::vector<ParameterT<T>*> parameters_;
  std::vector<BufferT<T>*> buffers_;
  int reserved_batch_ = 0;
  int backward_reserved_batch_ = 0;
  int batch_ = 0;
  int last_forward_ = -1;
  bool training_ = true;
  bool compute_input_gradient_ = false;
};

using Network = NetworkT<float>;

}  // namespace posereg::network

#endif  // POSEREG_NETWORK_NETWORK_H_
