// The predictor of `posereg predict` (src/train/predictor.h) against the
// feature cache of `posereg cache` (src/features/cache_builder.h) on a
// rendered dataset, with a randomly initialised vggm_small (96 x 96 input)
// and random pose heads:
// - a prediction from (image, box, class) equals PredictRotations on the
//   cached feature of the same object, for the default crop and for
//   non-default crop settings read back from the cache's /augmentation
//   (and differs when the crop settings are not the cache's);
// - flip TTA: the mirrored prediction equals the head on the cached mirror
//   sample "<id>_f", and the result is the geodesic midpoint of the direct
//   prediction and the mapped-back mirrored one;
// - the angles map back to the rotation;
// - one clear error for each bad input.
#include "src/train/predictor.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <random>

#include "network/model_file.h"
#include "network/network.h"
#include "src/data/dataset.h"
#include "src/features/cache_builder.h"
#include "src/features/feature_cache.h"
#include "src/render/dataset_generator.h"
#include "src/so3/distance.h"
#include "src/so3/matrix_fisher.h"
#include "src/so3/pascal3d_camera.h"
#include "src/so3/rotation.h"
#include "src/train/flip_tta.h"
#include "src/train/head_fitter.h"
#include "src/util/atomic_file.h"
#include "tests/fixtures/cache_keys.h"
#include "tests/fixtures/random_model.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::train {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr int kCar = 5, kChair = 6;

using test_util::CacheRowKey;
using test_util::MaxAbsDifference;
using test_util::ObjectKey;

// RGB input, to exercise the channel swap.
void SaveRandomModel(const std::string& path, uint64_t seed,
                     bool with_preprocessing = true) {
  test_util::RandomModelOptions options;
  options.with_preprocessing = with_preprocessing;
  options.channel_order = "RGB";
  std::string error;
  ASSERT_TRUE(test_util::SaveRandomModel(path, seed, &error, options)) << error;
}

// Random heads (one hidden layer with BatchNorm) for the given classes; a
// null head for the class names listed in `without_head`.
void SaveRandomHeads(const std::string& path,
                     const std::vector<std::string>& classes,
                     const std::vector<std::string>& without_head,
                     cost_functions::RotationParam representation,
                     int64_t feature_dim, const std::string& layer = "fc6",
                     std::optional<cost_functions::RotationParam>
                         recorded_representation = std::nullopt) {
  FitOptions o;
  o.hidden = {32};
  o.representation = representation;
  HeadSet heads;
  heads.representation = recorded_representation.value_or(representation);
  heads.class_names = classes;
  heads.feature_layer = layer;
  heads.feature_model = "random";
  heads.feature_dim = feature_dim;
  for (size_t c = 0; c < classes.size(); ++c) {
    const bool skip = std::find(without_head.begin(), without_head.end(),
                                classes[c]) != without_head.end();
    heads.heads.push_back(skip ? nullptr : MakeHead(o, feature_dim, 100 + c));
    // Bin + delta: pose bins at random rotations.
    cost_functions::PoseBinCentres centres;
    std::mt19937 rng(200 + c);
    std::normal_distribution<double> normal(0, 1);
    for (int k = 0; k < cost_functions::NumPoseBins(representation); ++k) {
      const Eigen::Vector4d q(normal(rng), normal(rng), normal(rng),
                              normal(rng));
      centres.push_back(so3::QuaternionToRotation(so3::Vec4<double>(q)));
    }
    heads.pose_bins.push_back(centres);
  }
  SaveHeads(path, heads);
}

class PredictorTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_dir_ = new test_util::ScopedTempDir("posereg_predictor");
    root_ = &root_dir_->path();
    std::string error;
    render::RenderDatasetOptions r;
    r.out_dir = Dataset();
    r.classes = {kCar, kChair};
    r.images_per_class = 3;
    r.split = "train";
    r.seed = 21;
    r.cad_per_class = 2;
    r.image_format = "png";
    r.show_progress = false;
    r.threads = 1;
    r.synth.width = r.synth.height = 120;
    render::RenderDatasetStats stats;
    ASSERT_TRUE(render::RenderDataset(r, &stats, &error)) << error;
    SaveRandomModel(Model(), 7);
    // Default crop, with mirror samples (flip TTA).
    BuildCache(Cache(), [](features::CacheBuildOptions* o) {
      o->sampling.mode = features::AugmentMode::kFlip;
    });
    // Other crop settings: context, letterbox with the mean fill.
    BuildCache(PaddedCache(), [](features::CacheBuildOptions* o) {
      o->sampling.crop.context_padding = 0.2;
      o->sampling.crop.resize = augment::ResizeMode::kKeepAspectPad;
      o->sampling.crop.border = augment::BorderMode::kConstant;
    });
    SaveRandomHeads(Heads(), {"car", "chair"}, {},
                    cost_functions::RotationParam::kAxisAngle, 1024);
    SaveRandomHeads(QuaternionHeads(), {"car", "chair"}, {},
                    cost_functions::RotationParam::kQuaternion, 1024);
    SaveRandomHeads(SixDHeads(), {"car", "chair"}, {},
                    cost_functions::RotationParam::kSixD, 1024);
    SaveRandomHeads(SvdHeads(), {"car", "chair"}, {},
                    cost_functions::RotationParam::kSvd, 1024);
    SaveRandomHeads(BinsHeads(), {"car", "chair"}, {},
                    cost_functions::RotationParam::kBins24, 1024);
    SaveRandomHeads(FisherHeads(), {"car", "chair"}, {},
                    cost_functions::RotationParam::kMatrixFisher, 1024);
    SaveRandomHeads(BinDeltaHeads(), {"car", "chair"}, {},
                    cost_functions::RotationParam::kBinDelta24, 1024);
  }
  static void TearDownTestSuite() {
    delete root_dir_;  // removes the directory
    root_dir_ = nullptr;
    root_ = nullptr;
  }

  template <typename Edit>
  static void BuildCache(const std::string& out, Edit edit) {
    features::CacheBuildOptions o;
    o.dataset = Dataset();
    o.split = "imagenet_train";
    o.model = Model();
    o.layer = "fc6";
    o.out = out;
    o.batch_size = 4;
    o.show_progress = false;
    edit(&o);
    features::CacheBuildReport report;
    std::string error;
    ASSERT_TRUE(features::BuildFeatureCache(o, &report, &error)) << error;
    ASSERT_EQ(report.skipped.Total(), 0) << report.Summary();
  }

  static std::string Dataset() { return *root_ + "/dataset"; }
  static std::string Model() { return *root_ + "/model.h5"; }
  static std::string Cache() { return *root_ + "/flip.h5"; }
  static std::string PaddedCache() { return *root_ + "/padded.h5"; }
  static std::string Heads() { return *root_ + "/heads.h5"; }
  static std::string QuaternionHeads() { return *root_ + "/heads_q.h5"; }
  static std::string SixDHeads() { return *root_ + "/heads_6d.h5"; }
  static std::string SvdHeads() { return *root_ + "/heads_svd.h5"; }
  static std::string BinsHeads() { return *root_ + "/heads_bins24.h5"; }
  static std::string FisherHeads() { return *root_ + "/heads_fisher.h5"; }
  static std::string BinDeltaHeads() { return *root_ + "/heads_bin_delta.h5"; }

  // The dataset's objects by sample id.
  static std::map<std::string, data::ObjectSample> Objects() {
    data::Dataset d;
    std::string error;
    EXPECT_TRUE(
        data::LoadDataset(Dataset(), data::DatasetOptions(), &d, &error))
        << error;
    data::SampleFilter filter;
    filter.splits = {"imagenet_train"};
    std::vector<data::ObjectSample> list;
    EXPECT_TRUE(data::ListSamples(d, filter, &list, &error)) << error;
    // Image ids repeat across classes (car/train_000000, chair/train_000000).
    std::map<std::string, data::ObjectSample> by_id;
    for (const auto& o : list) by_id[ObjectKey(o.class_id, o.sample_id)] = o;
    return by_id;
  }

  static std::unique_ptr<Predictor> MakePredictor(
      const std::string& heads, const augment::CropOptions& crop = {}) {
    PredictorOptions o;
    o.model = Model();
    o.heads = heads;
    o.crop = crop;
    std::string error;
    auto p = Predictor::Create(o, &error);
    EXPECT_TRUE(p) << error;
    return p;
  }

  // The head's rotation on cached row i (the library path of eval/fit).
  static Eigen::Matrix3d CachedPrediction(const HeadSet& heads,
                                          const features::FeatureCache& cache,
                                          int64_t i) {
    const std::string& cls = cache.metadata.class_names[cache.class_ids[i]];
    for (size_t c = 0; c < heads.class_names.size(); ++c) {
      if (heads.class_names[c] == cls) {
        return PredictRotations(heads.heads[c].get(), heads.representation,
                                cache.feature_row(i), 1, 1, nullptr,
                                heads.PoseBinsOf(c))[0];
      }
    }
    ADD_FAILURE() << "no head for " << cls;
    return Eigen::Matrix3d::Identity();
  }

  // Checks Predict against the cached features of every un-mirrored sample.
  static void ExpectPredictionsEqualCache(const std::string& heads_path,
                                          const std::string& cache_path,
                                          const augment::CropOptions& crop) {
    auto predictor = MakePredictor(heads_path, crop);
    ASSERT_TRUE(predictor);
    HeadSet heads = LoadHeads(heads_path);
    const features::FeatureCache cache = features::ReadFeatureCache(cache_path);
    const auto objects = Objects();
    int checked = 0;
    std::vector<Eigen::Matrix3d> seen;
    for (int64_t i = 0; i < cache.num_samples; ++i) {
      const auto it = objects.find(CacheRowKey(cache, i));
      if (it == objects.end()) continue;  // a mirror sample
      const data::ObjectSample& object = it->second;
      const cv::Mat image = cv::imread(object.image_path, cv::IMREAD_COLOR);
      ASSERT_FALSE(image.empty()) << object.image_path;
      Prediction p;
      std::string error;
      const std::string cls = data::Pascal3dClasses()[object.class_id];
      ASSERT_TRUE(
          predictor->Predict(image, object.bbox, cls, false, &p, &error))
          << error;
      const Eigen::Matrix3d expected = CachedPrediction(heads, cache, i);
      EXPECT_LT(MaxAbsDifference(p.rotation, expected), 1e-4)
          << object.sample_id;
      EXPECT_LT(MaxAbsDifference(p.direct, expected), 1e-4) << object.sample_id;
      // The features themselves, relative to their scale.
      cv::Mat crop_image;
      ASSERT_TRUE(predictor->RenderCrop(image, object.bbox, false, &crop_image,
                                        &error));
      const float* f = predictor->Features({crop_image});
      double max_diff = 0, max_abs = 0;
      for (int64_t k = 0; k < cache.metadata.feature_dim; ++k) {
        max_diff = std::max(max_diff,
                            std::abs(double(f[k]) - cache.feature_row(i)[k]));
        max_abs = std::max(max_abs, std::abs(double(cache.feature_row(i)[k])));
      }
      EXPECT_LT(max_diff, 1e-5 * std::max(1.0, max_abs)) << object.sample_id;
      seen.push_back(p.rotation);
      ++checked;
    }
    EXPECT_EQ(checked, 6);
    // The heads are not constant: different objects, different rotations
    // (otherwise the comparison above would prove little).
    double spread = 0;
    for (size_t a = 0; a < seen.size(); ++a) {
      for (size_t b = a + 1; b < seen.size(); ++b) {
        spread = std::max(
            spread, so3::RadToDeg(so3::GeodesicDistance(seen[a], seen[b])));
      }
    }
    EXPECT_GT(spread, 1.0);
  }

  static test_util::ScopedTempDir* root_dir_;
  static const std::string* root_;  // root_dir_'s path
};
test_util::ScopedTempDir* PredictorTest::root_dir_ = nullptr;
const std::string* PredictorTest::root_ = nullptr;

