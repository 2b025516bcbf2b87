// Reader tests on hand-made MAT files: the writer's output, every field type
// the real files use, the viewpoint quirks, missing and mistyped fields,
// truncated and non-MAT files, combined record files, CAD models and the
// text formats.
#include "src/data/pascal3d_reader.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "src/data/dataset.h"
#include "src/data/pascal3d_writer.h"
#include "tests/data/mat_test_util.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::data {
namespace {

using ::testing::HasSubstr;
using namespace ::posereg::data::testing;  // NOLINT

class ReaderTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = temp_dir_.path(); }

  std::string Path(const std::string& name) const { return dir_ + "/" + name; }

  // Writes struct `record` with these objects to NAME.mat and reads it.
  bool WriteAndRead(const std::string& name, const std::vector<Fields>& objects,
                    Record* record, std::string* error,
                    SkipCounter* notes = nullptr, bool compress = false) {
    const std::string path = Path(name + ".mat");
    EXPECT_TRUE(
        WriteMat(path, {RecordStruct(name + ".jpg", objects)}, compress));
    return ReadRecordFile(path, record, error, notes);
  }

  const test_util::ScopedTempDir temp_dir_{"posereg_data_test"};
  std::string dir_;
};

Record SampleRecord() {
  Record record;
  record.filename = "2008_000123.jpg";
  record.width = 500;
  record.height = 333;
  record.depth = 3;
  Object car;
  car.class_name = "car";
  car.bbox = {12.5, 30, 200, 180.25};
  car.truncated = true;
  car.cad_index = 3;
  Viewpoint vp;
  vp.azimuth = 123.5;
  vp.elevation = -7.25;
  vp.theta = 2;
  vp.distance = 5.5;
  vp.px = 250;
  vp.py = 166;
  vp.azimuth_coarse = 120;
  vp.elevation_coarse = -5;
  vp.has_fine = vp.has_coarse = true;
  car.viewpoint = vp;
  Object person;
  person.class_name = "person";
  person.bbox = {1, 2, 3, 4};
  person.occluded = true;
  person.difficult = true;
  record.objects = {car, person};
  return record;
}

TEST_F(ReaderTest, ReadsTheWritersOutputUnchanged) {
  const Record original = SampleRecord();
  const std::string path = Path("2008_000123.mat");
  std::string error;
  ASSERT_TRUE(WriteRecordMat(path, original, &error)) << error;
  Record read;
  ASSERT_TRUE(ReadRecordFile(path, &read, &error)) << error;
  EXPECT_EQ(read.filename, original.filename);
  EXPECT_EQ(read.width, 500);
  EXPECT_EQ(read.height, 333);
  EXPECT_EQ(read.depth, 3);
  EXPECT_EQ(read.image_id, "2008_000123");
  EXPECT_EQ(read.annotation_path, path);
  ASSERT_EQ(read.objects.size(), 2u);
  const Object& car = read.objects[0];
  EXPECT_EQ(car.class_name, "car");
  EXPECT_EQ(car.bbox, original.objects[0].bbox);
  EXPECT_TRUE(car.truncated);
  EXPECT_FALSE(car.occluded);
  EXPECT_FALSE(car.difficult);
  EXPECT_EQ(car.cad_index, 3);
  ASSERT_TRUE(car.viewpoint.has_value());
  EXPECT_TRUE(car.viewpoint->has_fine);
  EXPECT_TRUE(car.viewpoint->has_coarse);
  EXPECT_DOUBLE_EQ(car.viewpoint->azimuth, 123.5);
  EXPECT_DOUBLE_EQ(car.viewpoint->elevation, -7.25);
  EXPECT_DOUBLE_EQ(car.viewpoint->theta, 2);
  EXPECT_DOUBLE_EQ(car.viewpoint->distance, 5.5);
  EXPECT_DOUBLE_EQ(car.viewpoint->px, 250);
  EXPECT_DOUBLE_EQ(car.viewpoint->py, 166);
  EXPECT_DOUBLE_EQ(car.viewpoint->azimuth_coarse, 120);
  EXPECT_DOUBLE_EQ(car.viewpoint->elevation_coarse, -5);
  const Object& person = read.objects[1];
  EXPECT_EQ(person.class_name, "person");
  EXPECT_TRUE(person.occluded);
  EXPECT_TRUE(person.difficult);
  EXPECT_FALSE(person.viewpoint.has_value());  // the writer's empty []
}

