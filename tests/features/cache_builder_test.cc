// The feature-caching tool (src/features/cache_builder.h) on rendered
// PASCAL3D+ data (src/render) with a randomly initialised vggm_small
// (data/arch/vggm_small.json, 96 x 96 input):
// - labels of every augmented sample against the analytic jittered rotations;
// - each row's features against a direct forward of that sample's crop;
// - the homography-warped crop (d_a = +2) against the object re-rendered at
//   a + 2, through the cache's own crop path;
// - interrupt (max_batches) and resume: bit-identical /features, also with
//   other HDF5 chunk sizes; shards and merge;
// - missing images, bad boxes, unknown layer, input mismatch, a partial
//   file of another run: clear errors or counted skips, never a finished-
//   looking cache.
#include "src/features/cache_builder.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "network/model_file.h"
#include "network/network.h"
#include "src/data/pascal3d_writer.h"
#include "src/features/feature_cache.h"
#include "src/render/dataset_generator.h"
#include "src/render/procedural_cad.h"
#include "src/render/synthesizer.h"
#include "src/util/atomic_file.h"
#include "src/util/hdf5_file.h"
#include "tests/fixtures/random_model.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::features {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::Not;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr int kCar = 5, kChair = 6, kAeroplane = 0;

// ------------------------------------------------------------- fixtures

render::RenderDatasetOptions RenderOptions(const std::string& dir) {
  render::RenderDatasetOptions o;
  o.out_dir = dir;
  o.classes = {kAeroplane, kCar, kChair};
  o.images_per_class = 3;
  o.split = "train";
  o.seed = 11;
  o.cad_per_class = 3;
  o.image_format = "png";  // lossless: re-rendered images compare exactly
  o.show_progress = false;
  o.threads = 1;
  o.synth.width = o.synth.height = 128;
  return o;
}

// A randomly initialised network of `arch` saved with preprocessing
// metadata (recorded input side: the network's, or preprocessing_side).
void SaveRandomModel(const std::string& arch, const std::string& path,
                     uint64_t seed, int preprocessing_side = -1) {
  test_util::RandomModelOptions options;
  options.arch = arch;
  options.input_side = preprocessing_side;
  std::string error;
  ASSERT_TRUE(test_util::SaveRandomModel(path, seed, &error, options)) << error;
}

class CacheBuilderTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_dir_ = new test_util::ScopedTempDir("posereg_cache_builder");
    root_ = &root_dir_->path();
    std::string error;
    render::RenderDatasetStats stats;
    ASSERT_TRUE(render::RenderDataset(RenderOptions(Dataset()), &stats, &error))
        << error;
    SaveRandomModel(
        std::string(POSEREG_SOURCE_DIR) + "/data/arch/vggm_small.json", Model(),
        7);
  }
  static void TearDownTestSuite() {
    delete root_dir_;  // removes the directory
    root_dir_ = nullptr;
    root_ = nullptr;
  }
  void SetUp() override {
    dir_ = *root_ + "/" +
           ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }

  static std::string Dataset() { return *root_ + "/dataset"; }
  static std::string Model() { return *root_ + "/vggm_small.h5"; }

  // A private copy of the dataset that a test may damage.
  std::string CopyDataset() {
    const std::string copy = dir_ + "/dataset";
    fs::copy(Dataset(), copy, fs::copy_options::recursive);
    return copy;
  }

  CacheBuildOptions Options(const std::string& out) const {
    CacheBuildOptions o;
    o.dataset = Dataset();
    o.split = "imagenet_train";
    o.model = Model();
    o.layer = "fc6";
    o.out = out;
    o.batch_size = 16;
    o.show_progress = false;
    return o;
  }

  static std::vector<data::ObjectSample> Objects(
      const std::string& dataset, const std::vector<int>& classes = {}) {
    data::DatasetOptions dataset_options;
    data::Dataset d;
    std::string error;
    EXPECT_TRUE(data::LoadDataset(dataset, dataset_options, &d, &error))
        << error;
    data::SampleFilter filter;
    filter.splits = {"imagenet_train"};
    filter.class_ids = classes;
    std::vector<data::ObjectSample> objects;
    EXPECT_TRUE(data::ListSamples(d, filter, &objects, &error)) << error;
    return objects;
  }

  static test_util::ScopedTempDir* root_dir_;
  static const std::string* root_;  // root_dir_'s path
  std::string dir_;
};
test_util::ScopedTempDir* CacheBuilderTest::root_dir_ = nullptr;
const std::string* CacheBuilderTest::root_ = nullptr;

// The raw bytes of a dataset as stored (its own type), for bit-identity.
std::vector<unsigned char> RawBytes(const std::string& path,
                                    const std::string& name) {
  util::HdfFile file(path, util::HdfFile::Mode::kRead);
  hid_t d = H5Dopen2(file.id(), name.c_str(), H5P_DEFAULT);
  EXPECT_GE(d, 0) << name;
  hid_t type = H5Dget_type(d);
  hid_t space = H5Dget_space(d);
  const hssize_t n = H5Sget_simple_extent_npoints(space);
  std::vector<unsigned char> bytes(static_cast<size_t>(n) * H5Tget_size(type));
  if (n > 0) {
    EXPECT_GE(H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data()), 0);
  }
  H5Sclose(space);
  H5Tclose(type);
  H5Dclose(d);
  return bytes;
}