TEST_F(PredictorTest, PredictionEqualsHeadOnCachedFeatureOfTheSameObject) {
  augment::CropOptions crop;
  std::string error;
  ASSERT_TRUE(CropOptionsFromAugmentationJson(
      features::ReadCacheMetadata(Cache()).augmentation, &crop, &error))
      << error;
  ExpectPredictionsEqualCache(Heads(), Cache(), crop);
}

TEST_F(PredictorTest, QuaternionHeadsToo) {
  ExpectPredictionsEqualCache(QuaternionHeads(), Cache(),
                              augment::CropOptions());
}

TEST_F(PredictorTest, SixDAndSvdHeadsToo) {
  ExpectPredictionsEqualCache(SixDHeads(), Cache(), augment::CropOptions());
  ExpectPredictionsEqualCache(SvdHeads(), Cache(), augment::CropOptions());
}

// A classification head's prediction is its bins' centres, from the image as
// from the cached features.
TEST_F(PredictorTest, ClassificationHeadsToo) {
  ExpectPredictionsEqualCache(BinsHeads(), Cache(), augment::CropOptions());
}

// A bin + delta head decodes against its pose bins, which the heads file
// carries: from the image as from the cached features.
TEST_F(PredictorTest, BinDeltaHeadsToo) {
  ExpectPredictionsEqualCache(BinDeltaHeads(), Cache(), augment::CropOptions());
}

