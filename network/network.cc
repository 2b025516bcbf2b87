#include "network/network.h"

#include <glog/logging.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace posereg::network {
namespace {

// Parameters are packed densely in the flat buffers (no alignment padding),
// so flat_parameters() is exactly the concatenation of all parameters, of
// size num_parameters(): callers (Ceres) use it as one parameter vector.
constexpr int64_t kParameterAlignElements = 1;

// Portable random numbers (independent of the standard library's
// distributions, so initialisations are identical everywhere).
double Uniform01(std::mt19937_64* rng) {
  return static_cast<double>((*rng)() >> 11) * (1.0 / 9007199254740992.0);
}
double StandardNormal(std::mt19937_64* rng) {  // Box-Muller
  double u1 = Uniform01(rng);
  while (u1 <= 0.0) u1 = Uniform01(rng);
  const double u2 = Uniform01(rng);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

template <typename T>
void InitializeParameter(ParameterT<T>* p, std::mt19937_64* rng) {
  TensorT<T>& v = p->value;
  const InitSpec& init = p->init;
  switch (init.kind) {
    case InitSpec::Kind::kFanInUniform: {
      const double bound = 1.0 / std::sqrt(static_cast<double>(p->fan_in));
      for (int64_t i = 0; i < v.size(); ++i)
        v[i] = static_cast<T>((2.0 * Uniform01(rng) - 1.0) * bound);
      break;
    }
    case InitSpec::Kind::kXavierUniform: {
      const double bound = std::sqrt(6.0 / (p->fan_in + p->fan_out));
      for (int64_t i = 0; i < v.size(); ++i)
        v[i] = static_cast<T>((2.0 * Uniform01(rng) - 1.0) * bound);
      break;
    }
    case InitSpec::Kind::kGaussian:
      for (int64_t i = 0; i < v.size(); ++i)
        v[i] = static_cast<T>(init.value * StandardNormal(rng));
      break;
    case InitSpec::Kind::kKaimingNormal: {
      const double std = std::sqrt(2.0 / p->fan_in);
      for (int64_t i = 0; i < v.size(); ++i)
        v[i] = static_cast<T>(std * StandardNormal(rng));
      break;
    }
    case InitSpec::Kind::kConstant:
      v.Fill(static_cast<T>(init.value));
      break;
  }
}

}  // namespace

template <typename T>
NetworkT<T>::NetworkT(const ArchitectureSpec& spec, Init init) : spec_(spec) {
  std::vector<Shape> shapes;
  std::string error;
  CHECK(InferShapes(spec_, &shapes, &error)) << error;
  Shape in = spec_.input_shape;
  for (size_t i = 0; i < spec_.layers.size(); ++i) {
    layers_.push_back(MakeLayer<T>(spec_.layers[i], in, shapes[i]));
    in = shapes[i];
  }
  const int n = num_layers();
  in_place_.assign(n, false);
  trainable_.assign(n, true);
  activations_.resize(n);
  gradients_.resize(n);
  for (int i = 1; i < n; ++i) {
    in_place_[i] = layers_[i]->SupportsInPlace() &&
                   !layers_[i - 1]->BackwardReadsOutput() && !in_place_[i - 1];
  }
  fuse_relu_.assign(n, false);
  for (int i = 0; i + 1 < n; ++i) {
    fuse_relu_[i] = in_place_[i + 1] &&
                    layers_[i + 1]->type() == LayerType::kRelu &&
                    layers_[i]->CanFuseRelu();
  }
  // Flat parameter layout.
  int64_t total = 0;
  for (auto& layer : layers_)
    for (auto& p : layer->parameters()) {
      total += (p.shape.NumElements() + kParameterAlignElements - 1) /
               kParameterAlignElements * kParameterAlignElements;
    }
  if (total > 0) {
    flat_values_.Resize(Shape{static_cast<int>(total)});
    flat_grads_.Resize(Shape{static_cast<int>(total)});
  }
  int64_t offset = 0;
  for (auto& layer : layers_) {
    for (auto& p : layer->parameters()) {
      p.value = TensorT<T>::View(flat_values_.data() + offset, p.shape);
      p.grad = TensorT<T>::View(flat_grads_.data() + offset, p.shape);
      offset += (p.shape.NumElements() + kParameterAlignElements - 1) /
                kParameterAlignElements * kParameterAlignElements;
      parameters_.push_back(&p);
    }
    for (auto& b : layer->buffers()) buffers_.push_back(&b);
  }
  if (init == Init::kFromSeed) InitializeParameters(spec_.seed);
  SetSeed(spec_.seed);
}

template <typename T>
std::unique_ptr<NetworkT<T>> NetworkT<T>::FromJson(const nlohmann::json& json,
                                                   const std::string& source,
                                                   std::string* error) {
  ArchitectureSpec spec;
  if (!ParseArchitecture(json, source, &spec, error)) return nullptr;
  return std::make_unique<NetworkT<T>>(spec);
}

template <typename T>
std::unique_ptr<NetworkT<T>> NetworkT<T>::FromFile(const std::string& path,
                                                   std::string* error) {
  ArchitectureSpec spec;
  if (!LoadArchitecture(path, &spec, error)) return nullptr;
  return std::make_unique<NetworkT<T>>(spec);
}

template <typename T>
std::unique_ptr<NetworkT<T>> NetworkT<T>::FromFile(
    const std::string& path, const std::string& last_layer,
    std::string* error) {
  ArchitectureSpec spec, cut;
  if (!LoadArchitecture(path, &spec, error)) return nullptr;
  if (!CutArchitecture(spec, last_layer, &cut, error)) {
    *error = path + ": " + *error;
    return nullptr;
  }
  return std::make_unique<NetworkT<T>>(cut);
}

template <typename T>
int NetworkT<T>::LayerIndex(const std::string& name) const {
  const int i = spec_.LayerIndex(name);
  CHECK_GE(i, 0) << spec_.name << ": no layer named '" << name << "'";
  return i;
}

template <typename T>
void NetworkT<T>::Reserve(int max_batch) {
  CHECK_GT(max_batch, 0);
  if (max_batch <= reserved_batch_) return;
  for (int i = 0; i < num_layers(); ++i) {
    if (!in_place_[i])
      activations_[i].Resize(layers_[i]->output_shape().WithBatch(max_batch));
    layers_[i]->Reserve(max_batch);
  }
  reserved_batch_ = max_batch;
}

template <typename T>
void NetworkT<T>::ReserveBackward() {
  if (backward_reserved_batch_ >= reserved_batch_ &&
      (!compute_input_gradient_ ||
       input_gradient_.capacity() >=
           spec_.input_shape.WithBatch(reserved_batch_).NumElements()))
    return;
  for (int i = 0; i < num_layers(); ++i)
    if (!in_place_[i])
      gradients_[i].Resize(
          layers_[i]->output_shape().WithBatch(reserved_batch_));
  if (compute_input_gradient_)
    input_gradient_.Resize(spec_.input_shape.WithBatch(reserved_batch_));
  backward_reserved_batch_ = reserved_batch_;
}

template <typename T>
void NetworkT<T>::SetTraining(bool training) {
  training_ = training;
  for (auto& layer : layers_) layer->SetTraining(training);
}

template <typename T>
void NetworkT<T>::SetSeed(uint64_t seed) {
  for (int i = 0; i < num_layers(); ++i) layers_[i]->SetSeed(seed + i);
}

template <typename T>
void NetworkT<T>::SetTrainable(const std::string& layer, bool trainable) {
  trainable_[LayerIndex(layer)] = trainable;
}

template <typename T>
void NetworkT<T>::SetTrainableUpTo(const std::string& last_layer,
                                   bool trainable) {
  const int last = LayerIndex(last_layer);
  for (int i = 0; i <= last; ++i) trainable_[i] = trainable;
}

template <typename T>
void NetworkT<T>::SetComputeInputGradient(bool compute) {
  compute_input_gradient_ = compute;
}

template <typename T>
void NetworkT<T>::SetBatchShapes(int batch, int last_layer) {
  for (int i = 0; i <= last_layer; ++i) {
    const Shape shape = layers_[i]->output_shape().WithBatch(batch);
    if (in_place_[i]) {
      activations_[i] = TensorT<T>::View(activations_[i - 1].data(), shape);
      if (!gradients_[i - 1].empty() || gradients_[i - 1].capacity() > 0)
        gradients_[i] = TensorT<T>::View(gradients_[i - 1].data(), shape);
    } else {
      activations_[i].Resize(shape);
      if (gradients_[i].capacity() > 0) gradients_[i].Resize(shape);
    }
  }
}

template <typename T>
const TensorT<T>& NetworkT<T>::Forward(const TensorT<T>& input) {
  return ForwardTo(input, num_layers() - 1);
}

template <typename T>
const TensorT<T>& NetworkT<T>::Forward(const TensorT<T>& input,
                                       const std::string& last_layer) {
  return ForwardTo(input, LayerIndex(last_layer));
}

template <typename T>
const TensorT<T>& NetworkT<T>::ForwardTo(const TensorT<T>& input,
                                         int last_layer) {
  CHECK_GE(last_layer, 0);
  CHECK_LT(last_layer, num_layers());
  CHECK_GE(input.rank(), 1);
  const int batch = input.dim(0);
  CHECK_GT(batch, 0);
  CHECK_EQ(input.shape().SampleSize(), spec_.input_shape.NumElements())
      << spec_.name << ": input " << input.shape().ToString()
      << " does not hold samples of " << spec_.input_shape.ToString();
  Reserve(batch);
  batch_ = batch;
  SetBatchShapes(batch, last_layer);
  input_view_ =
      TensorT<T>::View(input.data(), spec_.input_shape.WithBatch(batch));
  const TensorT<T>* x = &input_view_;
  for (int i = 0; i <= last_layer; ++i) {
    if (fuse_relu_[i] && i + 1 <= last_layer) {
      // Layer i applies the ReLU i+1 itself; activations_[i + 1] is a view
      // of activations_[i] (in place), so it already holds the ReLU output.
      layers_[i]->set_fused_relu(true);
      layers_[i]->Forward(*x, &activations_[i]);
      layers_[i]->set_fused_relu(false);
      ++i;
    } else {
      layers_[i]->Forward(*x, &activations_[i]);
    }
    x = &activations_[i];
  }
  last_forward_ = last_layer;
  return activations_[last_layer];
}

template <typename T>
void NetworkT<T>::Backward(const TensorT<T>& grad_output) {
  CHECK_GE(last_forward_, 0) << "Backward before Forward";
  const int last = last_forward_;
  CHECK_EQ(grad_output.size(), activations_[last].size())
      << spec_.name << ": grad_output " << grad_output.shape().ToString()
      << " does not match the output " << activations_[last].shape().ToString();
  // Lowest layer that needs to run.
  int first = 0;
  if (!compute_input_gradient_) {
    first = -1;
    for (int i = 0; i <= last; ++i)
      if (trainable_[i] && !layers_[i]->parameters().empty()) {
        first = i;
        break;
      }
    if (first < 0) return;  // nothing trainable, no input gradient wanted
  }
  ReserveBackward();
  SetBatchShapes(batch_, last);
  if (compute_input_gradient_)
    input_gradient_.Resize(spec_.input_shape.WithBatch(batch_));
  const TensorT<T> dy_last =
      TensorT<T>::View(grad_output.data(), activations_[last].shape());
  for (int i = last; i >= first; --i) {
    const TensorT<T>& x = i > 0 ? activations_[i - 1] : input_view_;
    const TensorT<T>& dy = i == last ? dy_last : gradients_[i];
    TensorT<T>* dx = nullptr;
    if (i > first) {
      dx = &gradients_[i - 1];
    } else if (compute_input_gradient_) {
      dx = &input_gradient_;
    }
    layers_[i]->Backward(x, activations_[i], dy, dx, trainable_[i]);
  }
}

template <typename T>
ParameterT<T>* NetworkT<T>::parameter(const std::string& name) {
  for (ParameterT<T>* p : parameters_)
    if (p->name == name) return p;
  return nullptr;
}

template <typename T>
BufferT<T>* NetworkT<T>::buffer(const std::string& name) {
  for (BufferT<T>* b : buffers_)
    if (b->name == name) return b;
  return nullptr;
}

template <typename T>
std::vector<ParameterT<T>*> NetworkT<T>::LayerParameters(int first_layer,
                                                         int last_layer) {
  std::vector<ParameterT<T>*> result;
  for (int i = std::max(first_layer, 0);
       i <= std::min(last_layer, num_layers() - 1); ++i)
    for (auto& p : layers_[i]->parameters()) result.push_back(&p);
  return result;
}

template <typename T>
int64_t NetworkT<T>::num_parameters() const {
  int64_t n = 0;
  for (const ParameterT<T>* p : parameters_) n += p->value.size();
  return n;
}

template <typename T>
void NetworkT<T>::InitializeParameters(uint64_t seed) {
  std::mt19937_64 rng(seed);
  for (ParameterT<T>* p : parameters_) InitializeParameter(p, &rng);
  for (BufferT<T>* b : buffers_) b->value.Fill(b->initial_value);
}

template class NetworkT<float>;
template class NetworkT<double>;

}  // namespace posereg::network
