// Model files: round trips (whole-file and per-group), cut loading,
// metadata, and bad files (wrong shapes, missing or extra tensors, truncated
// and non-HDF5 files, corrupt architectures, non-finite weights) giving one
// clear error and no crash.
#include "network/model_file.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "network/architecture.h"
#include "network/network.h"
#include "src/util/hdf5_file.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::network {
namespace {

using ::testing::HasSubstr;
using util::HdfFile;

class ModelFileTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = temp_dir_.path(); }
  std::string Path(const std::string& name) const {
    return (dir_ / name).string();
  }
  // Files in the test directory (to check that no temporary is left).
  std::vector<std::string> Files() const {
    std::vector<std::string> names;
    for (const auto& e : std::filesystem::directory_iterator(dir_))
      names.push_back(e.path().filename().string());
    return names;
  }
  const test_util::ScopedTempDir temp_dir_{"posereg_model_file_test"};
  std::filesystem::path dir_;
};

ArchitectureSpec SmallHead(int input_dim, std::vector<int> hidden,
                           uint64_t seed) {
  PoseHeadOptions options;
  options.name = "head";
  options.input_dim = input_dim;
  options.hidden = hidden;
  options.seed = seed;
  return PoseHeadSpec(options);
}

// A network with non-trivial BatchNorm statistics (one training forward).
std::unique_ptr<Network> TrainedHead(int input_dim, std::vector<int> hidden,
                                     uint64_t seed) {
  auto net = std::make_unique<Network>(SmallHead(input_dim, hidden, seed));
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.5f, 2.0f);
  Tensor x(Shape{6, input_dim});
  for (int64_t i = 0; i < x.size(); ++i) x[i] = normal(rng);
  net->SetTraining(true);
  net->Forward(x);
  return net;
}

void ExpectSameTensors(Network& a, Network& b) {
  ASSERT_EQ(a.parameters().size(), b.parameters().size());
  for (size_t i = 0; i < a.parameters().size(); ++i) {
    const ParameterT<float>& pa = *a.parameters()[i];
    const ParameterT<float>& pb = *b.parameters()[i];
    EXPECT_EQ(pa.name, pb.name);
    ASSERT_EQ(pa.shape, pb.shape) << pa.name;
    for (int64_t k = 0; k < pa.value.size(); ++k)
      ASSERT_EQ(pa.value[k], pb.value[k]) << pa.name << "[" << k << "]";
  }
  ASSERT_EQ(a.buffers().size(), b.buffers().size());
  for (size_t i = 0; i < a.buffers().size(); ++i) {
    const BufferT<float>& ba = *a.buffers()[i];
    const BufferT<float>& bb = *b.buffers()[i];
    EXPECT_EQ(ba.name, bb.name);
    ASSERT_EQ(ba.value.shape(), bb.value.shape()) << ba.name;
    for (int64_t k = 0; k < ba.value.size(); ++k)
      ASSERT_EQ(ba.value[k], bb.value[k]) << ba.name << "[" << k << "]";
  }
}