// A matrix Fisher head's prediction is its distribution's mode, from the
// image as from the cached features, with the distribution itself: its
// parameter is the head's output, the concentration its proper singular
// values; with flip TTA the parameter is the product's, A1 +
// FlipRotation(A2), and the rotation its mode.
TEST_F(PredictorTest, MatrixFisherHeadsGiveTheirDistribution) {
  ExpectPredictionsEqualCache(FisherHeads(), Cache(), augment::CropOptions());
  auto predictor = MakePredictor(FisherHeads());
  ASSERT_TRUE(predictor);
  const features::FeatureCache cache = features::ReadFeatureCache(Cache());
  const auto objects = Objects();
  const data::ObjectSample& object = objects.at(CacheRowKey(cache, 0));
  const cv::Mat image = cv::imread(object.image_path, cv::IMREAD_COLOR);
  const std::string cls = data::Pascal3dClasses()[object.class_id];
  std::string error;
  Prediction direct, fused;
  ASSERT_TRUE(
      predictor->Predict(image, object.bbox, cls, false, &direct, &error))
      << error;
  ASSERT_TRUE(predictor->Predict(image, object.bbox, cls, true, &fused, &error))
      << error;
  ASSERT_TRUE(direct.fisher_parameter && fused.fisher_parameter);
  const int head = predictor->HeadIndex(cls, &error);
  std::vector<double> outputs;
  predictor->HeadRotation(head, cache.feature_row(0), &outputs);
  ASSERT_EQ(outputs.size(), 9u);
  for (int k = 0; k < 9; ++k)
    EXPECT_NEAR((*direct.fisher_parameter)(k / 3, k % 3), outputs[k], 1e-4);
  EXPECT_LT(
      (direct.concentration - so3::ComputeProperSvd(*direct.fisher_parameter).s)
          .norm(),
      1e-12);
  EXPECT_GT(direct.spread_deg, 0.0);
  // Fused: A1 + FlipRotation(A2), A2 the mirrored crop's output.
  const Eigen::Matrix3d A2 = *fused.fisher_parameter - *direct.fisher_parameter;
  std::vector<double> mirrored_outputs;
  std::vector<cv::Mat> crops(1);
  ASSERT_TRUE(
      predictor->RenderCrop(image, object.bbox, true, &crops[0], &error));
  predictor->HeadRotation(head, predictor->Features(crops), &mirrored_outputs);
  for (int k = 0; k < 9; ++k) {
    EXPECT_NEAR(so3::FlipRotation(A2)(k / 3, k % 3), mirrored_outputs[k], 1e-4);
  }
  EXPECT_LT(MaxAbsDifference(fused.rotation,
                             so3::ProjectToRotation(*fused.fisher_parameter)),
            1e-12);
}