TEST_F(ReaderTest, ReadsEveryFieldTypeByValue) {
  Fields object = StandardObject("bus");
  SetField(&object, "bbox", Numbers({1, 2, 300, 400}, MAT_C_UINT16));
  SetField(&object, "truncated", Number(1, MAT_C_UINT8));
  SetField(&object, "occluded", Logical(true));
  SetField(&object, "difficult", Text8("1"));
  SetField(&object, "cad_index", Number(7, MAT_C_INT32));
  SetField(&object, "viewpoint",
           Struct(nullptr, {{"azimuth", Number(200, MAT_C_INT16)},
                            {"elevation", Number(-12.5, MAT_C_SINGLE)},
                            {"theta", Text(" -5 ")},
                            {"distance", Number(9, MAT_C_UINT8)},
                            {"azimuth_coarse", Number(195, MAT_C_UINT32)},
                            {"elevation_coarse", Number(-10, MAT_C_INT8)},
                            {"px", Number(250, MAT_C_INT64)},
                            {"py", Logical(true)}}));
  Fields second = StandardObject("bus");
  SetField(&second, "class", Text8("bus"));
  SetField(&second, "truncated", Logical(false));
  SetField(&second, "difficult", Text("0"));
  Record record;
  std::string error;
  ASSERT_TRUE(WriteAndRead("types", {object, second}, &record, &error))
      << error;
  ASSERT_EQ(record.objects.size(), 2u);
  const Object& o = record.objects[0];
  EXPECT_EQ(o.bbox, (std::array<double, 4>{1, 2, 300, 400}));
  EXPECT_TRUE(o.truncated);
  EXPECT_TRUE(o.occluded);
  EXPECT_TRUE(o.difficult);
  EXPECT_EQ(o.cad_index, 7);
  ASSERT_TRUE(o.viewpoint);
  EXPECT_DOUBLE_EQ(o.viewpoint->azimuth, 200);
  EXPECT_DOUBLE_EQ(o.viewpoint->elevation, -12.5);
  EXPECT_DOUBLE_EQ(o.viewpoint->theta, -5);
  EXPECT_DOUBLE_EQ(o.viewpoint->distance, 9);
  EXPECT_DOUBLE_EQ(o.viewpoint->azimuth_coarse, 195);
  EXPECT_DOUBLE_EQ(o.viewpoint->elevation_coarse, -10);
  EXPECT_DOUBLE_EQ(o.viewpoint->px, 250);
  EXPECT_DOUBLE_EQ(o.viewpoint->py, 1);
  EXPECT_DOUBLE_EQ(o.viewpoint->focal, 1);  // absent: default
  EXPECT_TRUE(o.viewpoint->has_fine);
  EXPECT_EQ(record.objects[1].class_name, "bus");
  EXPECT_FALSE(record.objects[1].truncated);
  EXPECT_FALSE(record.objects[1].difficult);
}

TEST_F(ReaderTest, ReadsCompressedFiles) {
  Record record;
  std::string error;
  ASSERT_TRUE(WriteAndRead("zipped", {StandardObject("car")}, &record, &error,
                           nullptr, /*compress=*/true))
      << error;
  ASSERT_EQ(record.objects.size(), 1u);
  EXPECT_DOUBLE_EQ(record.objects[0].viewpoint->azimuth, 30);
}

TEST_F(ReaderTest, UnknownFieldsAreIgnored) {
  Fields object = StandardObject("car");
  object.push_back({"anchors", Struct(nullptr, {{"x", Number(3)}})});
  object.push_back({"sub_label", Text("sedan")});
  Record record;
  std::string error;
  ASSERT_TRUE(WriteAndRead("extra", {object}, &record, &error)) << error;
  EXPECT_EQ(record.objects[0].class_name, "car");
}

