// Dataset loading, splits, filters and the sample list on a small
// hand-made PASCAL3D+ layout written with the project's writer (plus a
// corrupt file), and the combined-records layout.
#include "src/data/dataset.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "src/data/pascal3d_writer.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "tests/data/mat_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::data {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using namespace ::posereg::data::testing;  // NOLINT

Object MakeObject(const std::string& cls, double azimuth, double elevation = 0,
                  double distance = 5) {
  Object o;
  o.class_name = cls;
  o.bbox = {10, 20, 110, 220};
  o.cad_index = 2;
  Viewpoint v;
  v.azimuth = azimuth;
  v.elevation = elevation;
  v.theta = 0;
  v.distance = distance;
  v.azimuth_coarse = azimuth;
  v.elevation_coarse = elevation;
  v.has_fine = v.has_coarse = true;
  o.viewpoint = v;
  return o;
}

void WriteRecord(const std::string& root, const std::string& cls,
                 const std::string& source, const std::string& id,
                 const std::vector<Object>& objects) {
  Pascal3dLayout layout{root};
  std::filesystem::create_directories(layout.AnnotationDir(cls, source));
  Record record;
  record.filename = id + ".jpg";
  record.width = 500;
  record.height = 375;
  record.objects = objects;
  std::string error;
  ASSERT_TRUE(
      WriteRecordMat(layout.AnnotationPath(cls, source, id), record, &error))
      << error;
}

// The layout of the tests below.
//   car_pascal:   2008_000001 car(az 10), person, car difficult (az 20)
//                 2008_000002 car truncated, car occluded
//                 2008_000003 car coarse-only (distance 0, coarse az 40)
//                 2009_000004 car (az 50)         [VOC val]
//                 broken.mat  (not a MAT file)
//   bus_pascal:   2008_000001 car, bus (az 60)
//   car_imagenet: n01_1 car (az 70) [train], n01_2 car without viewpoint [val]
class DatasetTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = temp_dir_.path();
    Object person = MakeObject("person", 0);
    person.viewpoint.reset();
    Object difficult = MakeObject("car", 20);
    difficult.difficult = true;
    WriteRecord(root_, "car", "pascal", "2008_000001",
                {MakeObject("car", 10), person, difficult});
    Object truncated = MakeObject("car", 30);
    truncated.truncated = true;
    Object occluded = MakeObject("car", 35);
    occluded.occluded = true;
    WriteRecord(root_, "car", "pascal", "2008_000002", {truncated, occluded});
    Object coarse = MakeObject("car", 0, 0, /*distance=*/0);
    coarse.viewpoint->azimuth_coarse = 40;
    coarse.viewpoint->elevation_coarse = 5;
    WriteRecord(root_, "car", "pascal", "2008_000003", {coarse});
    WriteRecord(root_, "car", "pascal", "2009_000004", {MakeObject("car", 50)});
    WriteText(root_ + "/Annotations/car_pascal/broken.mat", "not a mat file");
    Object car_in_bus = MakeObject("car", 10);
    car_in_bus.viewpoint.reset();
    WriteRecord(root_, "bus", "pascal", "2008_000001",
                {car_in_bus, MakeObject("bus", 60)});
    WriteRecord(root_, "car", "imagenet", "n01_1", {MakeObject("car", 70)});
    Object no_view = MakeObject("car", 0);
    no_view.viewpoint.reset();
    WriteRecord(root_, "car", "imagenet", "n01_2", {no_view});
    const std::string voc = root_ + "/PASCAL/VOCdevkit/VOC2012/ImageSets/Main/";
    WriteText(voc + "train.txt", "2008_000001\n2008_000002\n2008_000003\n");
    WriteText(voc + "val.txt", "2009_000004\n2009_999999\n");
    WriteText(voc + "car_train.txt", "2009_000004  1\n");  // ignored
    WriteText(root_ + "/Image_sets/car_imagenet_train.txt", "n01_1\n");
    WriteText(root_ + "/Image_sets/car_imagenet_val.txt", "n01_2\n");
  }

  Dataset Load(const DatasetOptions& options = {}) {
    Dataset dataset;
    std::string error;
    EXPECT_TRUE(LoadDataset(root_, options, &dataset, &error)) << error;
    return dataset;
  }

  static std::vector<std::string> Ids(const std::vector<ObjectSample>& s) {
    std::vector<std::string> ids;
    for (const auto& sample : s) ids.push_back(sample.sample_id);
    return ids;
  }

  static std::vector<std::string> SplitIds(const Dataset& dataset,
                                           const std::string& split) {
    std::vector<std::string> ids;
    for (int r : dataset.splits.at(split)) {
      ids.push_back(dataset.records[r].source + "/" +
                    Pascal3dClasses()[dataset.record_class[r]] + "/" +
                    dataset.records[r].image_id);
    }
    return ids;
  }

  const test_util::ScopedTempDir temp_dir_{"posereg_data_test"};
  std::string root_;
};