TEST_F(ModelFileTest, RoundTripKeepsArchitectureWeightsStatisticsMetadata) {
  auto net = TrainedHead(10, {8, 5}, 3);
  // The forward changed the running statistics away from (0, 1).
  ASSERT_NE(net->buffer("bn1.running_mean")->value[0], 0.0f);
  ModelMetadata metadata;
  metadata.has_preprocessing = true;
  metadata.preprocessing.mean = {103.9, 116.8, 123.7};
  metadata.preprocessing.scale = 0.5;
  metadata.preprocessing.channel_order = "RGB";
  metadata.preprocessing.input_height = 224;
  metadata.preprocessing.input_width = 200;
  metadata.preprocessing.context_padding = 0.125;
  metadata.source = "unit test";
  std::string error;
  ASSERT_TRUE(SaveModel(Path("head.h5"), *net, metadata, &error)) << error;
  EXPECT_THAT(Files(), ::testing::ElementsAre("head.h5"));  // no temporary

  ModelMetadata read;
  auto loaded = LoadModel(Path("head.h5"), &error, &read);
  ASSERT_TRUE(loaded) << error;
  EXPECT_EQ(loaded->spec().name, "head");
  EXPECT_EQ(ArchitectureToJson(loaded->spec()),
            ArchitectureToJson(net->spec()));
  ExpectSameTensors(*net, *loaded);
  EXPECT_TRUE(read.has_preprocessing);
  EXPECT_EQ(read.preprocessing.mean, metadata.preprocessing.mean);
  EXPECT_EQ(read.preprocessing.scale, 0.5);
  EXPECT_EQ(read.preprocessing.channel_order, "RGB");
  EXPECT_EQ(read.preprocessing.input_height, 224);
  EXPECT_EQ(read.preprocessing.input_width, 200);
  EXPECT_EQ(read.preprocessing.context_padding, 0.125);
  EXPECT_EQ(read.source, "unit test");
  // Without a recorded crop the field reads as "not recorded" (negative),
  // and an out-of-range one is refused.
  metadata.preprocessing.context_padding = -1;
  ASSERT_TRUE(SaveModel(Path("no_crop.h5"), *net, metadata, &error)) << error;
  ModelMetadata no_crop;
  ASSERT_TRUE(ReadModelMetadata(Path("no_crop.h5"), &no_crop, &error)) << error;
  EXPECT_LT(no_crop.preprocessing.context_padding, 0);
  metadata.preprocessing.context_padding = 3;
  std::string why;
  EXPECT_FALSE(metadata.preprocessing.Check(3, &why));
  EXPECT_NE(why.find("context_padding"), std::string::npos) << why;

  // Same inference outputs.
  Tensor x(Shape{3, 10});
  for (int64_t i = 0; i < x.size(); ++i) x[i] = std::sin(0.7 * i);
  net->SetTraining(false);
  loaded->SetTraining(false);
  const Tensor y1 = net->Forward(x);
  const Tensor& y2 = loaded->Forward(x);
  for (int64_t i = 0; i < y1.size(); ++i) EXPECT_EQ(y1[i], y2[i]);

  // The file carries the format markers.
  HdfFile file(Path("head.h5"), HdfFile::Mode::kRead);
  EXPECT_EQ(file.GetStringAttribute("/", "format"), "posereg.model");
  EXPECT_EQ(file.GetIntAttribute("/", "version"), 1);
  EXPECT_TRUE(file.Exists("/parameters/fc1.weight"));
  EXPECT_TRUE(file.Exists("/buffers/bn2.running_var"));
  EXPECT_EQ(file.Shape("/parameters/fc1.weight"),
            (std::vector<int64_t>{8, 10}));
}

TEST_F(ModelFileTest, MetadataIsOptional) {
  auto net = TrainedHead(4, {3}, 1);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *net, &error)) << error;
  ModelMetadata read;
  read.has_preprocessing = true;
  ASSERT_TRUE(ReadModelMetadata(Path("m.h5"), &read, &error)) << error;
  EXPECT_FALSE(read.has_preprocessing);
}

TEST_F(ModelFileTest, BadPreprocessingIsRejectedBeforeWriting) {
  std::string error;
  ArchitectureSpec spec;
  ASSERT_TRUE(ParseArchitectureString(
      R"({"name": "c", "input": [3, 8, 8], "layers": [
            {"name": "conv1", "type": "convolution", "num_output": 2,
             "kernel": 3}]})",
      "test", &spec, &error))
      << error;
  auto net = std::make_unique<Network>(spec);
  ModelMetadata metadata;
  metadata.has_preprocessing = true;
  metadata.preprocessing.mean = {1, 2};  // 2 values for 3 channels
  EXPECT_FALSE(SaveModel(Path("m.h5"), *net, metadata, &error));
  EXPECT_THAT(error, HasSubstr("mean has 2 values"));
  metadata.preprocessing.mean = {1, 2, 3};
  metadata.preprocessing.channel_order = "GBR";
  EXPECT_FALSE(SaveModel(Path("m.h5"), *net, metadata, &error));
  EXPECT_THAT(error, HasSubstr("channel_order"));
  EXPECT_TRUE(Files().empty());
}