TEST_F(ReaderTest, CoarseOnlyViewpointFallsBackToCoarseWithZeroTheta) {
  Fields object = StandardObject("car");
  SetField(&object, "viewpoint",
           ViewpointStruct({{"azimuth", 0},
                            {"elevation", 0},
                            {"theta", 0},
                            {"distance", 0},
                            {"azimuth_coarse", 45},
                            {"elevation_coarse", 15}}));
  Record record;
  std::string error;
  ASSERT_TRUE(WriteAndRead("coarse", {object}, &record, &error)) << error;
  const Viewpoint& vp = *record.objects[0].viewpoint;
  EXPECT_TRUE(vp.has_fine);
  EXPECT_EQ(vp.distance, 0);
  const ResolvedView view = ResolveViewpoint(vp);
  EXPECT_EQ(view.source, ViewSource::kCoarse);
  EXPECT_EQ(view.azimuth, 45);
  EXPECT_EQ(view.elevation, 15);
  EXPECT_EQ(view.theta, 0);
}

TEST_F(ReaderTest, FineViewpointIsUsedWhenDistanceIsNonZero) {
  Record record;
  std::string error;
  ASSERT_TRUE(WriteAndRead("fine",
                           {StandardObject("car", {1, 1, 9, 9}, 33, -4, 7, 2)},
                           &record, &error))
      << error;
  const ResolvedView view = ResolveViewpoint(*record.objects[0].viewpoint);
  EXPECT_EQ(view.source, ViewSource::kFine);
  EXPECT_EQ(view.azimuth, 33);
  EXPECT_EQ(view.elevation, -4);
  EXPECT_EQ(view.theta, 7);
}

TEST_F(ReaderTest, EmptyViewpointsMeanNoViewpoint) {
  Fields empty_double = StandardObject("car");
  SetField(&empty_double, "viewpoint", Empty());
  Fields empty_struct = StandardObject("car");
  SetField(&empty_struct, "viewpoint", EmptyStruct({"azimuth", "distance"}));
  Fields no_field = StandardObject("car");
  RemoveField(&no_field, "viewpoint");
  Record record;
  std::string error;
  ASSERT_TRUE(
      WriteAndRead("empty_vp", {empty_double, empty_struct}, &record, &error))
      << error;
  EXPECT_FALSE(record.objects[0].viewpoint.has_value());
  EXPECT_FALSE(record.objects[1].viewpoint.has_value());
  ASSERT_TRUE(WriteAndRead("no_vp", {no_field}, &record, &error)) << error;
  EXPECT_FALSE(record.objects[0].viewpoint.has_value());
}

TEST_F(ReaderTest, PartialViewpointIsCountedAndFallsBack) {
  Fields object = StandardObject("car");
  // No azimuth and no distance: only the coarse view is usable.
  SetField(&object, "viewpoint",
           ViewpointStruct({{"elevation", 3},
                            {"theta", 4},
                            {"azimuth_coarse", 90},
                            {"elevation_coarse", 20}}));
  Fields nothing = StandardObject("car");
  SetField(&nothing, "viewpoint", ViewpointStruct({{"focal", 1}}));
  Record record;
  std::string error;
  SkipCounter notes;
  ASSERT_TRUE(
      WriteAndRead("partial", {object, nothing}, &record, &error, &notes))
      << error;
  const Viewpoint& vp = *record.objects[0].viewpoint;
  EXPECT_FALSE(vp.has_fine);
  EXPECT_TRUE(vp.has_coarse);
  const ResolvedView view = ResolveViewpoint(vp);
  EXPECT_EQ(view.source, ViewSource::kCoarse);
  EXPECT_EQ(view.azimuth, 90);
  EXPECT_EQ(view.theta, 0);
  EXPECT_EQ(ResolveViewpoint(*record.objects[1].viewpoint).source,
            ViewSource::kNone);
  EXPECT_EQ(notes.Count("viewpoint without azimuth/elevation/distance"), 2);
  EXPECT_EQ(notes.Count("viewpoint with neither fine nor coarse angles"), 1);
}