Eigen::Matrix3d Rz(double p) {
  Eigen::Matrix3d m;
  m << std::cos(p), -std::sin(p), 0, std::sin(p), std::cos(p), 0, 0, 0, 1;
  return m;
}
Eigen::Matrix3d Rx(double p) {
  Eigen::Matrix3d m;
  m << 1, 0, 0, 0, std::cos(p), -std::sin(p), 0, std::sin(p), std::cos(p);
  return m;
}
// The conventions doc's R, angles in degrees.
Eigen::Matrix3d ViewR(double a, double e, double t) {
  return Rz(t * kDeg) * Rx(e * kDeg - kPi / 2) * Rz(-a * kDeg);
}
double Wrap360(double a) {
  double w = std::fmod(a, 360.0);
  return w < 0 ? w + 360.0 : w;
}
double Wrap180(double t) {
  double w = std::fmod(t, 360.0);
  if (w > 180) w -= 360;
  if (w <= -180) w += 360;
  return w;
}

// -------------------------------------------------------------- labels

TEST_F(CacheBuilderTest,
       LabelsOfTheDefaultGridEqualTheAnalyticJitteredRotations) {
  CacheBuildOptions o = Options(dir_ + "/jitter.h5");
  o.class_ids = {kCar};
  o.sampling.mode = AugmentMode::kPoseJitter;  // default grid: 9 x 9 x 2
  CacheBuildReport report;
  std::string error;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  ASSERT_EQ(report.outcome, BuildOutcome::kComplete);
  const std::vector<data::ObjectSample> objects = Objects(Dataset(), {kCar});
  ASSERT_EQ(objects.size(), 3u);
  const FeatureCache cache = ReadFeatureCache(o.out);
  ASSERT_EQ(cache.num_samples, 3 * 162);
  EXPECT_EQ(cache.metadata.layer, "fc6");
  EXPECT_EQ(cache.metadata.input_size, 96);
  EXPECT_EQ(cache.metadata.feature_dim, 1024);
  EXPECT_THAT(cache.metadata.augmentation,
              HasSubstr("tilt=-4:4:1,azimuth=-2:2:0.5,flip=1"));
  double worst = 0;
  for (int64_t row = 0; row < cache.num_samples; ++row) {
    const int object = static_cast<int>(row / 162);
    const int j = static_cast<int>(row % 162);
    // The grid order written out: flip, then azimuth, then tilt.
    const bool flip = j >= 81;
    const double da = -2 + 0.5 * ((j % 81) / 9);
    const double dt = -4 + (j % 9);
    const data::ObjectSample& source = objects[object];
    ASSERT_EQ(source.view.source, data::ViewSource::kFine);
    const double a = source.view.azimuth + da, e = source.view.elevation,
                 t = source.view.theta + dt;
    const Eigen::Matrix3d expected = flip ? ViewR(-a, e, -t) : ViewR(a, e, t);
    worst = std::max(worst,
                     (cache.rotations[row] - expected).cwiseAbs().maxCoeff());
    EXPECT_EQ(cache.source_index[row], object);
    EXPECT_EQ(cache.class_ids[row], kCar);
    EXPECT_NEAR(cache.viewpoints[row][0], Wrap360(flip ? -a : a), 1e-9) << row;
    EXPECT_NEAR(cache.viewpoints[row][1], e, 1e-12) << row;
    EXPECT_NEAR(cache.viewpoints[row][2], Wrap180(flip ? -t : t), 1e-9) << row;
  }
  EXPECT_LT(worst, 1e-12);
  EXPECT_EQ(cache.sample_ids[0], objects[0].sample_id + "_a-2_t-4");
  EXPECT_EQ(cache.sample_ids[40], objects[0].sample_id + "_a+0_t+0");
  EXPECT_EQ(cache.sample_ids[162 + 81 + 9 * 8 + 8],
            objects[1].sample_id + "_a+2_t+4_f");
}