TEST_F(ModelFileTest, SeveralNetworksInGroupsOfOneFile) {
  auto car = TrainedHead(6, {5}, 11);
  auto chair = TrainedHead(6, {4, 3}, 12);
  {
    HdfFile file(Path("heads.h5"), HdfFile::Mode::kCreate);
    SaveNetwork(file, "/heads/car", *car);
    SaveNetwork(file, "/heads/chair", *car);  // replaced below
    SaveNetwork(file, "/heads/chair", *chair);
  }
  HdfFile file(Path("heads.h5"), HdfFile::Mode::kRead);
  EXPECT_EQ(ListGroups(file, "/heads"),
            (std::vector<std::string>{"car", "chair"}));
  EXPECT_TRUE(ListGroups(file, "/nothing").empty());
  std::string error;
  auto car2 = LoadNetwork<float>(file, "/heads/car", &error);
  ASSERT_TRUE(car2) << error;
  ExpectSameTensors(*car, *car2);
  // The replaced group holds exactly chair's tensors (no stale fc2 of car's
  // shape would pass the name check otherwise).
  auto chair2 = LoadNetwork<float>(file, "/heads/chair", &error);
  ASSERT_TRUE(chair2) << error;
  ExpectSameTensors(*chair, *chair2);
  // Loading car's group into chair's architecture names the mismatch.
  auto wrong = std::make_unique<Network>(chair->spec());
  EXPECT_FALSE(LoadNetworkWeights(file, "/heads/car", wrong.get(), &error));
  EXPECT_THAT(error, HasSubstr("heads.h5: /heads/car: "));
  // A double network loads the float file too.
  auto car_double = LoadNetwork<double>(file, "/heads/car", &error);
  ASSERT_TRUE(car_double) << error;
  EXPECT_EQ(car_double->parameters()[0]->value[3],
            static_cast<double>(car->parameters()[0]->value[3]));
}

TEST_F(ModelFileTest, LoadCutAfterALayer) {
  auto net = TrainedHead(7, {6, 5}, 5);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *net, &error)) << error;
  auto cut = LoadModel(Path("m.h5"), "relu1", &error);
  ASSERT_TRUE(cut) << error;
  EXPECT_EQ(cut->num_layers(), 3);  // fc1, bn1, relu1
  EXPECT_EQ(cut->parameter("fc1.weight")->value[4],
            net->parameter("fc1.weight")->value[4]);
  EXPECT_EQ(cut->buffer("bn1.running_var")->value[2],
            net->buffer("bn1.running_var")->value[2]);
  EXPECT_FALSE(LoadModel(Path("m.h5"), "fc9", &error));
  EXPECT_THAT(error, HasSubstr("no layer named 'fc9'"));
}

TEST_F(ModelFileTest, WrongShapeNamesTensorAndDimension) {
  auto saved = TrainedHead(18, {9}, 1);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("model.h5"), *saved, &error)) << error;

  Network narrower(SmallHead(9, {9}, 1));  // fc1.weight [9, 9] vs [9, 18]
  EXPECT_FALSE(LoadModelWeights(Path("model.h5"), &narrower, &error));
  EXPECT_EQ(error, Path("model.h5") +
                       ": fc1.weight: dimension 1 is 18 in the file, 9 in "
                       "the architecture");

  Network fewer(SmallHead(18, {7}, 1));  // first mismatch: fc1.weight dim 0
  EXPECT_FALSE(LoadModelWeights(Path("model.h5"), &fewer, &error));
  EXPECT_THAT(error,
              HasSubstr("fc1.weight: dimension 0 is 9 in the file, 7 in"));
}