TEST_F(DatasetTest, LoadsRecordsAndCountsTheBrokenFile) {
  const Dataset dataset = Load();
  EXPECT_EQ(dataset.records.size(), 7u);
  EXPECT_EQ(dataset.skipped_files.Count("unreadable annotation file"), 1);
  ASSERT_EQ(dataset.skipped_files.examples().size(), 1u);
  EXPECT_THAT(dataset.skipped_files.examples()[0], HasSubstr("broken.mat"));
  EXPECT_THAT(dataset.skipped_files.examples()[0], HasSubstr("not a MAT file"));
}

TEST_F(DatasetTest, FailOnBadFileNamesTheFile) {
  DatasetOptions options;
  options.fail_on_bad_file = true;
  Dataset dataset;
  std::string error;
  EXPECT_FALSE(LoadDataset(root_, options, &dataset, &error));
  EXPECT_THAT(error, HasSubstr("car_pascal/broken.mat: not a MAT file"));
}

TEST_F(DatasetTest, SplitsComeFromVocAndImageSetLists) {
  const Dataset dataset = Load();
  EXPECT_THAT(SplitIds(dataset, "pascal_train"),
              ElementsAre("pascal/bus/2008_000001", "pascal/car/2008_000001",
                          "pascal/car/2008_000002", "pascal/car/2008_000003"));
  EXPECT_THAT(SplitIds(dataset, "pascal_val"),
              ElementsAre("pascal/car/2009_000004"));
  EXPECT_THAT(SplitIds(dataset, "imagenet_train"),
              ElementsAre("imagenet/car/n01_1"));
  EXPECT_THAT(SplitIds(dataset, "imagenet_val"),
              ElementsAre("imagenet/car/n01_2"));
  EXPECT_EQ(dataset.splits.at("all").size(), 7u);
  EXPECT_EQ(dataset.splits.at("imagenet").size(), 2u);
  EXPECT_EQ(dataset.splits.count("pascal_trainval"), 0u);
  EXPECT_THAT(dataset.split_sources.at("pascal_val"),
              HasSubstr("ImageSets/Main/val.txt"));

  std::vector<int> union_indices;
  std::string error;
  ASSERT_TRUE(ResolveSplit(dataset, "pascal_val+imagenet_train", &union_indices,
                           &error));
  EXPECT_EQ(union_indices.size(), 2u);
  EXPECT_FALSE(
      ResolveSplit(dataset, "pascal_val+pascal_test", &union_indices, &error));
  EXPECT_THAT(error, HasSubstr("unknown split 'pascal_test'"));
  EXPECT_THAT(error, HasSubstr("available: all, imagenet, imagenet_train"));
}

TEST_F(DatasetTest, DatasetLocalListsTakePrecedence) {
  // Per-class list beats the source-wide one, which beats the VOC list.
  WriteText(root_ + "/Image_sets/pascal_train.txt", "2008_000002\n");
  WriteText(root_ + "/Image_sets/bus_pascal_train.txt", "2008_000001\n");
  const Dataset dataset = Load();
  EXPECT_THAT(SplitIds(dataset, "pascal_train"),
              ElementsAre("pascal/bus/2008_000001", "pascal/car/2008_000002"));
  EXPECT_THAT(SplitIds(dataset, "pascal_val"),
              ElementsAre("pascal/car/2009_000004"));
}