TEST_F(CacheBuilderTest, EachRowHoldsTheNetworkOutputOfItsOwnCrop) {
  CacheBuildOptions o = Options(dir_ + "/flip.h5");
  o.sampling.mode = AugmentMode::kFlip;
  o.batch_size = 4;  // 9 objects x 2 = 18 rows: 4 full batches and a short one
  CacheBuildReport report;
  std::string error;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  const FeatureCache cache = ReadFeatureCache(o.out);
  ASSERT_EQ(cache.num_samples, 18);
  EXPECT_EQ(report.batches, 5);

  const std::vector<data::ObjectSample> objects = Objects(Dataset());
  auto net = network::LoadModel(Model(), "fc6", &error);
  ASSERT_TRUE(net) << error;
  net->SetTraining(false);
  network::ModelMetadata metadata;
  ASSERT_TRUE(network::ReadModelMetadata(Model(), &metadata, &error)) << error;
  SamplingOptions sampling;
  sampling.mode = AugmentMode::kFlip;
  sampling.crop.output_size = 96;
  ObjectSampler sampler(sampling, nullptr);
  network::Tensor input(network::Shape{1, 3, 96, 96});
  cv::Mat crop;
  // Rows at both ends of every batch of 4, and the short last batch.
  for (int64_t row : {0, 1, 3, 4, 7, 8, 11, 12, 15, 16, 17}) {
    SkipReason skip;
    ASSERT_TRUE(
        sampler.Load(objects[row / 2], static_cast<int32_t>(row / 2), &skip))
        << skip.reason;
    sampler.Render(static_cast<int>(row % 2), &crop);
    EXPECT_EQ(sampler.label(static_cast<int>(row % 2)).sample_id,
              cache.sample_ids[row]);
    NormalizeCrop(crop, metadata.preprocessing, input.data());
    const network::Tensor& y = net->Forward(input, "fc6");
    ASSERT_EQ(y.size(), 1024);
    double max_diff = 0, max_abs = 0;
    for (int i = 0; i < 1024; ++i) {
      max_diff = std::max(max_diff,
                          std::abs(double(y[i]) - cache.feature_row(row)[i]));
      max_abs = std::max(max_abs, std::abs(double(y[i])));
    }
    // Batched and single-sample GEMMs may round differently; any mix-up of
    // crops or rows would differ by O(max_abs).
    EXPECT_LT(max_diff, 1e-4 * max_abs + 1e-6) << "row " << row;
    EXPECT_GT(max_abs, 0.0);
  }
  // The mirrored crop gives other features than the original.
  double flip_diff = 0;
  for (int i = 0; i < 1024; ++i) {
    flip_diff = std::max(flip_diff, double(std::abs(cache.feature_row(0)[i] -
                                                    cache.feature_row(1)[i])));
  }
  EXPECT_GT(flip_diff, 1e-3);
}

TEST(NormalizeCropTest, SubtractsTheMeanScalesAndOrdersChannels) {
  cv::Mat crop(2, 3, CV_8UC3, cv::Scalar(10, 20, 30));  // B, G, R
  crop.at<cv::Vec3b>(1, 2) = cv::Vec3b(200, 100, 50);
  network::Preprocessing p;
  p.mean = {1, 2, 3};
  p.scale = 0.5;
  p.channel_order = "BGR";
  std::vector<float> out(18);
  NormalizeCrop(crop, p, out.data());
  EXPECT_FLOAT_EQ(out[0], (10 - 1) * 0.5f);   // channel 0 = B
  EXPECT_FLOAT_EQ(out[6], (20 - 2) * 0.5f);   // channel 1 = G
  EXPECT_FLOAT_EQ(out[12], (30 - 3) * 0.5f);  // channel 2 = R
  EXPECT_FLOAT_EQ(out[5], (200 - 1) * 0.5f);  // pixel (1, 2), B
  p.channel_order = "RGB";
  NormalizeCrop(crop, p, out.data());
  EXPECT_FLOAT_EQ(out[0], (30 - 1) * 0.5f);        // channel 0 = R
  EXPECT_FLOAT_EQ(out[12 + 5], (200 - 3) * 0.5f);  // channel 2 = B
}

TEST(SampleIdTest, NamesTheGridPoint) {
  EXPECT_EQ(SampleIdFor("img_1", AugmentMode::kNone, {0, 0, false}), "img_1");
  EXPECT_EQ(SampleIdFor("img_1", AugmentMode::kFlip, {0, 0, true}), "img_1_f");
  EXPECT_EQ(SampleIdFor("img_1", AugmentMode::kPoseJitter, {-0.5, 3, true}),
            "img_1_a-0.5_t+3_f");
}

TEST(ShardRangeTest, ContiguousRangesCoverEveryObjectOnce) {
  for (int count : {1, 2, 3, 7}) {
    int64_t next = 0;
    for (int s = 0; s < count; ++s) {
      const auto [begin, end] = ShardRange(20, s, count);
      EXPECT_EQ(begin, next);
      EXPECT_GE(end - begin, 20 / count);
      EXPECT_LE(end - begin, 20 / count + 1);
      next = end;
    }
    EXPECT_EQ(next, 20);
  }
}