TEST_F(ModelFileTest, RankMismatchIsReported) {
  std::string error;
  ArchitectureSpec conv_spec, fc_spec;
  ASSERT_TRUE(ParseArchitectureString(
      R"({"name": "a", "input": [2, 1, 1], "layers": [
           {"name": "l1", "type": "convolution", "num_output": 3,
            "kernel": 1}]})",
      "a", &conv_spec, &error))
      << error;
  ASSERT_TRUE(ParseArchitectureString(
      R"({"name": "b", "input": [2], "layers": [
           {"name": "l1", "type": "inner_product", "num_output": 3}]})",
      "b", &fc_spec, &error))
      << error;
  Network conv(conv_spec), fc(fc_spec);
  ASSERT_TRUE(SaveModel(Path("conv.h5"), conv, &error)) << error;
  EXPECT_FALSE(LoadModelWeights(Path("conv.h5"), &fc, &error));
  EXPECT_THAT(error, HasSubstr("l1.weight: rank 4 in the file [3,2,1,1], 2 "
                               "in the architecture [3,2]"));
}

TEST_F(ModelFileTest, MissingAndExtraLayers) {
  auto small = TrainedHead(5, {4}, 1);     // fc1 bn1 fc_out
  auto large = TrainedHead(5, {4, 4}, 1);  // + fc2 bn2
  std::string error;
  ASSERT_TRUE(SaveModel(Path("small.h5"), *small, &error)) << error;
  ASSERT_TRUE(SaveModel(Path("large.h5"), *large, &error)) << error;

  Network wants_more(large->spec());
  EXPECT_FALSE(LoadModelWeights(Path("small.h5"), &wants_more, &error));
  EXPECT_THAT(error, HasSubstr("fc2.weight: missing from the file's "
                               "parameters"));

  // The large file's fc_out has another input size, so use a spec with the
  // same first layers only: the extra fc2/bn2 tensors are an error unless
  // allowed.
  Network first_layers(SmallHead(5, {4, 4}, 1));
  LoadOptions strict;
  EXPECT_TRUE(LoadModelWeights(Path("large.h5"), &first_layers, &error))
      << error;
  ArchitectureSpec cut;
  ASSERT_TRUE(CutArchitecture(large->spec(), "relu1", &cut, &error));
  Network prefix(cut);
  EXPECT_FALSE(LoadModelWeights(Path("large.h5"), &prefix, &error, strict));
  EXPECT_THAT(error, HasSubstr("in the file's parameters but not in the "
                               "architecture 'head'"));
  LoadOptions allow;
  allow.allow_extra_tensors = true;
  EXPECT_TRUE(LoadModelWeights(Path("large.h5"), &prefix, &error, allow))
      << error;
  EXPECT_EQ(prefix.parameter("fc1.bias")->value[1],
            large->parameter("fc1.bias")->value[1]);
}

TEST_F(ModelFileTest, MissingBufferIsReported) {
  auto net = TrainedHead(5, {4}, 2);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *net, &error)) << error;
  {
    HdfFile file(Path("m.h5"), HdfFile::Mode::kReadWrite);
    ASSERT_GE(H5Ldelete(file.id(), "/buffers/bn1.running_var", H5P_DEFAULT), 0);
  }
  EXPECT_FALSE(LoadModel(Path("m.h5"), &error));
  EXPECT_THAT(error, HasSubstr("bn1.running_var: missing from the file's "
                               "buffers"));
}

TEST_F(ModelFileTest, NonFiniteWeightIsReported) {
  auto net = TrainedHead(5, {4}, 2);
  net->parameter("fc_out.weight")->value[2] =
      std::numeric_limits<float>::quiet_NaN();
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *net, &error)) << error;
  EXPECT_FALSE(LoadModel(Path("m.h5"), &error));
  EXPECT_THAT(error, HasSubstr("fc_out.weight: element 2 is nan"));
}