TEST_F(PredictorTest, CropSettingsFromTheCacheReproduceItsFeatures) {
  augment::CropOptions crop;
  std::string error;
  ASSERT_TRUE(CropOptionsFromAugmentationJson(
      features::ReadCacheMetadata(PaddedCache()).augmentation, &crop, &error))
      << error;
  EXPECT_DOUBLE_EQ(crop.context_padding, 0.2);
  EXPECT_EQ(crop.resize, augment::ResizeMode::kKeepAspectPad);
  EXPECT_EQ(crop.border, augment::BorderMode::kConstant);
  ExpectPredictionsEqualCache(Heads(), PaddedCache(), crop);

  // With the default crop instead, the predictions differ from that cache.
  auto wrong = MakePredictor(Heads());
  ASSERT_TRUE(wrong);
  HeadSet heads = LoadHeads(Heads());
  // Written without settings (as files from before they were recorded):
  // they load, with none.
  EXPECT_TRUE(heads.options.is_null());
  const features::FeatureCache cache =
      features::ReadFeatureCache(PaddedCache());
  const auto objects = Objects();
  const data::ObjectSample& object = objects.at(CacheRowKey(cache, 0));
  Prediction p;
  ASSERT_TRUE(wrong->Predict(cv::imread(object.image_path), object.bbox,
                             data::Pascal3dClasses()[object.class_id], false,
                             &p, &error));
  EXPECT_GT(MaxAbsDifference(p.rotation, CachedPrediction(heads, cache, 0)),
            1e-3);
}

TEST_F(PredictorTest, FlipTtaIsTheMidpointOfDirectAndMappedBackMirror) {
  auto predictor = MakePredictor(Heads());
  ASSERT_TRUE(predictor);
  HeadSet heads = LoadHeads(Heads());
  const features::FeatureCache cache = features::ReadFeatureCache(Cache());
  std::map<std::string, int64_t> row;
  for (int64_t i = 0; i < cache.num_samples; ++i)
    row[CacheRowKey(cache, i)] = i;
  int checked = 0;
  for (const auto& [id, object] : Objects()) {
    ASSERT_TRUE(row.count(id) && row.count(id + kMirrorSuffix)) << id;
    const cv::Mat image = cv::imread(object.image_path, cv::IMREAD_COLOR);
    Prediction p;
    std::string error;
    ASSERT_TRUE(predictor->Predict(image, object.bbox,
                                   data::Pascal3dClasses()[object.class_id],
                                   true, &p, &error))
        << error;
    EXPECT_TRUE(p.flip_tta);
    const Eigen::Matrix3d direct = CachedPrediction(heads, cache, row[id]);
    const Eigen::Matrix3d mirrored =
        CachedPrediction(heads, cache, row[id + kMirrorSuffix]);
    EXPECT_LT(MaxAbsDifference(p.direct, direct), 1e-4) << id;
    EXPECT_LT(MaxAbsDifference(p.mirrored, mirrored), 1e-4) << id;
    // Geodesic midpoint of P and FlipRotation(P'): P Exp(Log(P^T Q) / 2).
    const Eigen::Matrix3d back = so3::FlipRotation(mirrored);
    const Eigen::Matrix3d midpoint =
        direct *
        so3::Exp(Eigen::Vector3d(
            0.5 * so3::Log(Eigen::Matrix3d(direct.transpose() * back))));
    EXPECT_LT(MaxAbsDifference(p.rotation, midpoint), 1e-4) << id;
    const double d_total = so3::GeodesicDistance(direct, back);
    EXPECT_NEAR(so3::GeodesicDistance(p.rotation, direct), d_total / 2, 1e-4)
        << id;
    EXPECT_NEAR(so3::GeodesicDistance(p.rotation, back), d_total / 2, 1e-4)
        << id;
    EXPECT_GT(so3::RadToDeg(d_total), 0.5)
        << id << ": mirror predictions should differ";
    ++checked;
  }
  EXPECT_EQ(checked, 6);
}