// Coarse-only annotations cannot take azimuth shifts: by default they get
// the tilt x flip part of the grid (exact labels from the coarse angles with
// theta = 0), or with kSkip they are skipped and counted.
TEST_F(CacheBuilderTest, CoarseOnlyObjectsGetTiltAndFlipOrAreSkipped) {
  const std::string dataset = CopyDataset();
  const std::vector<data::ObjectSample> objects = Objects(dataset, {kChair});
  ASSERT_FALSE(objects.empty());
  std::string error;
  // The first chair becomes coarse-only: distance 0, coarse angles set.
  const std::string annotation =
      dataset + "/Annotations/chair_imagenet/" + objects[0].image_id + ".mat";
  data::Record record;
  ASSERT_TRUE(data::ReadRecordFile(annotation, &record, &error)) << error;
  data::Viewpoint& v = *record.objects[0].viewpoint;
  v.distance = 0;
  v.azimuth_coarse = 95;
  v.elevation_coarse = 12;
  v.has_coarse = true;
  ASSERT_TRUE(data::WriteRecordMat(annotation, record, &error)) << error;

  CacheBuildOptions o = Options(dir_ + "/coarse.h5");
  o.dataset = dataset;
  o.class_ids = {kChair};
  o.sampling.mode = AugmentMode::kPoseJitter;
  ASSERT_TRUE(augment::ParseJitterOptions("tilt=-2:2:2,azimuth=-1:1:1,flip=1",
                                          &o.sampling.jitter, &error));
  CacheBuildReport report;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  const FeatureCache cache = ReadFeatureCache(o.out);
  // Object 0: 3 tilts x 2 flips; the other two: 3 x 3 x 2.
  ASSERT_EQ(cache.num_samples, 6 + 2 * 18);
  EXPECT_EQ(report.notes.Total(), 1);
  EXPECT_EQ(report.notes.Count(
                "azimuth shifts left out: coarse-only viewpoint (no camera "
                "for azimuth shifts)"),
            1);
  for (int j = 0; j < 6; ++j) {
    const bool flip = j >= 3;
    const double dt = -2 + 2 * (j % 3);
    const Eigen::Matrix3d expected =
        flip ? ViewR(-95, 12, -dt) : ViewR(95, 12, dt);
    EXPECT_LT((cache.rotations[j] - expected).cwiseAbs().maxCoeff(), 1e-12)
        << j;
    EXPECT_EQ(cache.sample_ids[j], objects[0].sample_id + "_a+0_t" +
                                       (dt < 0   ? "-2"
                                        : dt > 0 ? "+2"
                                                 : "+0") +
                                       (flip ? "_f" : ""));
  }
  EXPECT_EQ(cache.source_index[6], 1);

  o.out = dir_ + "/coarse_skip.h5";
  o.sampling.no_azimuth = NoAzimuthPolicy::kSkip;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  EXPECT_EQ(ReadFeatureCache(o.out).num_samples, 2 * 18);
  EXPECT_EQ(report.skipped.Total(), 1);
  EXPECT_EQ(report.notes.Total(), 0);
}

// ----------------------------------------------------- homography quality

double MaskedMae(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  cv::Mat fa, fb, diff;
  a.convertTo(fa, CV_32FC3, 1.0 / 255);
  b.convertTo(fb, CV_32FC3, 1.0 / 255);
  cv::absdiff(fa, fb, diff);
  const cv::Scalar m = cv::mean(diff, mask);
  return (m[0] + m[1] + m[2]) / 3;
}