TEST_F(ModelFileTest, MissingNonHdfAndForeignFiles) {
  std::string error;
  EXPECT_FALSE(LoadModel(Path("absent.h5"), &error));
  EXPECT_EQ(error, Path("absent.h5") + ": no such file");

  {
    std::ofstream text(Path("text.h5"));
    text << "this is not HDF5\n";
  }
  EXPECT_FALSE(LoadModel(Path("text.h5"), &error));
  EXPECT_THAT(error, HasSubstr("not an HDF5 file"));

  {
    HdfFile other(Path("other.h5"), HdfFile::Mode::kCreate);
    const float v[2] = {1, 2};
    other.Write("/features", {2}, v);
  }
  EXPECT_FALSE(LoadModel(Path("other.h5"), &error));
  EXPECT_THAT(error, HasSubstr("not a posereg model file"));

  {
    HdfFile newer(Path("newer.h5"), HdfFile::Mode::kCreate);
    newer.SetAttribute("/", "format", std::string("posereg.model"));
    newer.SetAttribute("/", "version", int64_t{2});
  }
  EXPECT_FALSE(LoadModel(Path("newer.h5"), &error));
  EXPECT_THAT(error, HasSubstr("version 2 is not supported"));
}

TEST_F(ModelFileTest, CorruptArchitectureIsReported) {
  auto net = TrainedHead(5, {4}, 2);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *net, &error)) << error;
  {
    HdfFile file(Path("m.h5"), HdfFile::Mode::kReadWrite);
    file.WriteStrings("/architecture", {"{\"name\": \"x\", \"input\": [5], "
                                        "\"layers\": [{\"name\": \"fc1\", "
                                        "\"type\": \"inner_prodct\"}]}"});
  }
  EXPECT_FALSE(LoadModel(Path("m.h5"), &error));
  EXPECT_THAT(error, HasSubstr("/architecture"));
  EXPECT_THAT(error, HasSubstr("inner_prodct"));
}

TEST_F(ModelFileTest, TruncatedFilesGiveErrorsNotCrashes) {
  auto net = TrainedHead(40, {30, 20}, 4);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *net, &error)) << error;
  std::ifstream in(Path("m.h5"), std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)),
                          std::istreambuf_iterator<char>());
  ASSERT_GT(bytes.size(), 4000u);
  int failures = 0;
  for (double fraction : {0.0, 0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99}) {
    const size_t size = static_cast<size_t>(fraction * bytes.size());
    {
      std::ofstream out(Path("cut.h5"), std::ios::binary | std::ios::trunc);
      out.write(bytes.data(), size);
    }
    error.clear();
    auto loaded = LoadModel(Path("cut.h5"), &error);
    EXPECT_FALSE(loaded) << "a model truncated to " << size << " of "
                         << bytes.size() << " bytes loaded";
    if (!loaded) {
      ++failures;
      EXPECT_THAT(error, HasSubstr(Path("cut.h5"))) << error;
    }
  }
  EXPECT_EQ(failures, 8);
}

TEST_F(ModelFileTest, SaveIsAtomicAndReplaces) {
  auto first = TrainedHead(5, {4}, 1);
  auto second = TrainedHead(5, {4, 3}, 2);
  std::string error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *first, &error)) << error;
  ASSERT_TRUE(SaveModel(Path("m.h5"), *second, &error)) << error;
  auto loaded = LoadModel(Path("m.h5"), &error);
  ASSERT_TRUE(loaded) << error;
  ExpectSameTensors(*second, *loaded);
  EXPECT_THAT(Files(), ::testing::ElementsAre("m.h5"));
  // Unwritable destination: an error, and nothing left behind.
  EXPECT_FALSE(SaveModel(Path("no/such/dir/m.h5"), *first, &error));
  EXPECT_THAT(error, HasSubstr("no/such/dir/m.h5"));
  EXPECT_THAT(Files(), ::testing::ElementsAre("m.h5"));
}

}  // namespace
}  // namespace posereg::network