// The mirrored crop (the cache's flipped warp) is the mirror image of the
// direct crop, pixel for pixel (cv::flip), for the default crop and for the
// letterboxed, padded one.
TEST_F(PredictorTest, MirroredCropIsTheMirrorImageOfTheDirectCrop) {
  augment::CropOptions padded;
  std::string error;
  ASSERT_TRUE(CropOptionsFromAugmentationJson(
      features::ReadCacheMetadata(PaddedCache()).augmentation, &padded,
      &error));
  for (const augment::CropOptions& crop : {augment::CropOptions(), padded}) {
    auto predictor = MakePredictor(Heads(), crop);
    ASSERT_TRUE(predictor);
    for (const auto& [id, object] : Objects()) {
      const cv::Mat image = cv::imread(object.image_path, cv::IMREAD_COLOR);
      cv::Mat direct, mirrored, flipped;
      ASSERT_TRUE(
          predictor->RenderCrop(image, object.bbox, false, &direct, &error));
      ASSERT_TRUE(
          predictor->RenderCrop(image, object.bbox, true, &mirrored, &error));
      cv::flip(direct, flipped, 1);
      EXPECT_EQ(cv::norm(mirrored, flipped, cv::NORM_INF), 0) << id;
      EXPECT_GT(cv::norm(mirrored, direct, cv::NORM_INF), 0) << id;
    }
  }
}

TEST_F(PredictorTest, AnglesMapBackToTheRotation) {
  auto predictor = MakePredictor(Heads());
  ASSERT_TRUE(predictor);
  for (const auto& [id, object] : Objects()) {
    for (bool tta : {false, true}) {
      Prediction p;
      std::string error;
      ASSERT_TRUE(predictor->Predict(cv::imread(object.image_path), object.bbox,
                                     data::Pascal3dClasses()[object.class_id],
                                     tta, &p, &error));
      const Eigen::Matrix3d rebuilt = so3::ViewpointToRotation(
          so3::DegToRad(p.azimuth_deg), so3::DegToRad(p.elevation_deg),
          so3::DegToRad(p.theta_deg));
      EXPECT_LT(MaxAbsDifference(rebuilt, p.rotation), 1e-9) << id;
      EXPECT_GE(p.azimuth_deg, 0);
      EXPECT_LT(p.azimuth_deg, 360);
      EXPECT_LE(std::abs(p.elevation_deg), 90);
      EXPECT_LE(std::abs(p.theta_deg), 180);
    }
  }
}

TEST_F(PredictorTest, AugmentationJsonRoundTrip) {
  features::SamplingOptions s;
  s.crop.context_padding = 0.125;
  s.crop.resize = augment::ResizeMode::kKeepAspectContext;
  s.crop.border = augment::BorderMode::kConstant;
  s.crop.border_value = cv::Scalar(1, 2, 3);
  s.crop.interpolation = cv::INTER_CUBIC;
  s.crop.output_size = 77;
  augment::CropOptions crop;
  std::string error;
  ASSERT_TRUE(CropOptionsFromAugmentationJson(s.ToJson().dump(), &crop, &error))
      << error;
  EXPECT_DOUBLE_EQ(crop.context_padding, 0.125);
  EXPECT_EQ(crop.resize, augment::ResizeMode::kKeepAspectContext);
  EXPECT_EQ(crop.border, augment::BorderMode::kConstant);
  EXPECT_EQ(crop.border_value, cv::Scalar(1, 2, 3));
  EXPECT_EQ(crop.interpolation, cv::INTER_CUBIC);
  EXPECT_EQ(crop.output_size, 77);

  augment::CropOptions untouched;
  untouched.context_padding = 0.5;
  EXPECT_FALSE(CropOptionsFromAugmentationJson("not json", &untouched, &error));
  EXPECT_THAT(error, HasSubstr("not a JSON object"));
  EXPECT_FALSE(CropOptionsFromAugmentationJson(R"({"resize": "stretch"})",
                                               &untouched, &error));
  EXPECT_THAT(error, HasSubstr("resize"));
  EXPECT_DOUBLE_EQ(untouched.context_padding, 0.5);
}