TEST_F(DatasetTest, PaperTrainFilterDropsTruncatedOccludedAndViewless) {
  const Dataset dataset = Load();
  SkipCounter skipped;
  const std::vector<ObjectSample> samples =
      ListSamples(dataset, PaperTrainFilter(), &skipped);
  EXPECT_THAT(Ids(samples),
              ElementsAre("2008_000001_2", "n01_1_1", "2008_000001_1",
                          "2008_000001_3", "2008_000003_1"));
  EXPECT_EQ(skipped.Count("truncated"), 1);
  EXPECT_EQ(skipped.Count("occluded"), 1);
  EXPECT_EQ(skipped.Count("no viewpoint"), 1);
  EXPECT_EQ(skipped.Total(), 3);

  const ObjectSample& bus = samples[0];
  EXPECT_EQ(bus.class_id, Pascal3dClassId("bus"));
  EXPECT_EQ(bus.object_index, 1);
  EXPECT_EQ(bus.image_path, root_ + "/Images/bus_pascal/2008_000001.jpg");
  EXPECT_EQ(bus.source, "pascal");
  EXPECT_EQ(bus.view.source, ViewSource::kFine);
  EXPECT_EQ(bus.view.azimuth, 60);
  EXPECT_EQ(bus.cad_index, 2);
  EXPECT_EQ(bus.bbox, (std::array<double, 4>{10, 20, 110, 220}));
  const Eigen::Matrix3d expected = so3::ViewpointToRotation(
      so3::DegToRad(60.0), so3::DegToRad(0.0), so3::DegToRad(0.0));
  EXPECT_LT((bus.rotation - expected).norm(), 1e-12);

  EXPECT_TRUE(samples[3].difficult);  // the paper keeps difficult objects
  const ObjectSample& coarse = samples[4];
  EXPECT_EQ(coarse.view.source, ViewSource::kCoarse);
  EXPECT_EQ(coarse.view.azimuth, 40);
  EXPECT_EQ(coarse.view.elevation, 5);
  EXPECT_EQ(coarse.view.theta, 0);
  EXPECT_EQ(samples[1].image_path, root_ + "/Images/car_imagenet/n01_1.jpg");
}

TEST_F(DatasetTest, CoarseFallbackCanBeRefused) {
  const Dataset dataset = Load();
  SampleFilter filter = PaperTrainFilter();
  filter.allow_coarse_fallback = false;
  SkipCounter skipped;
  const auto samples = ListSamples(dataset, filter, &skipped);
  EXPECT_EQ(samples.size(), 4u);
  EXPECT_EQ(skipped.Count("coarse-only viewpoint"), 1);
}

TEST_F(DatasetTest, VkFilterOnTrainSplitDropsAllZeroDifficultAndFlags) {
  const Dataset dataset = Load();
  SampleFilter filter = VkTestFilter();
  filter.splits = {"pascal_train"};
  SkipCounter skipped;
  const auto samples = ListSamples(dataset, filter, &skipped);
  EXPECT_THAT(Ids(samples), ElementsAre("2008_000001_2", "2008_000001_1"));
  EXPECT_EQ(skipped.Count("difficult"), 1);
  EXPECT_EQ(skipped.Count("truncated"), 1);
  EXPECT_EQ(skipped.Count("occluded"), 1);
  EXPECT_EQ(skipped.Count("all-zero or missing fine angles"), 1);

  const auto test = ListSamples(dataset, VkTestFilter());
  EXPECT_THAT(Ids(test), ElementsAre("2009_000004_1"));
}

// The command-line names select the same objects as the filters they name.
TEST_F(DatasetTest, FilterNamesSelectTheirFilters) {
  const Dataset dataset = Load();
  SampleFilter filter;
  filter.splits = {"pascal_train"};
  ASSERT_TRUE(SampleFilterByName("vk", &filter));
  EXPECT_EQ(Ids(ListSamples(dataset, filter)),
            Ids(ListSamples(dataset, VkTestFilter())));
  ASSERT_TRUE(SampleFilterByName("paper", &filter));
  EXPECT_EQ(Ids(ListSamples(dataset, filter)),
            Ids(ListSamples(dataset, PaperTrainFilter())));
  ASSERT_TRUE(SampleFilterByName("viewpoint", &filter));
  EXPECT_EQ(Ids(ListSamples(dataset, filter)),
            Ids(ListSamples(dataset, SampleFilter())));
  // "viewpoint" keeps objects that "paper" drops (truncated, occluded).
  EXPECT_GT(ListSamples(dataset, filter).size(),
            ListSamples(dataset, PaperTrainFilter()).size());

  filter = VkTestFilter();
  EXPECT_FALSE(SampleFilterByName("VK", &filter));
  EXPECT_FALSE(SampleFilterByName("", &filter));
  EXPECT_EQ(filter.splits, VkTestFilter().splits);  // left as it was
}
TEST_F(DatasetTest, ClassSourceAndSizeOptions) {
  DatasetOptions options;
  options.classes = {"bus"};
  EXPECT_EQ(Load(options).records.size(), 1u);
  options.classes = {};
  options.sources = {"imagenet"};
  EXPECT_EQ(Load(options).records.size(), 2u);
  options.sources = {};
  options.max_records_per_dir = 1;
  EXPECT_EQ(Load(options).records.size(), 3u);  // one per directory

  SampleFilter filter;
  filter.class_ids = {Pascal3dClassId("bus")};
  EXPECT_THAT(Ids(ListSamples(Load(), filter)), ElementsAre("2008_000001_2"));

  options = {};
  options.classes = {"plane"};
  Dataset dataset;
  std::string error;
  EXPECT_FALSE(LoadDataset(root_, options, &dataset, &error));
  EXPECT_THAT(error, HasSubstr("unknown class 'plane'"));
}

