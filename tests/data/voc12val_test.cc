// The real VOC2012 val records and the V&K easy-pose table from
// ../shared/data/pascal3d (POSEREG_SHARED_DIR). Skipped, saying why, when the
// files are absent. The records file is read once for the whole suite (it
// takes a few seconds: matio seeks a lot on nested compressed structs).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <memory>
#include <set>

#include "src/data/dataset.h"
#include "src/data/pascal3d_reader.h"
#include "tests/data/mat_test_util.h"
#include "tests/fixtures/shared_pascal3d.h"

namespace posereg::data {
namespace {

class Voc12ValTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string dir = test_fixtures::SharedPascal3dDir();
    dir_ = new std::string(
        std::filesystem::exists(dir + "/voc12val_records.mat") ? dir : "");
    if (dir_->empty()) return;
    records_ = new std::vector<Record>();
    error_ = new std::string();
    ok_ = ReadRecordsFile(*dir_ + "/voc12val_records.mat", "voc12val_records",
                          records_, error_);
    rows_ = new std::vector<EasyPoseRow>();
    csv_ok_ =
        ReadEasyPosesCsv(*dir_ + "/voc12val_easy_poses.csv", rows_, error_);
  }
  static void TearDownTestSuite() {
    delete dir_;
    delete records_;
    delete rows_;
    delete error_;
  }
  void SetUp() override {
    if (dir_->empty()) {
      GTEST_SKIP() << "voc12val_records.mat not found: set POSEREG_SHARED_DIR "
                      "to the directory holding data/pascal3d/ (default "
                      "<source>/../shared)";
    }
    ASSERT_TRUE(ok_) << *error_;
    ASSERT_TRUE(csv_ok_) << *error_;
  }

  static std::string* dir_;
  static std::vector<Record>* records_;
  static std::vector<EasyPoseRow>* rows_;
  static std::string* error_;
  static bool ok_;
  static bool csv_ok_;
};

std::string* Voc12ValTest::dir_ = nullptr;
std::vector<Record>* Voc12ValTest::records_ = nullptr;
std::vector<EasyPoseRow>* Voc12ValTest::rows_ = nullptr;
std::string* Voc12ValTest::error_ = nullptr;
bool Voc12ValTest::ok_ = false;
bool Voc12ValTest::csv_ok_ = false;

TEST_F(Voc12ValTest, ReadsAllRecords) {
  ASSERT_EQ(records_->size(), 5823u);
  const Record& first = records_->front();
  EXPECT_EQ(first.filename, "2008_000002.jpg");
  EXPECT_EQ(first.image_id, "2008_000002");
  EXPECT_EQ(first.width, 500);
  EXPECT_EQ(first.height, 375);
  EXPECT_EQ(first.depth, 3);
  ASSERT_EQ(first.objects.size(), 1u);
  EXPECT_EQ(first.objects[0].class_name, "tvmonitor");
  EXPECT_EQ(first.objects[0].bbox, (std::array<double, 4>{34, 11, 448, 293}));
  std::set<std::string> ids;
  size_t objects = 0;
  for (const Record& r : *records_) {
    ids.insert(r.image_id);
    objects += r.objects.size();
    EXPECT_GT(r.width, 0);
    EXPECT_GT(r.height, 0);
    for (const Object& o : r.objects) {
      EXPECT_FALSE(o.class_name.empty());
      EXPECT_LE(o.bbox[0], o.bbox[2]);
      EXPECT_LE(o.bbox[1], o.bbox[3]);
      EXPECT_FALSE(o.viewpoint.has_value());  // VOC records carry none
    }
  }
  EXPECT_EQ(ids.size(), 5823u);
  EXPECT_EQ(objects, 15787u);  // every VOC2012 val object, all classes
}

TEST_F(Voc12ValTest, EveryEasyPoseJoinsAnEasyObjectOfItsClass) {
  ASSERT_EQ(rows_->size(), 2108u);
  std::map<std::string, const Record*> by_id;
  for (const Record& r : *records_) by_id[r.image_id] = &r;
  std::map<std::string, int> per_class;
  std::set<std::pair<std::string, int>> seen;
  for (const EasyPoseRow& row : *rows_) {
    auto it = by_id.find(row.image_id);
    ASSERT_NE(it, by_id.end()) << row.image_id;
    const Record& record = *it->second;
    ASSERT_GE(row.object_index, 1);
    ASSERT_LE(row.object_index, static_cast<int>(record.objects.size()))
        << row.image_id;
    const Object& object = record.objects[row.object_index - 1];
    EXPECT_EQ(object.class_name, row.class_name) << row.image_id;
    EXPECT_FALSE(object.difficult) << row.image_id;
    EXPECT_FALSE(object.truncated) << row.image_id;
    EXPECT_FALSE(object.occluded) << row.image_id;
    EXPECT_TRUE(seen.insert({row.image_id, row.object_index}).second);
    ++per_class[row.class_name];
  }
  const std::map<std::string, int> expected = {
      {"aeroplane", 275}, {"bicycle", 118}, {"boat", 232},  {"bottle", 248},
      {"bus", 154},       {"car", 308},     {"chair", 244}, {"diningtable", 21},
      {"motorbike", 134}, {"sofa", 39},     {"train", 113}, {"tvmonitor", 222}};
  EXPECT_EQ(per_class, expected);
}

TEST_F(Voc12ValTest, VkFilterOnAttachedPosesGivesThe2108Objects) {
  Dataset dataset = DatasetFromRecords(*records_, "pascal_val");
  std::string error;
  ASSERT_TRUE(AttachEasyPoses(*rows_, &dataset, &error)) << error;
  SkipCounter skipped;
  const std::vector<ObjectSample> samples =
      ListSamples(dataset, VkTestFilter(), &skipped);
  std::map<std::string, int> per_class;
  for (const ObjectSample& s : samples) {
    ++per_class[Pascal3dClasses()[s.class_id]];
  }
  // Objects of rows whose angles are all 0 would be dropped by V&K; the
  // table holds none of them.
  EXPECT_EQ(samples.size(), 2108u);
  EXPECT_EQ(per_class["car"], 308);
  EXPECT_EQ(per_class["diningtable"], 21);
  EXPECT_EQ(per_class["aeroplane"], 275);
  // The 12-class easy objects without a pose are what the filter counted.
  EXPECT_GT(skipped.Count("no viewpoint"), 0);
  EXPECT_GT(skipped.Count("difficult"), 0);
  // Sample ids are "<image>_<one-based object>" as in the CSV.
  std::set<std::string> csv_ids;
  for (const EasyPoseRow& row : *rows_) {
    csv_ids.insert(row.image_id + "_" + std::to_string(row.object_index));
  }
  for (const ObjectSample& s : samples) {
    EXPECT_TRUE(csv_ids.count(s.sample_id)) << s.sample_id;
  }
}

}  // namespace
}  // namespace posereg::data
