// Parity with PyTorch 1.13 on the fixtures of tools/make_network_fixtures.py
// (references computed in float64 by PyTorch, stored as float32):
//   vggm_tiny   conv+ReLU+LRN+maxpool(ceil)+conv+grouped conv+fc+dropout in
//               inference mode: layer outputs, gradients of every parameter
//               and of the input for L = 0.5 sum(y^2), parameters after 3
//               Adam steps
//   pose_head   FC-BN1d-ReLU-FC-BN1d-ReLU-FC3-pi*tanh in training mode:
//               output, gradients for L = 0.5 sum((y - t)^2), running
//               statistics, 3 Adam steps with L2 weight decay, inference
//               output after them
// Every value must agree to 1e-4 relative, 1e-6 absolute (np.allclose
// style: |ours - torch| <= 1e-6 + 1e-4 |torch|), for the float network and
// the double one.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "network/model_file.h"
#include "network/network.h"
#include "network/optimizer.h"
#include "src/util/hdf5_file.h"

namespace posereg::network {
namespace {

using util::HdfFile;

constexpr double kRelativeTolerance = 1e-4;
constexpr double kAbsoluteTolerance = 1e-6;

std::string FixturePath(const std::string& name) {
  return std::string(POSEREG_SOURCE_DIR) + "/tests/fixtures/network/" + name;
}

template <typename T>
TensorT<T> ReadTensor(const HdfFile& file, const std::string& name) {
  std::vector<int64_t> shape;
  const std::vector<double> values = file.ReadDouble(name, &shape);
  std::vector<int> dims(shape.begin(), shape.end());
  TensorT<T> t(Shape::FromVector(dims));
  for (size_t i = 0; i < values.size(); ++i) t[i] = static_cast<T>(values[i]);
  return t;
}

// Compares `size` values with the reference dataset `name`; reports the
// number of violations and the worst one.
template <typename T>
void ExpectMatchesReference(const HdfFile& file, const std::string& name,
                            const T* actual, int64_t size,
                            const std::string& what) {
  std::vector<int64_t> shape;
  const std::vector<double> expected = file.ReadDouble(name, &shape);
  ASSERT_EQ(static_cast<int64_t>(expected.size()), size) << what;
  int64_t bad = 0, worst = -1;
  double worst_excess = 0;
  for (int64_t i = 0; i < size; ++i) {
    const double a = static_cast<double>(actual[i]);
    const double e = expected[i];
    const double allowed =
        kAbsoluteTolerance + kRelativeTolerance * std::abs(e);
    const double err = std::abs(a - e);
    if (!(err <= allowed)) {
      ++bad;
      if (!(err / allowed <= worst_excess)) {
        worst_excess = err / allowed;
        worst = i;
      }
    }
  }
  EXPECT_EQ(bad, 0) << what << ": " << bad << " of " << size
                    << " values differ from PyTorch; worst at " << worst
                    << ": ours " << (worst >= 0 ? double(actual[worst]) : 0)
                    << ", torch " << (worst >= 0 ? expected[worst] : 0);
}

template <typename T>
std::unique_ptr<NetworkT<T>> LoadFixtureNet(const std::string& json,
                                            const HdfFile& file) {
  std::string error;
  auto net = NetworkT<T>::FromFile(FixturePath(json), &error);
  EXPECT_TRUE(net) << error;
  if (!net) return nullptr;
  EXPECT_TRUE(LoadNetworkWeights(file, "/initial", net.get(), &error)) << error;
  return net;
}

template <typename T>
std::vector<ParameterGroupT<T>> AllParameters(NetworkT<T>& net,
                                              double weight_decay) {
  ParameterGroupT<T> group;
  group.name = "all";
  group.parameters = net.parameters();
  group.weight_decay = weight_decay;
  return {group};
}

// ---------------------------------------------------------------------------
// vggm_tiny

template <typename T>
void CheckVggmTinyForward() {
  HdfFile file(FixturePath("vggm_tiny_parity.h5"), HdfFile::Mode::kRead);
  auto net = LoadFixtureNet<T>("vggm_tiny.json", file);
  ASSERT_TRUE(net);
  net->SetTraining(false);
  const TensorT<T> x = ReadTensor<T>(file, "/input");
  // Stop the forward at each layer, so that a layer followed by an in-place
  // ReLU is seen before the ReLU, as PyTorch's module output is.
  for (const std::string layer :
       {"pool1", "pool2", "conv4", "pool5", "fc7", "fc8"}) {
    const TensorT<T>& y = net->Forward(x, layer);
    ExpectMatchesReference(file, "/outputs/" + layer, y.data(), y.size(),
                           "output of " + layer);
  }
}

template <typename T>
void CheckVggmTinyGradients() {
  HdfFile file(FixturePath("vggm_tiny_parity.h5"), HdfFile::Mode::kRead);
  auto net = LoadFixtureNet<T>("vggm_tiny.json", file);
  ASSERT_TRUE(net);
  net->SetTraining(false);
  net->SetComputeInputGradient(true);
  const TensorT<T> x = ReadTensor<T>(file, "/input");
  const TensorT<T>& y = net->Forward(x);
  double loss = 0;
  for (int64_t i = 0; i < y.size(); ++i) loss += 0.5 * double(y[i]) * y[i];
  ExpectMatchesReference(file, "/loss", &loss, 1, "loss");
  const TensorT<T> grad_y = y;  // dL/dy = y
  net->Backward(grad_y);
  ASSERT_EQ(net->parameters().size(), 16u);  // 8 weighted layers
  for (ParameterT<T>* p : net->parameters()) {
    ExpectMatchesReference(file, "/gradients/" + p->name, p->grad.data(),
                           p->grad.size(), "dL/d" + p->name);
  }
  ExpectMatchesReference(file, "/input_gradient", net->input_gradient().data(),
                         net->input_gradient().size(), "dL/dinput");
}

template <typename T>
void CheckVggmTinyAdam() {
  HdfFile file(FixturePath("vggm_tiny_parity.h5"), HdfFile::Mode::kRead);
  auto net = LoadFixtureNet<T>("vggm_tiny.json", file);
  ASSERT_TRUE(net);
  net->SetTraining(false);
  const TensorT<T> x = ReadTensor<T>(file, "/input");
  const double lr = file.GetDoubleAttribute("/adam", "lr");
  const int steps = static_cast<int>(file.GetIntAttribute("/adam", "steps"));
  AdamT<T> adam(
      AllParameters(*net, file.GetDoubleAttribute("/adam", "weight_decay")),
      AdamOptions());
  TensorT<T> grad_y;
  for (int step = 0; step < steps; ++step) {
    const TensorT<T>& y = net->Forward(x);
    grad_y = y;
    net->Backward(grad_y);
    adam.Step(lr);
  }
  for (ParameterT<T>* p : net->parameters()) {
    ExpectMatchesReference(file, "/adam/parameters/" + p->name, p->value.data(),
                           p->value.size(), p->name + " after Adam");
  }
}

TEST(TorchParityTest, VggmTinyForwardFloat) { CheckVggmTinyForward<float>(); }
TEST(TorchParityTest, VggmTinyForwardDouble) { CheckVggmTinyForward<double>(); }
TEST(TorchParityTest, VggmTinyGradientsFloat) {
  CheckVggmTinyGradients<float>();
}
TEST(TorchParityTest, VggmTinyGradientsDouble) {
  CheckVggmTinyGradients<double>();
}
TEST(TorchParityTest, VggmTinyAdamFloat) { CheckVggmTinyAdam<float>(); }
TEST(TorchParityTest, VggmTinyAdamDouble) { CheckVggmTinyAdam<double>(); }

// ---------------------------------------------------------------------------
// pose head (BatchNorm in training mode)

template <typename T>
void CheckPoseHeadTraining() {
  HdfFile file(FixturePath("pose_head_parity.h5"), HdfFile::Mode::kRead);
  auto net = LoadFixtureNet<T>("pose_head_tiny.json", file);
  ASSERT_TRUE(net);
  net->SetTraining(true);
  const TensorT<T> x = ReadTensor<T>(file, "/input");
  const TensorT<T> target = ReadTensor<T>(file, "/target");
  const TensorT<T>& y = net->Forward(x);
  ExpectMatchesReference(file, "/output_train", y.data(), y.size(),
                         "training-mode output");
  TensorT<T> grad_y(y.shape());
  double loss = 0;
  for (int64_t i = 0; i < y.size(); ++i) {
    grad_y[i] = y[i] - target[i];
    loss += 0.5 * double(grad_y[i]) * grad_y[i];
  }
  ExpectMatchesReference(file, "/loss", &loss, 1, "loss");
  net->Backward(grad_y);
  ASSERT_EQ(net->parameters().size(), 10u);
  for (ParameterT<T>* p : net->parameters()) {
    // The bias of an FC layer followed by BatchNorm has an exactly zero
    // gradient (training-mode BN is invariant to a per-channel shift of its
    // input: sum_n dL/dx_n = gamma inv_std (sum dy - sum dy - sum(xhat)
    // sum(dy xhat)) / m with sum(xhat) = 0). PyTorch's float64 value is
    // ~1e-16; in float32 it is rounding noise of the size of float epsilon
    // times the layer's gradient scale, so there the test checks that it is
    // zero to that precision instead of comparing noise with noise.
    const bool zero_by_math = std::is_same<T, float>::value &&
                              (p->name == "fc1.bias" || p->name == "fc2.bias");
    if (zero_by_math) {
      const std::string layer = p->name.substr(0, 3);
      const double scale = net->parameter(layer + ".weight")
                               ->grad.vector()
                               .cwiseAbs()
                               .maxCoeff();
      ASSERT_GT(scale, 1e-3);
      EXPECT_LE(p->grad.vector().cwiseAbs().maxCoeff(), 1e-5 * scale)
          << p->name << ": gradient should be zero up to float rounding";
      std::vector<int64_t> shape;
      for (double torch_value :
           file.ReadDouble("/gradients/" + p->name, &shape))
        EXPECT_LE(std::abs(torch_value), 1e-12);  // PyTorch agrees: zero
      continue;
    }
    ExpectMatchesReference(file, "/gradients/" + p->name, p->grad.data(),
                           p->grad.size(), "dL/d" + p->name);
  }
  ASSERT_EQ(net->buffers().size(), 4u);
  for (BufferT<T>* b : net->buffers()) {
    ExpectMatchesReference(file, "/after_forward/buffers/" + b->name,
                           b->value.data(), b->value.size(),
                           b->name + " after one training forward");
  }
}

template <typename T>
void CheckPoseHeadAdam() {
  HdfFile file(FixturePath("pose_head_parity.h5"), HdfFile::Mode::kRead);
  auto net = LoadFixtureNet<T>("pose_head_tiny.json", file);
  ASSERT_TRUE(net);
  net->SetTraining(true);
  const TensorT<T> x = ReadTensor<T>(file, "/input");
  const TensorT<T> target = ReadTensor<T>(file, "/target");
  const double lr = file.GetDoubleAttribute("/adam", "lr");
  const double wd = file.GetDoubleAttribute("/adam", "weight_decay");
  ASSERT_GT(wd, 0);  // the fixture exercises L2 weight decay
  AdamT<T> adam(AllParameters(*net, wd), AdamOptions());
  TensorT<T> grad_y;
  for (int step = 0; step < 3; ++step) {
    const TensorT<T>& y = net->Forward(x);
    grad_y.Resize(y.shape());
    for (int64_t i = 0; i < y.size(); ++i) grad_y[i] = y[i] - target[i];
    net->Backward(grad_y);
    adam.Step(lr);
  }
  for (ParameterT<T>* p : net->parameters()) {
    ExpectMatchesReference(file, "/adam/parameters/" + p->name, p->value.data(),
                           p->value.size(), p->name + " after Adam");
  }
  for (BufferT<T>* b : net->buffers()) {
    ExpectMatchesReference(file, "/adam/buffers/" + b->name, b->value.data(),
                           b->value.size(), b->name + " after 3 steps");
  }
  net->SetTraining(false);
  const TensorT<T>& y = net->Forward(x);
  ExpectMatchesReference(file, "/adam/output_eval", y.data(), y.size(),
                         "inference output after Adam");
}

TEST(TorchParityTest, PoseHeadTrainingFloat) { CheckPoseHeadTraining<float>(); }
TEST(TorchParityTest, PoseHeadTrainingDouble) {
  CheckPoseHeadTraining<double>();
}
TEST(TorchParityTest, PoseHeadAdamFloat) { CheckPoseHeadAdam<float>(); }
TEST(TorchParityTest, PoseHeadAdamDouble) { CheckPoseHeadAdam<double>(); }

}  // namespace
}  // namespace posereg::network