TEST_F(ReaderTest, MissingFlagsDefaultToFalseAndAreCounted) {
  Fields object = StandardObject("car");
  RemoveField(&object, "difficult");
  RemoveField(&object, "cad_index");
  SetField(&object, "truncated", Empty());
  Record record;
  std::string error;
  SkipCounter notes;
  ASSERT_TRUE(WriteAndRead("flags", {object}, &record, &error, &notes))
      << error;
  EXPECT_FALSE(record.objects[0].difficult);
  EXPECT_FALSE(record.objects[0].truncated);
  EXPECT_EQ(record.objects[0].cad_index, 0);
  EXPECT_EQ(notes.Count("defaulted: missing difficult taken as 0"), 1);
}

TEST_F(ReaderTest, MissingRequiredFieldsNameTheFileAndField) {
  Record record;
  std::string error;
  Fields no_bbox = StandardObject("car");
  RemoveField(&no_bbox, "bbox");
  EXPECT_FALSE(WriteAndRead("no_bbox", {no_bbox}, &record, &error));
  EXPECT_THAT(error, HasSubstr(Path("no_bbox.mat")));
  EXPECT_THAT(error, HasSubstr("record.objects(1).bbox is missing"));
  // In a struct array the field exists; the second element's is empty.
  Fields no_bbox2 = StandardObject("car");
  RemoveField(&no_bbox2, "bbox");
  EXPECT_FALSE(WriteAndRead("empty_bbox", {StandardObject("car"), no_bbox2},
                            &record, &error));
  EXPECT_THAT(error, HasSubstr("record.objects(2).bbox has 0 values"));

  Fields no_class = StandardObject("car");
  RemoveField(&no_class, "class");
  EXPECT_FALSE(WriteAndRead("no_class", {no_class}, &record, &error));
  EXPECT_THAT(error, HasSubstr("record.objects(1).class is missing"));

  const std::string no_filename = Path("no_filename.mat");
  ASSERT_TRUE(
      WriteMat(no_filename, {Struct("record", {{"imgsize", Numbers({5, 5, 3})},
                                               {"objects", Empty()}})}));
  EXPECT_FALSE(ReadRecordFile(no_filename, &record, &error));
  EXPECT_THAT(error, HasSubstr(no_filename + ": record.filename is missing"));

  const std::string no_objects = Path("no_objects.mat");
  ASSERT_TRUE(
      WriteMat(no_objects, {Struct("record", {{"filename", Text("a.jpg")},
                                              {"imgsize", Numbers({5, 5})}})}));
  EXPECT_FALSE(ReadRecordFile(no_objects, &record, &error));
  EXPECT_THAT(error, HasSubstr("record.objects is missing"));

  const std::string bad_size = Path("bad_size.mat");
  ASSERT_TRUE(WriteMat(bad_size, {Struct("record", {{"filename", Text("a.jpg")},
                                                    {"imgsize", Numbers({5})},
                                                    {"objects", Empty()}})}));
  EXPECT_FALSE(ReadRecordFile(bad_size, &record, &error));
  EXPECT_THAT(error, HasSubstr("record.imgsize has 1 values"));
}

TEST_F(ReaderTest, RecordWithoutObjectsHasNone) {
  Record record;
  std::string error;
  ASSERT_TRUE(WriteAndRead("none", {}, &record, &error)) << error;
  EXPECT_TRUE(record.objects.empty());
  EXPECT_EQ(record.width, 500);
  EXPECT_EQ(record.height, 375);
}

