// Importing through OpenCV DNN: the PyTorch fixtures exported to ONNX (and
// written as Caffe models by tools/make_network_fixtures.py) load into our
// networks with exactly the fixture's weights, and our forward agrees with
// OpenCV DNN's own forward of the same file, and with PyTorch, to 1e-4
// relative / 1e-6 absolute. Mismatched architectures give one clear error.
//
// Adaptation (see the tool): torch.onnx traces nn.LocalResponseNorm into ~40
// primitive ops (Pad, AveragePool, If) that OpenCV 4.6 cannot parse, so the
// exported model uses the single ONNX LRN op (same definition).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <memory>
#include <opencv2/dnn/all_layers.hpp>
#include <string>
#include <vector>

#include "network/importer.h"
#include "network/model_file.h"
#include "network/network.h"
#include "src/util/hdf5_file.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::network {
namespace {

using ::testing::HasSubstr;
using util::HdfFile;

std::string FixturePath(const std::string& name) {
  return std::string(POSEREG_SOURCE_DIR) + "/tests/fixtures/network/" + name;
}

std::unique_ptr<Network> FixtureNet(const std::string& json) {
  std::string error;
  auto net = Network::FromFile(FixturePath(json), &error);
  EXPECT_TRUE(net) << error;
  return net;
}

Tensor ReadTensor(const HdfFile& file, const std::string& name) {
  std::vector<int64_t> shape;
  const std::vector<float> values = file.ReadFloat(name, &shape);
  Tensor t(Shape::FromVector(std::vector<int>(shape.begin(), shape.end())));
  std::copy(values.begin(), values.end(), t.data());
  return t;
}

cv::Mat ToBlob(const Tensor& t) {
  std::vector<int> dims = t.shape().ToVector();
  cv::Mat blob(static_cast<int>(dims.size()), dims.data(), CV_32F);
  std::copy(t.data(), t.data() + t.size(), blob.ptr<float>());
  return blob;
}

cv::Mat OpenCvForward(cv::dnn::Net& model, const Tensor& input) {
  model.setInput(ToBlob(input));
  return model.forward().clone();
}

// |a - b| <= 1e-6 + 1e-4 |b| elementwise (b = the reference).
void ExpectClose(const float* ours, const float* reference, int64_t size,
                 const std::string& what) {
  int64_t bad = 0, worst = 0;
  double worst_err = -1;
  for (int64_t i = 0; i < size; ++i) {
    const double err = std::abs(double(ours[i]) - reference[i]);
    if (!(err <= 1e-6 + 1e-4 * std::abs(reference[i]))) ++bad;
    if (err > worst_err) {
      worst_err = err;
      worst = i;
    }
  }
  EXPECT_EQ(bad, 0) << what << ": " << bad << " of " << size
                    << " values differ; largest error " << worst_err << " at "
                    << worst << " (ours " << ours[worst] << ", reference "
                    << reference[worst] << ")";
}

// The imported tensors equal the fixture's (initial PyTorch) ones exactly.
void ExpectParametersEqualFixture(Network& net, const std::string& fixture,
                                  const std::string& group) {
  HdfFile file(FixturePath(fixture), HdfFile::Mode::kRead);
  for (ParameterT<float>* p : net.parameters()) {
    const Tensor expected = ReadTensor(file, group + "/parameters/" + p->name);
    ASSERT_EQ(expected.size(), p->value.size()) << p->name;
    for (int64_t i = 0; i < expected.size(); ++i)
      ASSERT_EQ(p->value[i], expected[i]) << p->name << "[" << i << "]";
  }
}

TEST(OnnxImportTest, VggmTinyAgreesWithOpenCvAndPyTorch) {
  auto net = FixtureNet("vggm_tiny.json");
  ASSERT_TRUE(net);
  std::string error;
  ImportSummary summary;
  ASSERT_TRUE(
      ImportOnnx(FixturePath("vggm_tiny.onnx"), net.get(), &error, &summary))
      << error;
  EXPECT_TRUE(summary.matched_by_name);
  ASSERT_EQ(summary.lines.size(), 8u);
  EXPECT_EQ(summary.lines[0], "conv1 <- onnx_node!/conv1/Conv (Convolution)");
  ExpectParametersEqualFixture(*net, "vggm_tiny_parity.h5", "/initial");

  HdfFile file(FixturePath("vggm_tiny_parity.h5"), HdfFile::Mode::kRead);
  const Tensor x = ReadTensor(file, "/input");
  net->SetTraining(false);
  const Tensor& ours = net->Forward(x);

  cv::dnn::Net model = cv::dnn::readNetFromONNX(FixturePath("vggm_tiny.onnx"));
  // OpenCV runs one image at a time here (the export has batch 1).
  for (int n = 0; n < x.dim(0); ++n) {
    const Tensor one = Tensor::View(x.data() + n * x.shape().SampleSize(),
                                    x.shape().WithoutBatch().WithBatch(1));
    const cv::Mat theirs = OpenCvForward(model, one);
    ASSERT_EQ(static_cast<int64_t>(theirs.total()), 10);
    ExpectClose(ours.data() + n * 10, theirs.ptr<float>(), 10,
                "fc8 vs OpenCV DNN, image " + std::to_string(n));
  }
  const Tensor torch = ReadTensor(file, "/outputs/fc8");
  ExpectClose(ours.data(), torch.data(), torch.size(), "fc8 vs PyTorch");
}

TEST(OnnxImportTest, UntransposedGemmLoadsTheSameWeights) {
  // fc7's Gemm stored with transB = 0 and its weight as [in, out].
  auto net = FixtureNet("vggm_tiny.json");
  ASSERT_TRUE(net);
  std::string error;
  ASSERT_TRUE(ImportOnnx(FixturePath("vggm_tiny_gemm_transposed.onnx"),
                         net.get(), &error))
      << error;
  ExpectParametersEqualFixture(*net, "vggm_tiny_parity.h5", "/initial");
}

TEST(OnnxImportTest, PoseHeadBatchNormAgreesWithOpenCv) {
  auto net = FixtureNet("pose_head_tiny.json");
  ASSERT_TRUE(net);
  std::string error;
  ASSERT_TRUE(ImportOnnx(FixturePath("pose_head_tiny.onnx"), net.get(), &error))
      << error;
  // The exported head is the one after 3 Adam steps (non-trivial running
  // statistics).
  ExpectParametersEqualFixture(*net, "pose_head_parity.h5", "/adam");
  HdfFile file(FixturePath("pose_head_parity.h5"), HdfFile::Mode::kRead);
  for (BufferT<float>* b : net->buffers()) {
    const Tensor expected = ReadTensor(file, "/adam/buffers/" + b->name);
    for (int64_t i = 0; i < expected.size(); ++i)
      ASSERT_EQ(b->value[i], expected[i]) << b->name;
  }
  const Tensor x = ReadTensor(file, "/input");
  net->SetTraining(false);
  const Tensor& ours = net->Forward(x);
  cv::dnn::Net model =
      cv::dnn::readNetFromONNX(FixturePath("pose_head_tiny.onnx"));
  for (int n = 0; n < x.dim(0); ++n) {
    const Tensor one = Tensor::View(x.data() + n * 16, Shape{1, 16});
    const cv::Mat theirs = OpenCvForward(model, one);
    ASSERT_EQ(static_cast<int64_t>(theirs.total()), 3);
    ExpectClose(ours.data() + 3 * n, theirs.ptr<float>(), 3,
                "head vs OpenCV, sample " + std::to_string(n));
  }
  const Tensor torch = ReadTensor(file, "/adam/output_eval");
  ExpectClose(ours.data(), torch.data(), torch.size(), "head vs PyTorch");
}

TEST(OnnxImportTest, CaffeVggmTinyAgreesWithOpenCvAndPyTorch) {
  auto net = FixtureNet("vggm_tiny.json");
  ASSERT_TRUE(net);
  std::string error;
  ImportSummary summary;
  ASSERT_TRUE(ImportCaffe(FixturePath("vggm_tiny.prototxt"),
                          FixturePath("vggm_tiny.caffemodel"), net.get(),
                          &error, &summary))
      << error;
  EXPECT_TRUE(summary.matched_by_name);
  ExpectParametersEqualFixture(*net, "vggm_tiny_parity.h5", "/initial");
  HdfFile file(FixturePath("vggm_tiny_parity.h5"), HdfFile::Mode::kRead);
  const Tensor x = ReadTensor(file, "/input");
  net->SetTraining(false);
  const Tensor& ours = net->Forward(x);
  cv::dnn::Net model = cv::dnn::readNetFromCaffe(
      FixturePath("vggm_tiny.prototxt"), FixturePath("vggm_tiny.caffemodel"));
  // OpenCV 4.6's Caffe importer drops lrn_param.k (its LRN layers get
  // bias = 1 whatever the prototxt says; VGG-M has k = 2). Our import takes
  // only weights from the model, so it is not affected; to compare forwards,
  // restore k in OpenCV's layers.
  for (const std::string name : {"norm1", "norm2"}) {
    auto* lrn = dynamic_cast<cv::dnn::LRNLayer*>(
        model.getLayer(model.getLayerId(name)).get());
    ASSERT_NE(lrn, nullptr);
    EXPECT_EQ(lrn->bias, 1.0f) << "OpenCV now reads k: drop this workaround";
    lrn->bias = static_cast<float>(net->layer(net->LayerIndex(name)).spec().k);
  }
  const cv::Mat theirs = OpenCvForward(model, x);
  ASSERT_EQ(static_cast<int64_t>(theirs.total()), ours.size());
  ExpectClose(ours.data(), theirs.ptr<float>(), ours.size(),
              "Caffe model: fc8 vs OpenCV DNN");
  const Tensor torch = ReadTensor(file, "/outputs/fc8");
  ExpectClose(ours.data(), torch.data(), torch.size(), "fc8 vs PyTorch");
}

TEST(OnnxImportTest, CaffeBatchNormWithScaleFactorAndScaleLayer) {
  auto net = FixtureNet("pose_head_tiny.json");
  ASSERT_TRUE(net);
  std::string error;
  ImportSummary summary;
  ASSERT_TRUE(ImportCaffe(FixturePath("pose_head_tiny.prototxt"),
                          FixturePath("pose_head_tiny.caffemodel"), net.get(),
                          &error, &summary))
      << error;
  EXPECT_THAT(summary.lines,
              ::testing::Contains("bn1 <- bn1 (BatchNorm + Scale bn1_scale)"));
  HdfFile file(FixturePath("pose_head_parity.h5"), HdfFile::Mode::kRead);
  // mean*2 / 2 and var*2 / 2 are exact in float.
  for (BufferT<float>* b : net->buffers()) {
    const Tensor expected = ReadTensor(file, "/adam/buffers/" + b->name);
    for (int64_t i = 0; i < expected.size(); ++i)
      ASSERT_EQ(b->value[i], expected[i]) << b->name;
  }
  ExpectParametersEqualFixture(*net, "pose_head_parity.h5", "/adam");
  const Tensor x = ReadTensor(file, "/input");
  net->SetTraining(false);
  const Tensor& ours = net->Forward(x);
  cv::dnn::Net model =
      cv::dnn::readNetFromCaffe(FixturePath("pose_head_tiny.prototxt"),
                                FixturePath("pose_head_tiny.caffemodel"));
  const cv::Mat theirs = OpenCvForward(model, x);
  ASSERT_EQ(static_cast<int64_t>(theirs.total()), ours.size());
  ExpectClose(ours.data(), theirs.ptr<float>(), ours.size(),
              "Caffe head vs OpenCV DNN");
}

TEST(OnnxImportTest, LayersMatchByOrderWhenNamesDiffer) {
  ArchitectureSpec spec;
  std::string error;
  ASSERT_TRUE(LoadArchitecture(FixturePath("vggm_tiny.json"), &spec, &error));
  for (size_t i = 0; i < spec.layers.size(); ++i)
    spec.layers[i].name = "layer" + std::to_string(i);
  Network net(spec);
  ImportSummary summary;
  ASSERT_TRUE(ImportOnnx(FixturePath("vggm_tiny.onnx"), &net, &error, &summary))
      << error;
  EXPECT_FALSE(summary.matched_by_name);
  HdfFile file(FixturePath("vggm_tiny_parity.h5"), HdfFile::Mode::kRead);
  const Tensor fc8 = ReadTensor(file, "/initial/parameters/fc8.weight");
  const ParameterT<float>* ours = net.parameter("layer21.weight");
  ASSERT_NE(ours, nullptr);
  for (int64_t i = 0; i < fc8.size(); ++i) ASSERT_EQ(ours->value[i], fc8[i]);

  Network strict(spec);
  ImportOptions by_name;
  by_name.match = ImportOptions::Match::kByName;
  EXPECT_FALSE(ImportOnnx(FixturePath("vggm_tiny.onnx"), &strict, &error,
                          nullptr, by_name));
  EXPECT_THAT(error, HasSubstr("no layer named 'layer0'"));
}

TEST(OnnxImportTest, MismatchedArchitecturesGiveClearErrors) {
  ArchitectureSpec spec;
  std::string error;
  ASSERT_TRUE(LoadArchitecture(FixturePath("vggm_tiny.json"), &spec, &error));
  const std::string onnx = FixturePath("vggm_tiny.onnx");

  ArchitectureSpec narrow = spec;
  narrow.layers[spec.LayerIndex("fc6")].num_output = 16;
  Network narrow_net(narrow);
  EXPECT_FALSE(ImportOnnx(onnx, &narrow_net, &error));
  EXPECT_THAT(error, HasSubstr("vggm_tiny.onnx: layer 'onnx_node!/fc6/Gemm' "
                               "(InnerProduct) -> 'fc6.weight': weight "
                               "dimension 0 is 32 in the model, 16 in the "
                               "architecture"));

  ArchitectureSpec no_bias = spec;
  no_bias.layers[spec.LayerIndex("conv2")].bias = false;
  Network no_bias_net(no_bias);
  EXPECT_FALSE(ImportOnnx(onnx, &no_bias_net, &error));
  EXPECT_THAT(error, HasSubstr("the model has bias"));

  ArchitectureSpec shorter;
  ASSERT_TRUE(CutArchitecture(spec, "drop7", &shorter, &error));
  Network shorter_net(shorter);
  EXPECT_FALSE(ImportOnnx(onnx, &shorter_net, &error));
  EXPECT_THAT(
      error,
      HasSubstr("'onnx_node!/fc8/Gemm' (InnerProduct) has weights but no "
                "layer of that name"));
  for (LayerSpec& l : shorter.layers) l.name += "_renamed";
  Network renamed_net(shorter);
  EXPECT_FALSE(ImportOnnx(onnx, &renamed_net, &error));
  EXPECT_THAT(error, HasSubstr("has 8 layers with weights"));
  EXPECT_THAT(error, HasSubstr("has 7"));

  // A BatchNorm epsilon that differs from the model's.
  ArchitectureSpec head;
  ASSERT_TRUE(
      LoadArchitecture(FixturePath("pose_head_tiny.json"), &head, &error));
  head.layers[head.LayerIndex("bn2")].epsilon = 1e-3;
  Network head_net(head);
  EXPECT_FALSE(
      ImportOnnx(FixturePath("pose_head_tiny.onnx"), &head_net, &error));
  EXPECT_THAT(error, HasSubstr("'bn2': epsilon is 1e-05 in the model, 0.001 "
                               "in the architecture"));
}

TEST(OnnxImportTest, UnreadableModelFiles) {
  auto net = FixtureNet("vggm_tiny.json");
  ASSERT_TRUE(net);
  std::string error;
  EXPECT_FALSE(ImportOnnx("/nonexistent/model.onnx", net.get(), &error));
  EXPECT_EQ(error, "/nonexistent/model.onnx: no such file");
  const test_util::ScopedTempDir dir("onnx_import_test");
  const std::string garbage = dir.File("garbage.onnx");
  {
    std::ofstream out(garbage);
    out << "not a protobuf at all \x01\x02\x03";
  }
  EXPECT_FALSE(ImportOnnx(garbage, net.get(), &error));
  EXPECT_THAT(error, HasSubstr("OpenCV cannot read the ONNX model"));
  EXPECT_FALSE(ImportCaffe(FixturePath("vggm_tiny.prototxt"), garbage,
                           net.get(), &error));
  EXPECT_THAT(error, HasSubstr("OpenCV cannot read the Caffe model"));
}

TEST(OnnxImportTest, ExportedOpenCvNetworkComputesTheSameForward) {
  for (const std::string json : {"vggm_tiny.json", "pose_head_tiny.json"}) {
    auto net = FixtureNet(json);
    ASSERT_TRUE(net);
    // Non-trivial BatchNorm statistics for the head.
    for (BufferT<float>* b : net->buffers())
      for (int64_t i = 0; i < b->value.size(); ++i)
        b->value[i] = 0.5f + 0.25f * std::sin(float(i));
    std::string error;
    cv::dnn::Net model;
    ASSERT_TRUE(ToOpenCvNet(*net, &model, &error)) << error;
    Tensor x(net->input_shape().WithBatch(3));
    for (int64_t i = 0; i < x.size(); ++i) x[i] = 2 * std::sin(0.37 * i);
    net->SetTraining(false);
    const Tensor& ours = net->Forward(x);
    const cv::Mat theirs = OpenCvForward(model, x);
    ASSERT_EQ(static_cast<int64_t>(theirs.total()), ours.size()) << json;
    ExpectClose(ours.data(), theirs.ptr<float>(), ours.size(),
                json + ": ours vs the exported OpenCV network");
  }
}

}  // namespace
}  // namespace posereg::network