// Through the cache's own crop path (ObjectSampler on the rendered dataset's
// files): the crop warped by the fitted homography for d_a = +2 is closer
// to the object re-rendered at a + 2 (same seed: same instance, camera,
// textures and background), cropped in the same window, than the unwarped
// crop of the original image is; mean absolute error over the union of the
// object's masks, over all objects.
TEST_F(CacheBuilderTest, HomographyWarpedCropIsCloserToTheReRenderedObject) {
  render::RenderDatasetOptions ro = RenderOptions(dir_ + "/big");
  ro.classes = {};  // all 12 classes
  ro.images_per_class = 2;
  ro.synth.width = ro.synth.height = 192;
  ro.synth.noise_sigma = 0;
  ro.write_masks = true;
  render::RenderDatasetStats stats;
  std::string error;
  ASSERT_TRUE(render::RenderDataset(ro, &stats, &error)) << error;
  std::vector<render::RenderJob> jobs;
  ASSERT_TRUE(render::PlanRenderJobs(ro, &jobs, &error)) << error;
  std::vector<std::vector<render::Mesh>> meshes(12);
  for (int c = 0; c < 12; ++c)
    meshes[c] = render::MakeCadSet(c, ro.cad_per_class, ro.cad_seed);
  render::BackgroundSource backgrounds;
  const render::Synthesizer synthesizer(std::move(meshes), &backgrounds,
                                        ro.synth);

  data::DatasetOptions dataset_options;
  data::Dataset dataset;
  ASSERT_TRUE(data::LoadDataset(ro.out_dir, dataset_options, &dataset, &error))
      << error;
  std::vector<data::ObjectSample> objects;
  data::SampleFilter filter;
  ASSERT_TRUE(data::ListSamples(dataset, filter, &objects, &error)) << error;
  ASSERT_EQ(objects.size(), jobs.size());

  SamplingOptions sampling;
  sampling.mode = AugmentMode::kPoseJitter;
  ASSERT_TRUE(augment::ParseJitterOptions("tilt=0,azimuth=2,flip=0",
                                          &sampling.jitter, &error));
  sampling.crop.output_size = 128;
  sampling.crop.context_padding = 0.1;
  CadLibrary cad(ro.out_dir);
  for (int c = 0; c < 12; ++c) ASSERT_TRUE(cad.LoadClass(c, &error)) << error;
  ObjectSampler sampler(sampling, &cad);
  double sum_warped = 0, sum_plain = 0;
  int improved = 0, compared = 0;
  for (const data::ObjectSample& object : objects) {
    const render::RenderJob* job = nullptr;
    for (const auto& j : jobs) {
      if (j.class_id == object.class_id && j.id == object.image_id) job = &j;
    }
    ASSERT_NE(job, nullptr) << object.sample_id;
    if (object.truncated) continue;  // the box would clip the object
    SkipReason skip;
    ASSERT_TRUE(sampler.Load(object, 0, &skip))
        << skip.reason << " " << skip.detail;
    ASSERT_EQ(sampler.size(), 1);
    ASSERT_EQ(sampler.shift(0).d_azimuth, 2);
    cv::Mat warped;
    sampler.Render(0, &warped);

    render::PoseDegrees shifted = job->pose;
    shifted.azimuth += 2;
    const render::SynthSample target =
        synthesizer.Render(job->class_id, shifted, job->sample_seed);
    // The same window without the homography: the crop of a box of the
    // annotated size centred at H(c), as the jittered crop uses.
    std::string reason;
    const data::CadModel* model =
        cad.Find(object.class_id, object.cad_index, &reason);
    ASSERT_NE(model, nullptr) << reason;
    Eigen::Matrix3d h;
    ASSERT_TRUE(
        augment::AzimuthHomography(object.viewpoint, *model, 2, &h, &error))
        << error;
    const Eigen::Vector3d c = h * augment::BoxCentre(object.bbox).homogeneous();
    const augment::CropWarp window = augment::CropWarpAt(
        c.head<2>() / c.z(), augment::BoxSize(object.bbox), sampling.crop);
    cv::Mat plain, rerendered, mask_original, mask_target, mask_warped,
        mask_plain;
    augment::ApplyCropWarp(sampler.image(), window, sampling.crop, &plain);
    augment::ApplyCropWarp(target.image, window, sampling.crop, &rerendered);
    const cv::Mat original_mask = cv::imread(
        ro.out_dir + "/Masks/" + data::Pascal3dClasses()[object.class_id] +
            "_imagenet/" + object.image_id + ".png",
        cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(original_mask.empty());
    augment::ApplyCropWarp(original_mask, sampler.warp(0), sampling.crop,
                           &mask_warped);
    augment::ApplyCropWarp(original_mask, window, sampling.crop, &mask_plain);
    augment::ApplyCropWarp(target.mask, window, sampling.crop, &mask_target);
    const cv::Mat mask =
        (mask_warped > 0) | (mask_plain > 0) | (mask_target > 0);
    const double mae_warped = MaskedMae(warped, rerendered, mask);
    const double mae_plain = MaskedMae(plain, rerendered, mask);
    std::printf("%-12s az %6.1f el %5.1f: MAE warped %.4f, unwarped %.4f\n",
                data::Pascal3dClasses()[object.class_id], object.view.azimuth,
                object.view.elevation, mae_warped, mae_plain);
    sum_warped += mae_warped;
    sum_plain += mae_plain;
    improved += mae_warped < mae_plain;
    ++compared;
  }
  std::printf(
      "mean MAE over %d objects: warped %.4f, unwarped %.4f; improved %d\n",
      compared, sum_warped / compared, sum_plain / compared, improved);
  ASSERT_GE(compared, 16);
  EXPECT_LT(sum_warped, 0.85 * sum_plain);
  EXPECT_GT(improved, compared / 2);
}

// ------------------------------------------------------ resume and shards

CacheBuildOptions SmallGrid(CacheBuildOptions o) {
  o.sampling.mode = AugmentMode::kPoseJitter;
  std::string error;
  EXPECT_TRUE(augment::ParseJitterOptions("tilt=-1:1:1,azimuth=-1:1:1,flip=1",
                                          &o.sampling.jitter, &error));
  return o;  // 18 samples per object, 9 objects: 162 rows
}

void ExpectSameDatasets(const std::string& a, const std::string& b) {
  for (const char* name : {"/features", "/rotations", "/viewpoints",
                           "/class_ids", "/source_index"}) {
    EXPECT_TRUE(RawBytes(a, name) == RawBytes(b, name)) << name << " differs";
  }
  util::HdfFile fa(a, util::HdfFile::Mode::kRead),
      fb(b, util::HdfFile::Mode::kRead);
  EXPECT_EQ(fa.ReadStrings("/sample_ids"), fb.ReadStrings("/sample_ids"));
}

TEST_F(CacheBuilderTest, InterruptedAndResumedRunGivesBitIdenticalFeatures) {
  // 3 cars x 18 samples = 54 rows: batches of 16 end inside objects.
  CacheBuildOptions reference = SmallGrid(Options(dir_ + "/reference.h5"));
  reference.class_ids = {kCar};
  CacheBuildReport report;
  std::string error;
  ASSERT_TRUE(BuildFeatureCache(reference, &report, &error)) << error;
  ASSERT_EQ(report.rows, 54);

  CacheBuildOptions o = reference;
  o.out = dir_ + "/resumed.h5";
  o.max_batches = 1;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  EXPECT_EQ(report.outcome, BuildOutcome::kStopped);
  EXPECT_EQ(report.rows, 16);
  EXPECT_FALSE(util::FileExists(o.out));  // nothing that looks finished
  ASSERT_TRUE(util::FileExists(o.out + ".partial"));
  EXPECT_THROW(ReadFeatureCache(o.out + ".partial"), std::runtime_error);
  // Another stop, with a different --batch_size: the stored one is kept.
  o.batch_size = 5;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  EXPECT_EQ(report.resumed_rows, 16);
  EXPECT_EQ(report.rows, 32);
  EXPECT_EQ(report.batch_size, 16);
  // 32 rows = object 1 (18 rows each), grid position 14: resumes mid-object.
  o.max_batches = 0;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  EXPECT_EQ(report.outcome, BuildOutcome::kComplete);
  EXPECT_EQ(report.resumed_rows, 32);
  EXPECT_EQ(report.rows, 54);
  EXPECT_FALSE(util::FileExists(o.out + ".partial"));
  ExpectSameDatasets(reference.out, o.out);

  // Chunk boundaries do not change the bytes either.
  CacheBuildOptions chunked = reference;
  chunked.out = dir_ + "/chunked.h5";
  chunked.chunk_rows = 7;
  ASSERT_TRUE(BuildFeatureCache(chunked, &report, &error)) << error;
  ExpectSameDatasets(reference.out, chunked.out);

  // Running a finished cache again does nothing.
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  EXPECT_EQ(report.outcome, BuildOutcome::kAlreadyComplete);
  EXPECT_EQ(report.rows, 54);

  // A partial file that HDF5 cannot read (e.g. torn by a crash) is replaced.
  CacheBuildOptions torn = Options(dir_ + "/torn.h5");
  torn.sampling.mode = AugmentMode::kFlip;
  ASSERT_TRUE(util::WriteFileAtomically(torn.out + ".partial",
                                        "not an HDF5 file", &error));
  ASSERT_TRUE(BuildFeatureCache(torn, &report, &error)) << error;
  EXPECT_EQ(report.resumed_rows, 0);
  EXPECT_EQ(ReadFeatureCache(torn.out).num_samples, 18);
}

TEST_F(CacheBuilderTest, ResumeRefusesAPartialFileOfAnotherRun) {
  CacheBuildOptions o = Options(dir_ + "/c.h5");
  o.sampling.mode = AugmentMode::kFlip;
  o.batch_size = 4;
  o.max_batches = 1;
  CacheBuildReport report;
  std::string error;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  o.layer = "fc7";
  o.max_batches = 0;
  EXPECT_FALSE(BuildFeatureCache(o, &report, &error));
  EXPECT_THAT(error, HasSubstr("c.h5.partial"));
  EXPECT_THAT(error, HasSubstr("layer: 'fc6' in the file, 'fc7' now"));
  EXPECT_FALSE(util::FileExists(o.out));
  o.layer = "fc6";
  o.sampling.mode = AugmentMode::kNone;
  EXPECT_FALSE(BuildFeatureCache(o, &report, &error));
  EXPECT_THAT(error, HasSubstr("augmentation"));
  // A finished cache with other settings is refused too.
  o.sampling.mode = AugmentMode::kFlip;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  o.split = "imagenet";  // the same objects, but another split expression
  EXPECT_FALSE(BuildFeatureCache(o, &report, &error));
  EXPECT_THAT(error, HasSubstr("exists from a run with other settings (split"));

  // The same options on a dataset whose objects changed (a box moved).
  const std::string dataset = CopyDataset();
  o = Options(dir_ + "/d.h5");
  o.dataset = dataset;
  o.sampling.mode = AugmentMode::kFlip;
  o.batch_size = 4;
  o.max_batches = 1;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  const data::ObjectSample last = Objects(dataset).back();
  const std::string annotation = dataset + "/Annotations/" +
                                 data::Pascal3dClasses()[last.class_id] +
                                 "_imagenet/" + last.image_id + ".mat";
  data::Record record;
  ASSERT_TRUE(data::ReadRecordFile(annotation, &record, &error)) << error;
  record.objects[0].bbox[0] += 1;
  ASSERT_TRUE(data::WriteRecordMat(annotation, record, &error)) << error;
  o.max_batches = 0;
  EXPECT_FALSE(BuildFeatureCache(o, &report, &error));
  EXPECT_THAT(error, HasSubstr("objects_fingerprint"));
}

TEST_F(CacheBuilderTest, ShardsMergeIntoTheUnshardedCache) {
  CacheBuildOptions whole = Options(dir_ + "/whole.h5");
  whole.sampling.mode = AugmentMode::kFlip;
  whole.batch_size = 4;
  CacheBuildReport report;
  std::string error;
  ASSERT_TRUE(BuildFeatureCache(whole, &report, &error)) << error;
  std::vector<std::string> shards(3);
  int64_t rows = 0;
  for (int s : {2, 0, 1}) {  // any order
    CacheBuildOptions o = whole;
    o.out = dir_ + "/shard" + std::to_string(s) + ".h5";
    o.shard_index = s;
    o.num_shards = 3;
    ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
    EXPECT_EQ(report.objects, 3);
    EXPECT_EQ(report.shard_begin, 3 * s);
    rows += report.rows;
    shards[s] = o.out;
  }
  EXPECT_EQ(rows, 18);
  MergeReport merge;
  ASSERT_TRUE(MergeFeatureCaches({shards[1], shards[2], shards[0]},
                                 dir_ + "/merged.h5", &merge, &error))
      << error;
  EXPECT_EQ(merge.rows, 18);
  const FeatureCache a = ReadFeatureCache(whole.out);
  const FeatureCache b = ReadFeatureCache(dir_ + "/merged.h5");
  EXPECT_EQ(a.sample_ids, b.sample_ids);
  EXPECT_EQ(a.source_index, b.source_index);
  EXPECT_EQ(a.class_ids, b.class_ids);
  for (int64_t i = 0; i < a.num_samples; ++i)
    EXPECT_EQ(a.rotations[i], b.rotations[i]);
  ASSERT_EQ(a.features.size(), b.features.size());
  double max_diff = 0;
  for (size_t i = 0; i < a.features.size(); ++i) {
    max_diff =
        std::max(max_diff, double(std::abs(a.features[i] - b.features[i])));
  }
  // Shard boundaries move batch boundaries (batch composition may change the
  // GEMM's rounding, nothing else).
  EXPECT_LT(max_diff, 1e-4);
  std::printf("merged vs unsharded: max |feature difference| %.3g\n", max_diff);

  // Missing, duplicated, or foreign shards are refused.
  EXPECT_FALSE(MergeFeatureCaches({shards[0], shards[1]}, dir_ + "/m2.h5",
                                  &merge, &error));
  EXPECT_THAT(error, HasSubstr("missing shard_index 2"));
  EXPECT_FALSE(MergeFeatureCaches({shards[0], shards[0], shards[1]},
                                  dir_ + "/m3.h5", &merge, &error));
  EXPECT_THAT(error, HasSubstr("also in"));
  CacheBuildOptions other = whole;
  other.out = dir_ + "/other1.h5";
  other.layer = "fc7";
  other.shard_index = 1;
  other.num_shards = 3;
  ASSERT_TRUE(BuildFeatureCache(other, &report, &error)) << error;
  EXPECT_FALSE(MergeFeatureCaches({shards[1], other.out, shards[0]},
                                  dir_ + "/m4.h5", &merge, &error));
  EXPECT_THAT(error, HasSubstr("other1.h5: does not belong"));
  EXPECT_THAT(error, HasSubstr("layer"));
  for (const char* m : {"/m2.h5", "/m3.h5", "/m4.h5"}) {
    EXPECT_FALSE(util::FileExists(dir_ + m));
    EXPECT_FALSE(util::FileExists(dir_ + m + ".partial"));
  }
}

// ----------------------------------------------------------- bad input

TEST_F(CacheBuilderTest, MissingImagesAndBadBoxesAreCountedSkips) {
  const std::string dataset = CopyDataset();
  const std::vector<data::ObjectSample> objects = Objects(dataset);
  ASSERT_EQ(objects.size(), 9u);
  std::string error;
  fs::remove(objects[1].image_path);
  auto set_box = [&](const data::ObjectSample& object,
                     std::array<double, 4> box) {
    const std::string annotation = dataset + "/Annotations/" +
                                   data::Pascal3dClasses()[object.class_id] +
                                   "_imagenet/" + object.image_id + ".mat";
    data::Record record;
    ASSERT_TRUE(data::ReadRecordFile(annotation, &record, &error)) << error;
    record.objects[0].bbox = box;
    ASSERT_TRUE(data::WriteRecordMat(annotation, record, &error)) << error;
  };
  set_box(objects[4], {50, 40, 20, 90});      // x2 < x1
  set_box(objects[7], {500, 500, 600, 620});  // outside the 128 x 128 image
  CacheBuildOptions o = Options(dir_ + "/skips.h5");
  o.dataset = dataset;
  o.sampling.mode = AugmentMode::kFlip;
  CacheBuildReport report;
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  EXPECT_EQ(report.rows, 12);
  EXPECT_EQ(report.skipped.Count("image missing"), 1);
  EXPECT_EQ(report.skipped.Count("degenerate box"), 1);
  EXPECT_EQ(report.skipped.Count("box outside the image"), 1);
  EXPECT_THAT(report.Summary(), HasSubstr("skipped 3 objects"));
  EXPECT_THAT(report.Summary(), HasSubstr(objects[1].image_path));
  const FeatureCache cache = ReadFeatureCache(o.out);
  for (int32_t s : cache.source_index) {
    EXPECT_NE(s, 1);
    EXPECT_NE(s, 4);
    EXPECT_NE(s, 7);
  }
  // The counts are stored in the file.
  util::HdfFile file(o.out, util::HdfFile::Mode::kRead);
  EXPECT_THAT(file.GetStringAttribute("/", "skipped"),
              HasSubstr("\"image missing\":1"));

  // Every object skipped: an error, and no cache at all.
  for (const auto& object : objects) fs::remove(object.image_path);
  o.out = dir_ + "/none.h5";
  EXPECT_FALSE(BuildFeatureCache(o, &report, &error));
  EXPECT_THAT(error, HasSubstr("no samples"));
  EXPECT_THAT(error, HasSubstr("image missing"));
  EXPECT_FALSE(util::FileExists(o.out));
  EXPECT_FALSE(util::FileExists(o.out + ".partial"));
}

TEST_F(CacheBuilderTest, BadModelOrLayerIsAClearErrorAndWritesNothing) {
  CacheBuildReport report;
  std::string error;
  CacheBuildOptions o = Options(dir_ + "/x.h5");
  auto expect_error = [&](const CacheBuildOptions& options,
                          const std::string& text) {
    EXPECT_FALSE(BuildFeatureCache(options, &report, &error)) << text;
    EXPECT_THAT(error, HasSubstr(text));
    // The library names its fields, never the command line's flags.
    EXPECT_THAT(error, Not(HasSubstr("--")));
    EXPECT_FALSE(util::FileExists(options.out));
    EXPECT_FALSE(util::FileExists(options.out + ".partial"));
  };
  o.layer = "fc9";
  expect_error(o,
               "layer=fc9 is not a layer of network 'vggm_small' (layers: "
               "conv1, relu1");
  expect_error(o, "pool5, fc6, relu6, drop6, fc7");
  o = Options(dir_ + "/x.h5");
  o.crop_size = 128;
  expect_error(
      o, "crop_size=128 does not match the input of " + o.model + " (96x96)");

  const std::string arch =
      std::string(POSEREG_SOURCE_DIR) + "/data/arch/vggm_small.json";
  SaveRandomModel(arch, dir_ + "/wrong_pre.h5", 3, /*preprocessing_side=*/128);
  o = Options(dir_ + "/x.h5");
  o.model = dir_ + "/wrong_pre.h5";
  expect_error(o,
               "/preprocessing input size 128x128 does not match the network "
               "input [3,96,96]");

  {
    // A model file without /preprocessing: the input normalisation is
    // unknown.
    auto net = network::Network::FromFile(arch, &error);
    ASSERT_TRUE(net) << error;
    ASSERT_TRUE(network::SaveModel(dir_ + "/bare.h5", *net, &error)) << error;
  }
  o.model = dir_ + "/bare.h5";
  expect_error(o, "bare.h5: no /preprocessing (mean, scale, channel order)");

  SaveRandomModel(
      std::string(POSEREG_SOURCE_DIR) + "/data/arch/pose_head_axis_angle.json",
      dir_ + "/head.h5", 3);
  o.model = dir_ + "/head.h5";
  o.layer = "fc_out";
  {
    // The head's layer names, whatever they are: take the first one.
    network::ArchitectureSpec spec;
    ASSERT_TRUE(
        network::LoadArchitecture(std::string(POSEREG_SOURCE_DIR) +
                                      "/data/arch/pose_head_axis_angle.json",
                                  &spec, &error));
    o.layer = spec.layers[0].name;
  }
  expect_error(o, "is not a 3-channel image [3, H, W]");

  o = Options(dir_ + "/x.h5");
  o.model = dir_ + "/missing.h5";
  expect_error(o, "missing.h5: model file not found");
  o = Options(dir_ + "/x.h5");
  o.split = "pascal_nope";
  expect_error(o, "pascal_nope");
  o = Options(dir_ + "/x.h5");
  o.shard_index = 3;
  o.num_shards = 3;
  expect_error(o, "shard_index=3 must be in [0, 3)");
  o.shard_index = 0;
  o.num_shards = 20;  // 9 objects
  expect_error(o, "shard_index=0 of 20 has no objects (the split has 9)");
  o = Options(dir_ + "/x.h5");
  o.sampling.mode = AugmentMode::kPoseJitter;
  o.sampling.jitter.tilt = {4, -4, 1};
  expect_error(o, "jitter 'tilt' range");
}

// Azimuth jitter without CAD models is refused up front.
TEST_F(CacheBuilderTest, AzimuthJitterWithoutCadFilesIsAnError) {
  const std::string dataset = CopyDataset();
  fs::remove(dataset + "/CAD/car.mat");
  CacheBuildOptions o = SmallGrid(Options(dir_ + "/nocad.h5"));
  o.dataset = dataset;
  CacheBuildReport report;
  std::string error;
  EXPECT_FALSE(BuildFeatureCache(o, &report, &error));
  EXPECT_THAT(error, HasSubstr("CAD/car.mat: no CAD file for class car"));
  EXPECT_FALSE(util::FileExists(o.out + ".partial"));
  // Without azimuth shifts the CAD models are not needed.
  ASSERT_TRUE(augment::ParseJitterOptions("tilt=-1:1:1,azimuth=0,flip=1",
                                          &o.sampling.jitter, &error));
  ASSERT_TRUE(BuildFeatureCache(o, &report, &error)) << error;
  EXPECT_EQ(report.rows, 9 * 6);
}

}  // namespace
}  // namespace posereg::features