TEST_F(ReaderTest, WrongTypesAreErrorsNamingTheField) {
  struct Case {
    const char* field;
    matvar_t* value;
    const char* message;
  };
  std::vector<Case> cases = {
      {"bbox", Struct(nullptr, {{"x", Number(1)}}),
       "record.objects(1).bbox is a struct, expected numbers"},
      {"bbox", Numbers({1, 2, 3}), "bbox has 3 values, expected 4"},
      {"class", Number(3),
       "record.objects(1).class is a double, expected text"},
      {"truncated", Text("yes"), "truncated is the text 'yes', not a number"},
      {"truncated", Numbers({0, 1}), "truncated has 2 values, expected 1"},
      {"cad_index", Number(2.5), "cad_index is 2.500000, expected a one-based"},
      {"viewpoint", Number(5), "viewpoint is a double, expected a struct"},
      {"viewpoint", Struct(nullptr, {{"azimuth", Text("abc")}}),
       "record.objects(1).viewpoint.azimuth is the text 'abc', not a number"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    Fields object = StandardObject("car");
    SetField(&object, cases[i].field, cases[i].value);
    Record record;
    std::string error;
    const std::string name = "wrong_" + std::to_string(i);
    EXPECT_FALSE(WriteAndRead(name, {object}, &record, &error)) << i;
    EXPECT_THAT(error, HasSubstr(Path(name + ".mat"))) << i;
    EXPECT_THAT(error, HasSubstr(cases[i].message)) << i;
  }
}

TEST_F(ReaderTest, NonMatAndMissingFilesAreErrors) {
  Record record;
  std::string error;
  EXPECT_FALSE(ReadRecordFile(Path("absent.mat"), &record, &error));
  EXPECT_THAT(error, HasSubstr("absent.mat: cannot open"));

  WriteText(Path("text.mat"), "class,bbox\ncar,1 2 3 4\n");
  EXPECT_FALSE(ReadRecordFile(Path("text.mat"), &record, &error));
  EXPECT_THAT(error, HasSubstr("text.mat: not a MAT file"));

  WriteText(Path("empty.mat"), "");
  EXPECT_FALSE(ReadRecordFile(Path("empty.mat"), &record, &error));
  EXPECT_THAT(error, HasSubstr("empty.mat"));

  ASSERT_TRUE(WriteMat(Path("other.mat"), [] {
    matvar_t* v = Number(3);
    v->name = strdup("something");
    return std::vector<matvar_t*>{v};
  }()));
  EXPECT_FALSE(ReadRecordFile(Path("other.mat"), &record, &error));
  EXPECT_THAT(error, HasSubstr("no variable 'record'"));

  ASSERT_TRUE(WriteMat(Path("record_number.mat"), [] {
    matvar_t* v = Number(3);
    v->name = strdup("record");
    return std::vector<matvar_t*>{v};
  }()));
  EXPECT_FALSE(ReadRecordFile(Path("record_number.mat"), &record, &error));
  EXPECT_THAT(error, HasSubstr("record is a double, expected a struct"));
}

// Truncating a valid file anywhere must give an error, or (when only
// trailing padding was cut) exactly the original record; never a crash or a
// silently different record.
void CheckTruncations(const std::string& path, const std::string& dir) {
  const std::string bytes = ReadBytes(path);
  Record original;
  std::string error;
  ASSERT_TRUE(ReadRecordFile(path, &original, &error)) << error;
  int failures = 0;
  const size_t step = bytes.size() > 400 ? bytes.size() / 200 : 1;
  for (size_t length = 0; length < bytes.size(); length += step) {
    const std::string cut = dir + "/cut.mat";
    WriteText(cut, bytes.substr(0, length));
    Record record;
    if (ReadRecordFile(cut, &record, &error)) {
      ASSERT_EQ(record.objects.size(), original.objects.size()) << length;
      for (size_t k = 0; k < record.objects.size(); ++k) {
        EXPECT_EQ(record.objects[k].bbox, original.objects[k].bbox) << length;
        EXPECT_EQ(record.objects[k].viewpoint.has_value(),
                  original.objects[k].viewpoint.has_value())
            << length;
      }
      EXPECT_GE(length + 8, bytes.size()) << "read a record from " << length
                                          << " of " << bytes.size() << " bytes";
    } else {
      ++failures;
      EXPECT_THAT(error, HasSubstr(cut)) << length;
    }
  }
  EXPECT_GT(failures, 0);
}

TEST_F(ReaderTest, TruncatedFilesAreErrorsNotCrashes) {
  const std::string plain = Path("plain.mat");
  ASSERT_TRUE(WriteMat(
      plain, {RecordStruct("plain.jpg",
                           {StandardObject("car"), StandardObject("bus")})}));
  CheckTruncations(plain, dir_);
  const std::string zipped = Path("zipped.mat");
  ASSERT_TRUE(WriteMat(zipped,
                       {RecordStruct("zipped.jpg", {StandardObject("car"),
                                                    StandardObject("bus")})},
                       /*compress=*/true));
  CheckTruncations(zipped, dir_);
}

TEST_F(ReaderTest, CorruptBytesAreErrorsOrReadValuesNotCrashes) {
  const std::string path = Path("good.mat");
  ASSERT_TRUE(WriteMat(path,
                       {RecordStruct("good.jpg", {StandardObject("car")})},
                       /*compress=*/true));
  const std::string bytes = ReadBytes(path);
  int errors = 0;
  for (size_t offset = 128; offset < bytes.size(); offset += 7) {
    std::string corrupt = bytes;
    corrupt[offset] = static_cast<char>(corrupt[offset] ^ 0x5A);
    WriteText(Path("corrupt.mat"), corrupt);
    Record record;
    std::string error;
    if (!ReadRecordFile(Path("corrupt.mat"), &record, &error)) {
      ++errors;
      EXPECT_THAT(error, HasSubstr("corrupt.mat"));
    }
  }
  // Flipped bits in a zlib stream are caught by its checksum.
  EXPECT_GT(errors, 0);
}

TEST_F(ReaderTest, ReadsCombinedFilesAsCellsOrStructArrays) {
  const std::string cells = Path("cells.mat");
  ASSERT_TRUE(WriteMat(
      cells,
      {Cell("all_records",
            {RecordStruct("2008_000001.jpg", {StandardObject("car")}, nullptr),
             RecordStruct("2008_000002.jpg",
                          {StandardObject("bus"), StandardObject("person")},
                          nullptr)})},
      /*compress=*/true));
  std::vector<Record> records;
  std::string error;
  ASSERT_TRUE(ReadRecordsFile(cells, "all_records", &records, &error)) << error;
  ASSERT_EQ(records.size(), 2u);
  EXPECT_EQ(records[0].image_id, "2008_000001");
  EXPECT_EQ(records[1].image_id, "2008_000002");
  ASSERT_EQ(records[1].objects.size(), 2u);
  EXPECT_EQ(records[1].objects[1].class_name, "person");

  const std::string array = Path("array.mat");
  Fields first = {{"filename", Text("a.jpg")},
                  {"imgsize", Numbers({10, 20, 3}, MAT_C_UINT16)},
                  {"objects", StructArray(nullptr, {StandardObject("boat")})}};
  Fields second = {{"filename", Text("b.jpg")},
                   {"imgsize", Numbers({30, 40, 3}, MAT_C_UINT8)},
                   {"objects", Empty()}};
  ASSERT_TRUE(WriteMat(array, {StructArray("recs", {first, second})}));
  ASSERT_TRUE(ReadRecordsFile(array, "recs", &records, &error)) << error;
  ASSERT_EQ(records.size(), 2u);
  EXPECT_EQ(records[0].objects[0].class_name, "boat");
  EXPECT_EQ(records[1].width, 30);
  EXPECT_TRUE(records[1].objects.empty());

  // A broken element is named by its index.
  Fields fine = {{"filename", Text("d.jpg")},
                 {"imgsize", Numbers({30, 40, 3})},
                 {"objects", Empty()}};
  Fields broken = {{"filename", Text("c.jpg")},
                   {"imgsize", Numbers({30, 40, 3})},
                   {"objects", Number(4)}};
  ASSERT_TRUE(WriteMat(
      Path("broken.mat"),
      {Cell("recs", {Struct(nullptr, fine), Struct(nullptr, broken)})}));
  EXPECT_FALSE(ReadRecordsFile(Path("broken.mat"), "recs", &records, &error));
  EXPECT_THAT(error, HasSubstr("recs{2}.objects is a double"));
}

TEST_F(ReaderTest, CadMatRoundTripAndBadFaces) {
  CadModel model;
  model.vertices.resize(3, 4);
  model.vertices << 0, 1, 0, 0,  //
      0, 0, 1, 0,                //
      0, 0, 0, 1;
  model.faces.resize(3, 2);
  model.faces << 0, 0,  //
      1, 2,             //
      2, 3;
  CadModel second = model;
  second.vertices *= 2;
  std::string error;
  ASSERT_TRUE(WriteCadMat(Path("car.mat"), "car", {model, second}, &error))
      << error;
  std::vector<CadModel> models;
  ASSERT_TRUE(ReadCadMat(Path("car.mat"), "car", &models, &error)) << error;
  ASSERT_EQ(models.size(), 2u);
  EXPECT_EQ(models[0].vertices, model.vertices);
  EXPECT_EQ(models[0].faces, model.faces);
  EXPECT_EQ(models[1].vertices, second.vertices);

  EXPECT_FALSE(ReadCadMat(Path("car.mat"), "bus", &models, &error));
  EXPECT_THAT(error, HasSubstr("no variable 'bus'"));

  // Face index 5 of 4 vertices (one-based), stored as uint8.
  ASSERT_TRUE(WriteMat(
      Path("bad.mat"),
      {StructArray("car",
                   {{{"vertices",
                      Numbers({0, 1, 0, 0, 0, 1, 0, 0, 0}, MAT_C_DOUBLE, 3, 3)},
                     {"faces", Numbers({1, 2, 5}, MAT_C_UINT8, 1, 3)}}})}));
  EXPECT_FALSE(ReadCadMat(Path("bad.mat"), "car", &models, &error));
  EXPECT_THAT(error, HasSubstr("car(1).faces(1,3) is 5.000000"));

  ASSERT_TRUE(WriteMat(
      Path("wide.mat"),
      {StructArray("car",
                   {{{"vertices", Numbers({0, 1, 0, 0}, MAT_C_DOUBLE, 1, 4)},
                     {"faces", Numbers({1, 1, 1}, MAT_C_DOUBLE, 1, 3)}}})}));
  EXPECT_FALSE(ReadCadMat(Path("wide.mat"), "car", &models, &error));
  EXPECT_THAT(error, HasSubstr("vertices is 1 x 4, expected N x 3"));
}

TEST_F(ReaderTest, OffFilesWithQuirks) {
  CadModel model;
  std::string error;
  WriteText(Path("quad.off"),
            "# a unit square pyramid\nOFF\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
            "0.5 0.5 1  # apex\n4 0 1 2 3\n3 0 1 4\n");
  ASSERT_TRUE(ReadCadOff(Path("quad.off"), &model, &error)) << error;
  EXPECT_EQ(model.vertices.cols(), 5);
  EXPECT_DOUBLE_EQ(model.vertices(2, 4), 1);
  ASSERT_EQ(model.faces.cols(), 3);  // the quad becomes two triangles
  EXPECT_EQ(model.faces.col(0), Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(model.faces.col(1), Eigen::Vector3i(0, 2, 3));
  EXPECT_EQ(model.faces.col(2), Eigen::Vector3i(0, 1, 4));

  WriteText(Path("glued.off"), "OFF3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  ASSERT_TRUE(ReadCadOff(Path("glued.off"), &model, &error)) << error;
  EXPECT_EQ(model.faces.cols(), 1);

  CadModel written;
  written.vertices = Eigen::Matrix3Xd::Identity(3, 3);
  written.faces = Eigen::Matrix3Xi(3, 1);
  written.faces << 0, 1, 2;
  ASSERT_TRUE(WriteCadOff(Path("01.off"), written, &error)) << error;
  ASSERT_TRUE(ReadCadOff(Path("01.off"), &model, &error)) << error;
  EXPECT_EQ(model.vertices, written.vertices);
  EXPECT_EQ(model.faces, written.faces);

  WriteText(Path("range.off"), "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
  EXPECT_FALSE(ReadCadOff(Path("range.off"), &model, &error));
  EXPECT_THAT(error, HasSubstr("range.off:6: face index out of range"));
  WriteText(Path("short.off"), "OFF\n3 1 0\n0 0 0\n1 0 0\n");
  EXPECT_FALSE(ReadCadOff(Path("short.off"), &model, &error));
  EXPECT_THAT(error, HasSubstr("truncated"));
  WriteText(Path("ply.off"), "ply\nformat ascii 1.0\n");
  EXPECT_FALSE(ReadCadOff(Path("ply.off"), &model, &error));
  EXPECT_THAT(error, HasSubstr("expected the header 'OFF'"));
}

TEST_F(ReaderTest, ImageSetsTakeTheFirstToken) {
  WriteText(Path("set.txt"), "2008_000001\n2008_000002  1\n\n  n0123_4 -1\r\n");
  std::vector<std::string> ids;
  std::string error;
  ASSERT_TRUE(ReadImageSet(Path("set.txt"), &ids, &error)) << error;
  EXPECT_EQ(
      ids, (std::vector<std::string>{"2008_000001", "2008_000002", "n0123_4"}));
  EXPECT_FALSE(ReadImageSet(Path("none.txt"), &ids, &error));
}

TEST_F(ReaderTest, EasyPosesCsvHeaderAndWrapping) {
  WriteText(Path("poses.csv"),
            "class,voc_image_id,object_index,azimuth_deg,elevation_deg,"
            "theta_deg\r\naeroplane,2008_000021,1,15,359,3\n"
            "car,2008_000022,2,359,5,181\n");
  std::vector<EasyPoseRow> rows;
  std::string error;
  ASSERT_TRUE(ReadEasyPosesCsv(Path("poses.csv"), &rows, &error)) << error;
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1].class_name, "car");
  EXPECT_EQ(rows[1].object_index, 2);
  const Viewpoint a = EasyPoseViewpoint(rows[0]);
  EXPECT_EQ(a.azimuth, 15);
  EXPECT_EQ(a.elevation, -1);
  EXPECT_EQ(a.theta, 3);
  EXPECT_TRUE(a.has_fine);
  EXPECT_NE(a.distance, 0);  // unknown, but not "coarse only"
  const Viewpoint b = EasyPoseViewpoint(rows[1]);
  EXPECT_EQ(b.azimuth, 359);
  EXPECT_EQ(b.theta, -179);

  WriteText(Path("bad_header.csv"), "class,image,object,az,el,th\n");
  EXPECT_FALSE(ReadEasyPosesCsv(Path("bad_header.csv"), &rows, &error));
  EXPECT_THAT(error, HasSubstr("bad_header.csv:1: header is"));
  WriteText(Path("bad_row.csv"),
            "class,voc_image_id,object_index,azimuth_deg,elevation_deg,"
            "theta_deg\ncar,2008_000022,0,1,2,3\n");
  EXPECT_FALSE(ReadEasyPosesCsv(Path("bad_row.csv"), &rows, &error));
  EXPECT_THAT(error, HasSubstr("bad_row.csv:2: object_index '0'"));
  WriteText(Path("bad_class.csv"),
            "class,voc_image_id,object_index,azimuth_deg,elevation_deg,"
            "theta_deg\nperson,2008_000022,1,1,2,3\n");
  EXPECT_FALSE(ReadEasyPosesCsv(Path("bad_class.csv"), &rows, &error));
  EXPECT_THAT(error, HasSubstr("unknown class 'person'"));
}

TEST(SkipCounterTest, CountsMergesAndSummarises) {
  SkipCounter a, b;
  a.Add("difficult", "x object 1");
  a.Add("difficult", "y object 2");
  b.Add("occluded");
  a.Merge(b);
  EXPECT_EQ(a.Count("difficult"), 2);
  EXPECT_EQ(a.Count("occluded"), 1);
  EXPECT_EQ(a.Count("truncated"), 0);
  EXPECT_EQ(a.Total(), 3);
  EXPECT_EQ(a.Summary(), "  2  difficult\n  1  occluded\n");
  ASSERT_EQ(a.examples().size(), 3u);
  EXPECT_EQ(a.examples()[0], "difficult: x object 1");
}

}  // namespace
}  // namespace posereg::data