TEST_F(PredictorTest, BadInputGivesOneClearError) {
  const std::string dir = *root_ + "/bad";
  fs::create_directories(dir);
  std::string error;
  auto create = [&](const std::string& model, const std::string& heads) {
    PredictorOptions o;
    o.model = model;
    o.heads = heads;
    error.clear();
    return Predictor::Create(o, &error);
  };
  EXPECT_FALSE(create(dir + "/missing.h5", Heads()));
  EXPECT_THAT(error, HasSubstr("missing.h5: model file not found"));
  EXPECT_FALSE(create(Model(), dir + "/nothing.h5"));
  EXPECT_THAT(error, HasSubstr("nothing.h5: heads file not found"));
  // Not a heads file (a model file).
  EXPECT_FALSE(create(Model(), Model()));
  EXPECT_THAT(error, HasSubstr("not a posereg heads file"));
  // Heads for another feature layer, whose size differs (pool5 of vggm_small
  // is not 1024-dimensional).
  SaveRandomHeads(dir + "/pool5.h5", {"car"}, {},
                  cost_functions::RotationParam::kAxisAngle, 1024, "pool5");
  EXPECT_FALSE(create(Model(), dir + "/pool5.h5"));
  EXPECT_THAT(error, HasSubstr("feature_dim 1024"));
  EXPECT_THAT(error, HasSubstr("cut after pool5 gives"));
  // A feature layer the model lacks.
  SaveRandomHeads(dir + "/fc9.h5", {"car"}, {},
                  cost_functions::RotationParam::kAxisAngle, 1024, "fc9");
  EXPECT_FALSE(create(Model(), dir + "/fc9.h5"));
  EXPECT_THAT(error, HasSubstr("feature_layer 'fc9' is not a layer"));
  // Heads whose output size does not fit the recorded representation (4
  // quaternion outputs read as 6D).
  SaveRandomHeads(dir + "/mislabelled.h5", {"car"}, {},
                  cost_functions::RotationParam::kQuaternion, 1024, "fc6",
                  cost_functions::RotationParam::kSixD);
  EXPECT_FALSE(create(Model(), dir + "/mislabelled.h5"));
  EXPECT_THAT(error, HasSubstr("head output size 4 does not fit "
                               "representation 6d (6 outputs)"));
  // A model without input normalisation.
  SaveRandomModel(dir + "/bare.h5", 3, false);
  EXPECT_FALSE(create(dir + "/bare.h5", Heads()));
  EXPECT_THAT(error, HasSubstr("no /preprocessing"));

  SaveRandomHeads(dir + "/car_only.h5", {"car", "chair"}, {"chair"},
                  cost_functions::RotationParam::kAxisAngle, 1024);
  auto predictor = create(Model(), dir + "/car_only.h5");
  ASSERT_TRUE(predictor) << error;
  const cv::Mat image(100, 120, CV_8UC3, cv::Scalar(90, 120, 150));
  Prediction p;
  EXPECT_FALSE(
      predictor->Predict(image, {10, 10, 50, 50}, "chair", false, &p, &error));
  EXPECT_THAT(error, HasSubstr("no head for class 'chair'"));
  EXPECT_FALSE(
      predictor->Predict(image, {10, 10, 50, 50}, "truck", false, &p, &error));
  EXPECT_THAT(error, HasSubstr("unknown class 'truck'"));
  EXPECT_FALSE(
      predictor->Predict(image, {50, 10, 10, 50}, "car", false, &p, &error));
  EXPECT_FALSE(error.empty());
  EXPECT_FALSE(
      predictor->Predict(image, {130, 10, 150, 50}, "car", false, &p, &error));
  EXPECT_FALSE(error.empty());
  const cv::Mat gray(100, 120, CV_8UC1, cv::Scalar(0));
  EXPECT_FALSE(
      predictor->Predict(gray, {10, 10, 50, 50}, "car", false, &p, &error));
  EXPECT_THAT(error, HasSubstr("8-bit, 3-channel"));
  // A box partly outside the image is cropped with the border, as in the cache.
  EXPECT_TRUE(
      predictor->Predict(image, {-20, 10, 50, 130}, "car", true, &p, &error))
      << error;
}

}  // namespace
}  // namespace posereg::train