TEST_F(DatasetTest, UnknownSplitInFilter) {
  const Dataset dataset = Load();
  SampleFilter filter;
  filter.splits = {"rendered_train"};
  std::vector<ObjectSample> samples;
  std::string error;
  EXPECT_FALSE(ListSamples(dataset, filter, &samples, &error));
  EXPECT_THAT(error, HasSubstr("unknown split 'rendered_train'"));
  SkipCounter skipped;
  EXPECT_TRUE(ListSamples(dataset, filter, &skipped).empty());
  EXPECT_EQ(skipped.Count("split not in the dataset"), 1);
}

TEST(DatasetErrorsTest, MissingAndEmptyDirectories) {
  Dataset dataset;
  std::string error;
  EXPECT_FALSE(LoadDataset("/nonexistent/posereg", {}, &dataset, &error));
  EXPECT_EQ(error, "dataset directory '/nonexistent/posereg' does not exist");
  const test_util::ScopedTempDir dir("empty_dataset");
  const std::string& empty = dir.path();
  EXPECT_FALSE(LoadDataset(empty, {}, &dataset, &error));
  EXPECT_THAT(error, HasSubstr("neither an Annotations/ directory nor"));
  std::filesystem::create_directories(empty + "/Annotations/notaclass");
  EXPECT_FALSE(LoadDataset(empty, {}, &dataset, &error));
  EXPECT_THAT(error, HasSubstr("has no <class>_<source> directories"));
}

TEST(DatasetCombinedTest, CombinedRecordsWithEasyPoses) {
  const test_util::ScopedTempDir dir("combined");
  const std::string& root = dir.path();
  Fields person = StandardObject("person");
  RemoveField(&person, "viewpoint");
  Fields car = StandardObject("car");
  RemoveField(&car, "viewpoint");
  Fields car2 = StandardObject("car");
  RemoveField(&car2, "viewpoint");
  SetField(&car2, "occluded", Number(1, MAT_C_UINT8));
  ASSERT_TRUE(
      WriteMat(root + "/voc12val_records.mat",
               {Cell("voc12val_records",
                     {RecordStruct("2008_000001.jpg", {person, car}, nullptr),
                      RecordStruct("2008_000002.jpg", {car2}, nullptr)})},
               /*compress=*/true));
  WriteText(root + "/voc12val_easy_poses.csv",
            "class,voc_image_id,object_index,azimuth_deg,elevation_deg,"
            "theta_deg\ncar,2008_000001,2,350,358,2\n");
  Dataset dataset;
  std::string error;
  ASSERT_TRUE(LoadDataset(root, {}, &dataset, &error)) << error;
  ASSERT_EQ(dataset.records.size(), 2u);
  EXPECT_EQ(dataset.record_class, (std::vector<int>{-1, -1}));
  EXPECT_EQ(dataset.splits.at("pascal_val").size(), 2u);
  SkipCounter skipped;
  const auto samples = ListSamples(dataset, VkTestFilter(), &skipped);
  ASSERT_EQ(samples.size(), 1u);
  EXPECT_EQ(samples[0].sample_id, "2008_000001_2");
  EXPECT_EQ(samples[0].image_path, "2008_000001.jpg");
  EXPECT_EQ(samples[0].view.azimuth, 350);
  EXPECT_EQ(samples[0].view.elevation, -2);
  EXPECT_EQ(skipped.Count("occluded"), 1);

  // A pose row whose object has another class is an error naming the row.
  WriteText(root + "/voc12val_easy_poses.csv",
            "class,voc_image_id,object_index,azimuth_deg,elevation_deg,"
            "theta_deg\ncar,2008_000001,1,350,358,2\n");
  EXPECT_FALSE(LoadDataset(root, {}, &dataset, &error));
  EXPECT_THAT(error, HasSubstr("pose row 1 (car 2008_000001 object 1): the "
                               "object's class is 'person'"));
  WriteText(root + "/voc12val_easy_poses.csv",
            "class,voc_image_id,object_index,azimuth_deg,elevation_deg,"
            "theta_deg\ncar,2008_000009,1,350,358,2\n");
  EXPECT_FALSE(LoadDataset(root, {}, &dataset, &error));
  EXPECT_THAT(error, HasSubstr("no record with that image id"));
}

}  // namespace
}  // namespace posereg::data
