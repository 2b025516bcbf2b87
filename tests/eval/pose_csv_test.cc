#include "src/eval/pose_csv.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "src/data/dataset.h"
#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "tests/fixtures/scoped_temp_dir.h"
#include "tests/fixtures/shared_pascal3d.h"

namespace posereg::eval {
namespace {

using testing::ElementsAre;
using testing::HasSubstr;

so3::Mat3<double> FromDegrees(double azimuth, double elevation, double theta) {
  return so3::ViewpointToRotation(
      so3::DegToRad(azimuth), so3::DegToRad(elevation), so3::DegToRad(theta));
}

double MaxDifference(const so3::Mat3<double>& a, const so3::Mat3<double>& b) {
  return (a - b).cwiseAbs().maxCoeff();
}

const char kMatrixHeader[] =
    "sample_id,class,r11,r12,r13,r21,r22,r23,r31,r32,r33\n";

// "id,car,m11,...,m33\n" with the entries printed by `format`.
std::string MatrixRow(const std::string& id, const so3::Mat3<double>& m,
                      const char* format) {
  std::string row = id + ",car";
  for (int k = 0; k < 9; ++k) {
    char buffer[40];
    std::snprintf(buffer, sizeof(buffer), format, m(k / 3, k % 3));
    row += ",";
    row += buffer;
  }
  return row + "\n";
}

// Uniform random rotations from normalised Gaussian quaternions (Eigen's
// conversion, independent of src/so3).
std::vector<so3::Mat3<double>> RandomRotations(int count, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  std::vector<so3::Mat3<double>> rotations;
  for (int i = 0; i < count; ++i) {
    Eigen::Quaterniond q(normal(rng), normal(rng), normal(rng), normal(rng));
    q.normalize();
    rotations.push_back(q.toRotationMatrix());
  }
  return rotations;
}

double Orthogonality(const so3::Mat3<double>& m) {
  return (m.transpose() * m - so3::Mat3<double>::Identity())
      .cwiseAbs()
      .maxCoeff();
}

class PoseCsvTest : public testing::Test {
 protected:
  void SetUp() override { dir_ = temp_dir_.path(); }

  std::string Write(const std::string& name, const std::string& contents) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path) << contents;
    return path;
  }

  // Reads predictions expecting failure; returns the error, which must be
  // one line starting with the file name.
  std::string ReadError(const std::string& contents,
                        const PoseCsvOptions& options = {}) {
    const std::string path = Write("bad.csv", contents);
    std::vector<PosePrediction> predictions;
    std::string error;
    EXPECT_FALSE(ReadPredictionsCsv(path, options, &predictions, &error));
    EXPECT_TRUE(predictions.empty());
    EXPECT_THAT(error, testing::StartsWith(path + ":"));
    EXPECT_EQ(error.find('\n'), std::string::npos) << error;
    return error;
  }

  // Reads predictions expecting success.
  std::vector<PosePrediction> Read(const std::string& contents,
                                   const PoseCsvOptions& options = {},
                                   PoseCsvInfo* info = nullptr) {
    const std::string path = Write("good.csv", contents);
    std::vector<PosePrediction> predictions;
    std::string error;
    EXPECT_TRUE(ReadPredictionsCsv(path, options, &predictions, &error, info))
        << error;
    return predictions;
  }

  std::string GoodPath() const { return (dir_ / "good.csv").string(); }

  const test_util::ScopedTempDir temp_dir_{"posereg_pose_csv_test"};
  std::filesystem::path dir_;
};

TEST_F(PoseCsvTest, ReadsViewpointForm) {
  const std::string path =
      Write("p.csv",
            "sample_id, class, azimuth, elevation, theta\r\n"
            "x1,car,30,10,-5\r\n\r\n"
            "x2 , tvmonitor , 359.5 , -89 , 180\n");
  std::vector<PosePrediction> predictions;
  std::string error;
  PoseCsvInfo info;
  ASSERT_TRUE(ReadPredictionsCsv(path, {}, &predictions, &error, &info))
      << error;
  EXPECT_EQ(info.form, PoseCsvForm::kViewpoint);
  ASSERT_EQ(predictions.size(), 2u);
  EXPECT_EQ(predictions[0].sample_id, "x1");
  EXPECT_EQ(predictions[0].class_id, 5);
  EXPECT_EQ(predictions[0].source.line, 2);
  EXPECT_EQ(predictions[1].sample_id, "x2");
  EXPECT_EQ(predictions[1].class_id, 11);
  EXPECT_EQ(predictions[1].source.line, 4);
  const so3::Mat3<double> expected = so3::ViewpointToRotation(
      so3::DegToRad(30.0), so3::DegToRad(10.0), so3::DegToRad(-5.0));
  EXPECT_LT((predictions[0].rotation - expected).cwiseAbs().maxCoeff(), 1e-15);
}

TEST_F(PoseCsvTest, ReadsMatrixFormInAnyColumnOrder) {
  // R = Rz(90 deg): rows (0 -1 0), (1 0 0), (0 0 1); columns permuted.
  const std::string path =
      Write("m.csv",
            "class,r33,r32,r31,r23,r22,r21,r13,r12,r11,sample_id\n"
            "boat,1,0,0,0,0,1,0,-1,0,id7\n");
  std::vector<PoseGroundTruth> gt;
  std::string error;
  PoseCsvInfo info;
  ASSERT_TRUE(ReadGroundTruthCsv(path, {}, &gt, &error, &info)) << error;
  EXPECT_EQ(info.form, PoseCsvForm::kRotationMatrix);
  ASSERT_EQ(gt.size(), 1u);
  EXPECT_EQ(gt[0].sample_id, "id7");
  EXPECT_EQ(gt[0].class_id, 2);
  so3::Mat3<double> expected;
  expected << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  EXPECT_LT((gt[0].rotation - expected).cwiseAbs().maxCoeff(), 1e-15);
}

TEST_F(PoseCsvTest, SixDecimalMatricesAreAcceptedAndProjected) {
  // Rz(30 deg) printed with 6 decimals: off the manifold by ~1e-7.
  const std::string path =
      Write("m.csv",
            "sample_id,class,r11,r12,r13,r21,r22,r23,r31,r32,r33\n"
            "a,bus,0.866025,-0.500000,0,0.500000,0.866025,0,0,0,1\n");
  std::vector<PosePrediction> p;
  std::string error;
  ASSERT_TRUE(ReadPredictionsCsv(path, {}, &p, &error)) << error;
  EXPECT_TRUE(so3::IsRotation(p[0].rotation, 1e-12));
}

TEST_F(PoseCsvTest, ErrorsNameFileLineAndField) {
  const std::string header = "sample_id,class,azimuth,elevation,theta\n";
  std::string error = ReadError(header + "a,car,1,2,3\nb,car,1,abc,3\n");
  EXPECT_THAT(error, HasSubstr(":3: field 'elevation': 'abc' is not a number"));

  error = ReadError(header + "a,car,1,2,nan\n");
  EXPECT_THAT(error, HasSubstr(":2: field 'theta': value 'nan' is not finite"));

  error = ReadError(header + "a,car,inf,2,3\n");
  EXPECT_THAT(error, HasSubstr(":2: field 'azimuth'"));
  EXPECT_THAT(error, HasSubstr("not finite"));

  error = ReadError(header + "a,car,1,,3\n");
  EXPECT_THAT(error, HasSubstr(":2: field 'elevation': empty value"));

  error = ReadError(header + "a,plane,1,2,3\n");
  EXPECT_THAT(error, HasSubstr(":2: field 'class': unknown class 'plane'"));

  error = ReadError(header + "a,car,1,2,3\nb,car,1,2,3\na,car,4,5,6\n");
  EXPECT_THAT(error, HasSubstr(":4: field 'sample_id': duplicate sample 'a' "
                               "(first on line 2)"));

  error = ReadError(header + "a,car,1,2\n");
  EXPECT_THAT(error, HasSubstr(":2: expected 5 comma-separated fields"));

  error = ReadError(header + ",car,1,2,3\n");
  EXPECT_THAT(error, HasSubstr(":2: field 'sample_id': empty sample id"));
}

TEST_F(PoseCsvTest, HeaderErrors) {
  EXPECT_THAT(ReadError(""), HasSubstr("empty file"));
  EXPECT_THAT(ReadError("sample_id,class,azimuth,elevation\n"),
              HasSubstr(":1: field 'theta': missing column"));
  EXPECT_THAT(ReadError("sample_id,class,azimuth,elevation,theta,r11\n"),
              HasSubstr("both viewpoint"));
  EXPECT_THAT(ReadError("sample_id,class,foo\n"),
              HasSubstr("needs columns azimuth,elevation,theta"));
  EXPECT_THAT(ReadError("sample_id,class,az,el,ct\n"),
              HasSubstr("az/el/ct are not read as azimuth/elevation/theta"));
  EXPECT_THAT(ReadError("sample_id,class,azimuth,azimuth,elevation,theta\n"),
              HasSubstr("field 'azimuth': column appears twice"));
}

TEST_F(PoseCsvTest, RejectsNonRotationMatrices) {
  const std::string header =
      "sample_id,class,r11,r12,r13,r21,r22,r23,r31,r32,r33\n";
  // A reflection (det -1).
  std::string error = ReadError(header + "a,sofa,-1,0,0,0,1,0,0,0,1\n");
  EXPECT_THAT(error, HasSubstr(":2: field 'r11..r33': not a rotation matrix"));
  // A scaled rotation.
  error = ReadError(header + "a,sofa,2,0,0,0,2,0,0,0,2\n");
  EXPECT_THAT(error, HasSubstr("not a rotation matrix"));
  // Off by 1e-3 in one entry.
  error = ReadError(header + "a,sofa,1.001,0,0,0,1,0,0,0,1\n");
  EXPECT_THAT(error, HasSubstr("not a rotation matrix"));
}

TEST_F(PoseCsvTest, MissingFile) {
  std::vector<PosePrediction> p;
  std::string error;
  EXPECT_FALSE(
      ReadPredictionsCsv((dir_ / "nope.csv").string(), {}, &p, &error));
  EXPECT_THAT(error, HasSubstr("nope.csv: cannot open the file"));
}

TEST_F(PoseCsvTest, QuotedFieldsAsRfc4180) {
  PoseCsvInfo info;
  const std::vector<PosePrediction> p = Read(
      "\"sample_id\",\"class\",\"azimuth\",\"elevation\",\"theta\"\n"
      "\"a,b\",car,\"30\",10,-5\n"
      "\"say \"\"hi\"\"\",\"bus\",40,20,0\n",
      {}, &info);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0].sample_id, "a,b");
  EXPECT_EQ(p[0].class_id, 5);
  EXPECT_LT(MaxDifference(p[0].rotation, FromDegrees(30, 10, -5)), 1e-15);
  EXPECT_EQ(p[1].sample_id, "say \"hi\"");
  EXPECT_EQ(p[1].class_id, 4);
  EXPECT_EQ(p[1].source.line, 3);
  EXPECT_TRUE(info.ignored_columns.empty());
}

TEST_F(PoseCsvTest, QuotedFieldSpanningLinesKeepsLineNumbers) {
  const std::string header = "sample_id,class,azimuth,elevation,theta\n";
  const std::vector<PosePrediction> p =
      Read(header +
           "a,car,30,10,-5\n"                           // line 2
           "\"two\nlines\",car,40,10,0\n"               // lines 3-4
           "\"crlf\r\nthree\r\nlines\",bus,50,0,0\r\n"  // lines 5-7
           "d,bus,60,0,0\n");                           // line 8
  ASSERT_EQ(p.size(), 4u);
  EXPECT_EQ(p[1].sample_id, "two\nlines");
  EXPECT_EQ(p[1].source.line, 3);
  EXPECT_EQ(p[2].sample_id, "crlf\nthree\nlines");
  EXPECT_EQ(p[2].source.line, 5);
  EXPECT_EQ(p[3].source.line, 8);
  EXPECT_LT(MaxDifference(p[3].rotation, FromDegrees(60, 0, 0)), 1e-15);
  // Errors name the record's first line, and later lines count the breaks.
  EXPECT_THAT(ReadError(header + "\"two\nlines\",plane,40,10,0\n"),
              HasSubstr(":2: field 'class': unknown class 'plane'"));
  EXPECT_THAT(ReadError(header + "\"two\nlines\",car,40,10,0\nb,car,x,1,2\n"),
              HasSubstr(":4: field 'azimuth': 'x' is not a number"));
}

TEST_F(PoseCsvTest, UnterminatedQuoteNamesItsLine) {
  const std::string header = "sample_id,class,azimuth,elevation,theta\n";
  EXPECT_THAT(
      ReadError(header + "a,car,1,2,3\nb,\"car,1,2,3\nc,car,4,5,6\n"),
      HasSubstr(":3: field 'class': the double quote opening this field is "
                "never closed"));
  // Opened on the second line of a record that spans lines.
  EXPECT_THAT(ReadError(header + "\"x\ny\",car,1,2,\"3\n"),
              HasSubstr(":3: field 'theta': the double quote opening"));
  EXPECT_THAT(ReadError("\"sample_id,class,azimuth,elevation,theta\n"
                        "a,car,1,2,3\n"),
              HasSubstr(":1: field 'column 1': the double quote opening"));
  // Text after a closing quote.
  EXPECT_THAT(ReadError(header + "\"a\"b,car,1,2,3\n"),
              HasSubstr(":2: malformed quoted field: text after the closing "
                        "quote"));
}

TEST_F(PoseCsvTest, ExtraColumnsAreIgnoredAndListed) {
  PoseCsvInfo info;
  // A pandas index column (empty name), a score, a re-read pandas index.
  std::vector<PosePrediction> p = Read(
      ",sample_id,class,azimuth,elevation,theta,score,Unnamed: 0\n"
      "0,a1,car,30,10,-5,0.9,7\n"
      "1,a2,bus,40,20,0,0.1,8\n",
      {}, &info);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0].sample_id, "a1");
  EXPECT_EQ(p[1].class_id, 4);
  EXPECT_LT(MaxDifference(p[1].rotation, FromDegrees(40, 20, 0)), 1e-15);
  EXPECT_EQ(info.form, PoseCsvForm::kViewpoint);
  EXPECT_THAT(info.ignored_columns,
              ElementsAre("(unnamed column 1)", "score", "Unnamed: 0"));
  EXPECT_THAT(info.notes,
              ElementsAre(GoodPath() + ": ignoring columns (unnamed column "
                                       "1), score, Unnamed: 0"));
  // An unknown name twice is still only ignored.
  p = Read(
      "sample_id,class,azimuth,elevation,theta,score,score\n"
      "a,car,30,1,2,0,0\n",
      {}, &info);
  EXPECT_THAT(info.ignored_columns, ElementsAre("score", "score"));
  // Nothing ignored, no note.
  p = Read("sample_id,class,azimuth,elevation,theta\na,car,30,1,2\n", {},
           &info);
  EXPECT_TRUE(info.ignored_columns.empty());
  EXPECT_TRUE(info.notes.empty());
}

TEST_F(PoseCsvTest, AQuantityGivenTwiceIsAnError) {
  EXPECT_THAT(
      ReadError("sample_id,class,azimuth,azimuth_deg,elevation,theta\n"),
      HasSubstr(":1: field 'azimuth_deg': gives 'azimuth' again (column 3 is "
                "'azimuth')"));
  EXPECT_THAT(ReadError("sample_id,class,category,azimuth,elevation,theta\n"),
              HasSubstr(":1: field 'category': gives 'class' again"));
  EXPECT_THAT(ReadError("id,sample_id,class,azimuth,elevation,theta\n"),
              HasSubstr(":1: field 'sample_id': gives 'sample_id' again"));
  EXPECT_THAT(ReadError("sample_id,class,r11,r12,r13,r21,r22,r23,r31,r32,"
                        "r33,R11\n"),
              HasSubstr(":1: field 'R11': column appears twice"));
}

TEST_F(PoseCsvTest, AliasesNameTheClassTheIdAndTheUnit) {
  PoseCsvInfo info;
  // Small angles, but the column names say degrees: no unit question.
  std::vector<PosePrediction> p =
      Read("ID,Category,azimuth_deg,elevation_deg,theta_deg\nx,car,1,2,3\n", {},
           &info);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].sample_id, "x");
  EXPECT_EQ(p[0].class_id, 5);
  EXPECT_LT(MaxDifference(p[0].rotation, FromDegrees(1, 2, 3)), 1e-15);
  EXPECT_EQ(info.units, AngleUnits::kDegrees);
  p = Read(
      "sample_id,class_name,azimuth_rad,elevation_rad,theta_rad\n"
      "x,boat,1,0.5,-0.25\n",
      {}, &info);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].class_id, 2);
  EXPECT_LT(
      MaxDifference(p[0].rotation, so3::ViewpointToRotation(1.0, 0.5, -0.25)),
      1e-15);
  EXPECT_EQ(info.units, AngleUnits::kRadians);
  p = Read("sample_id,category_name,azimuth,elevation,theta\ny,sofa,90,0,0\n");
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].class_id, 9);
  p = Read("sample_id,cls,azimuth,elevation,theta\ny,train,90,0,0\n");
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].class_id, 10);
}

TEST_F(PoseCsvTest, IdColumnsBuildTheProjectsSampleIds) {
  PoseCsvOptions options;
  options.id_columns = {"voc_image_id", "object_index"};
  PoseCsvInfo info;
  const std::string pose_list_header =
      "class,voc_image_id,object_index,azimuth_deg,elevation_deg,theta_deg\n";
  const std::string pose_list = pose_list_header +
                                "aeroplane,2008_000021,1,15,359,3\n"
                                "car,2008_000021,2,266,3,3\n";
  std::vector<PosePrediction> p = Read(pose_list, options, &info);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0].sample_id, "2008_000021_1");
  EXPECT_EQ(p[1].sample_id, "2008_000021_2");
  EXPECT_LT(MaxDifference(p[0].rotation, FromDegrees(15, -1, 3)), 1e-12);
  EXPECT_TRUE(info.ignored_columns.empty());
  // A sample_id column beside them is ignored, and listed.
  p = Read(
      "sample_id,class,VOC_Image_ID,object_index,azimuth,elevation,theta\n"
      "zzz,car,2008_000021,1,30,1,2\n",
      options, &info);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].sample_id, "2008_000021_1");
  EXPECT_THAT(info.ignored_columns, ElementsAre("sample_id"));
  // A file with none of them (the project's ground truth) keeps its ids.
  p = Read(
      "sample_id,class,azimuth,elevation,theta\n2008_000021_1,car,30,1,2\n",
      options);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].sample_id, "2008_000021_1");
  // Without --id_columns the error says how to build the id.
  EXPECT_THAT(ReadError(pose_list),
              HasSubstr(":1: field 'sample_id': missing column in the header "
                        "(or 'id'); build the id from voc_image_id and "
                        "object_index with "
                        "--id_columns=voc_image_id,object_index"));
  const std::string no_id = ReadError("class,azimuth,elevation,theta\n");
  EXPECT_THAT(no_id, HasSubstr(":1: field 'sample_id': missing column"));
  EXPECT_THAT(no_id, HasSubstr("--id_columns=a,b"));
  EXPECT_THAT(ReadError("class,azimuth,elevation,theta\n", options),
              HasSubstr("none of --id_columns=voc_image_id,object_index"));
  // One of them missing, an empty part, a repeated joined id.
  EXPECT_THAT(
      ReadError("class,voc_image_id,azimuth_deg,elevation_deg,theta_deg\n",
                options),
      HasSubstr(":1: field 'object_index': missing column in the header "
                "(--id_columns=voc_image_id,object_index names it)"));
  EXPECT_THAT(ReadError(pose_list_header + "car,2008_000021,,1,2,3\n", options),
              HasSubstr(":2: field 'object_index': empty value (part of the "
                        "sample id)"));
  EXPECT_THAT(
      ReadError(pose_list_header +
                    "car,2008_000021,1,1,2,3\nbus,2008_000021,1,1,2,3\n",
                options),
      HasSubstr(":3: field 'voc_image_id+object_index': duplicate "
                "sample '2008_000021_1' (first on line 2)"));
}

std::string SharedPoseList() {
  return test_fixtures::SharedPascal3dFile("voc12val_easy_poses.csv");
}

// The shared PASCAL3D+ pose list, as it comes.
TEST_F(PoseCsvTest, SharedPoseListReadsInItsOwnLayout) {
  const std::string path = SharedPoseList();
  if (!std::filesystem::exists(path)) {
    GTEST_SKIP() << "real PASCAL3D+ test poses not found at " << path
                 << " (set POSEREG_SHARED_DIR)";
  }
  PoseCsvOptions options;
  options.id_columns = {"voc_image_id", "object_index"};
  std::vector<PoseGroundTruth> poses;
  PoseCsvInfo info;
  std::string error;
  ASSERT_TRUE(ReadGroundTruthCsv(path, options, &poses, &error, &info))
      << error;
  ASSERT_EQ(poses.size(), 2108u);
  EXPECT_EQ(info.form, PoseCsvForm::kViewpoint);
  EXPECT_EQ(info.units, AngleUnits::kDegrees);
  EXPECT_TRUE(info.ignored_columns.empty());
  // Its first row: aeroplane,2008_000021,1,15,359,3.
  EXPECT_EQ(poses[0].sample_id, "2008_000021_1");
  EXPECT_EQ(poses[0].class_id, 0);
  EXPECT_LT(MaxDifference(poses[0].rotation, FromDegrees(15, 359, 3)), 1e-15);
  // Without --id_columns the error points there.
  std::vector<PosePrediction> predictions;
  EXPECT_FALSE(ReadPredictionsCsv(path, {}, &predictions, &error));
  EXPECT_THAT(error, HasSubstr("--id_columns=voc_image_id,object_index"));
}

// With --id_columns its ids and rotations are those the project gives the
// V&K test objects (data::ListSamples on the shared records), so a pose list
// evaluates against the project's ground truth.
TEST_F(PoseCsvTest, SharedPoseListIdsAreTheProjectsSampleIds) {
  const std::string path = SharedPoseList();
  const std::string records =
      test_fixtures::SharedPascal3dFile("voc12val_records.mat");
  if (!std::filesystem::exists(path) || !std::filesystem::exists(records)) {
    GTEST_SKIP() << "real PASCAL3D+ data not found at " << path << " and "
                 << records << " (set POSEREG_SHARED_DIR)";
  }
  PoseCsvOptions options;
  options.id_columns = {"voc_image_id", "object_index"};
  std::vector<PoseGroundTruth> poses;
  std::string error;
  ASSERT_TRUE(ReadGroundTruthCsv(path, options, &poses, &error)) << error;
  data::Dataset dataset;
  ASSERT_TRUE(data::LoadDataset(test_fixtures::SharedPascal3dDir(), {},
                                &dataset, &error))
      << error;
  const std::vector<data::ObjectSample> samples =
      data::ListSamples(dataset, data::VkTestFilter());
  ASSERT_EQ(samples.size(), poses.size());
  std::map<std::string, const data::ObjectSample*> by_id;
  for (const data::ObjectSample& s : samples) by_id[s.sample_id] = &s;
  for (const PoseGroundTruth& pose : poses) {
    auto it = by_id.find(pose.sample_id);
    ASSERT_NE(it, by_id.end()) << pose.sample_id;
    EXPECT_EQ(it->second->class_id, pose.class_id) << pose.sample_id;
    EXPECT_LT(GeodesicErrorDegrees(it->second->rotation, pose.rotation), 1e-9)
        << pose.sample_id;
  }
}

TEST_F(PoseCsvTest, FourDecimalPrintsOfRandomRotationsPass) {
  const std::vector<so3::Mat3<double>> exact = RandomRotations(3000, 19);
  std::string csv = kMatrixHeader;
  double max_orthogonality = 0, max_det = 0;
  int beyond_old_tolerance = 0;
  for (size_t i = 0; i < exact.size(); ++i) {
    const std::string row =
        MatrixRow("s" + std::to_string(i), exact[i], "%.4f");
    csv += row;
    // The matrix as printed, to check the header's bounds.
    so3::Mat3<double> printed;
    for (int k = 0; k < 9; ++k) {
      printed(k / 3, k % 3) = std::round(exact[i](k / 3, k % 3) * 1e4) / 1e4;
    }
    const double orthogonality = Orthogonality(printed);
    const double det = std::abs(printed.determinant() - 1);
    max_orthogonality = std::max(max_orthogonality, orthogonality);
    max_det = std::max(max_det, det);
    if (orthogonality > 1e-4 || det > 1e-4) ++beyond_old_tolerance;
  }
  const double delta = 0.5e-4, f = std::sqrt(3.0) * delta;
  EXPECT_LE(max_orthogonality, 2 * std::sqrt(3.0) * delta + 3 * delta * delta);
  EXPECT_LE(max_det, 3 * f + 6 * f * f + 6 * f * f * f);
  // Prints the former tolerance (1e-4) refused, as MATLAB's det 0.999891.
  EXPECT_GT(beyond_old_tolerance, 10);
  const std::vector<PosePrediction> p = Read(csv);
  ASSERT_EQ(p.size(), exact.size());
  double max_error = 0;
  for (size_t i = 0; i < exact.size(); ++i) {
    EXPECT_TRUE(so3::IsRotation(p[i].rotation, 1e-12));
    max_error =
        std::max(max_error, GeodesicErrorDegrees(exact[i], p[i].rotation));
  }
  // Projection moves a print by about |E|_F / sqrt(2) <= 3 delta / sqrt(2).
  EXPECT_LT(max_error, so3::RadToDeg(3 * delta / std::sqrt(2.0)));
}

TEST_F(PoseCsvTest, WorstCaseFourDecimalRoundingPasses) {
  // Every entry moved by the most 4-decimal rounding can move it (delta),
  // away from zero or towards it: det R changes by about
  // +-delta sum |R_ij|, which is largest (5 delta, 2.5e-4) for this
  // half-turn, so a tolerance of 2e-4 would refuse its worst print.
  so3::Mat3<double> half_turn;
  half_turn << -1, 2, 2, 2, -1, 2, 2, 2, -1;
  half_turn /= 3;
  std::vector<so3::Mat3<double>> rotations = RandomRotations(500, 7);
  rotations.push_back(half_turn);
  const double delta = 0.5e-4;
  std::string csv = kMatrixHeader;
  int n = 0;
  double max_det = 0;
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> coin(0, 1);
  for (const so3::Mat3<double>& r : rotations) {
    for (int pattern = 0; pattern < 3; ++pattern) {
      so3::Mat3<double> m = r;
      for (int k = 0; k < 9; ++k) {
        const double away = r(k / 3, k % 3) >= 0 ? delta : -delta;
        const double sign = pattern == 0   ? 1.0
                            : pattern == 1 ? -1.0
                            : coin(rng)    ? 1.0
                                           : -1.0;
        m(k / 3, k % 3) += sign * away;
      }
      max_det = std::max(max_det, std::abs(m.determinant() - 1));
      csv += MatrixRow("w" + std::to_string(n++), m, "%.17g");
    }
  }
  EXPECT_GT(max_det, 2.4e-4);
  EXPECT_LT(max_det, kRotationTolerance);
  const std::vector<PosePrediction> p = Read(csv);
  EXPECT_EQ(p.size(), rotations.size() * 3);
}

TEST_F(PoseCsvTest, MatricesFurtherOffThanRoundingFail) {
  const std::vector<so3::Mat3<double>> rotations = RandomRotations(50, 11);
  for (size_t i = 0; i < rotations.size(); ++i) {
    // 2e-4 too large a scale: |M^T M - I|_ii = 4e-4.
    const std::string scaled = ReadError(
        kMatrixHeader + MatrixRow("a", 1.0002 * rotations[i], "%.6f"));
    EXPECT_THAT(scaled, HasSubstr(":2: field 'r11..r33': not a rotation "
                                  "matrix"));
    // One entry 1e-3 off after a 4-decimal print.
    so3::Mat3<double> m = rotations[i];
    m(i % 3, (i / 3) % 3) += 1e-3;
    EXPECT_THAT(ReadError(kMatrixHeader + MatrixRow("a", m, "%.4f")),
                HasSubstr("not a rotation matrix"));
  }
}

TEST_F(PoseCsvTest, AnglesThatLookLikeRadiansNeedUnits) {
  const std::string radians =
      "sample_id,class,azimuth,elevation,theta\n"
      "a,car,1.2,0.3,-0.1\n"
      "b,bus,6.2,-1.5,3.1\n";
  const std::string error = ReadError(radians);
  EXPECT_THAT(error, HasSubstr(":1: field 'azimuth,elevation,theta': every "
                               "angle of the file's 2 rows lies in [-2 pi, 2 "
                               "pi]"));
  EXPECT_THAT(error, HasSubstr("--units=radians if they are radians"));
  PoseCsvOptions options;
  options.units = AngleUnits::kRadians;
  PoseCsvInfo info;
  std::vector<PosePrediction> p = Read(radians, options, &info);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_LT(
      MaxDifference(p[1].rotation, so3::ViewpointToRotation(6.2, -1.5, 3.1)),
      1e-15);
  EXPECT_EQ(info.units, AngleUnits::kRadians);
  // A one-row file of small angles in degrees: the user says so.
  const std::string one_row =
      "sample_id,class,azimuth,elevation,theta\na,car,3,2,-1\n";
  EXPECT_THAT(ReadError(one_row),
              HasSubstr("or --units=degrees if they are degrees"));
  options.units = AngleUnits::kDegrees;
  p = Read(one_row, options, &info);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_LT(MaxDifference(p[0].rotation, FromDegrees(3, 2, -1)), 1e-15);
  EXPECT_EQ(info.units, AngleUnits::kDegrees);
  // One angle beyond 2 pi: degrees are assumed, as before.
  p = Read("sample_id,class,azimuth,elevation,theta\na,car,7,2,-1\n", {},
           &info);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_LT(MaxDifference(p[0].rotation, FromDegrees(7, 2, -1)), 1e-15);
  EXPECT_EQ(info.units, AngleUnits::kDegrees);
  // Units are about angles: a matrix file reads with either.
  options.units = AngleUnits::kRadians;
  p = Read(std::string(kMatrixHeader) + "a,car,1,0,0,0,1,0,0,0,1\n", options,
           &info);
  EXPECT_EQ(p.size(), 1u);
  EXPECT_EQ(info.form, PoseCsvForm::kRotationMatrix);
}

TEST_F(PoseCsvTest, UnitsFromColumnNamesMustAgree) {
  PoseCsvOptions radians;
  radians.units = AngleUnits::kRadians;
  EXPECT_THAT(
      ReadError("sample_id,class,azimuth_deg,elevation_deg,theta_deg\n"
                "a,car,1,2,3\n",
                radians),
      HasSubstr(":1: field 'azimuth_deg': --units=radians was given but the "
                "column name says degrees"));
  EXPECT_THAT(ReadError("sample_id,class,azimuth_deg,elevation_rad,theta\n"
                        "a,car,1,2,3\n"),
              HasSubstr(":1: field 'elevation_rad': the column name says "
                        "radians but 'azimuth_deg' says degrees"));
  // One stated unit covers the file's other angle columns, and --units may
  // say the same.
  PoseCsvInfo info;
  const std::vector<PosePrediction> p =
      Read("sample_id,class,azimuth,elevation_rad,theta\na,car,1,0.5,0.25\n",
           radians, &info);
  ASSERT_EQ(p.size(), 1u);
  EXPECT_LT(
      MaxDifference(p[0].rotation, so3::ViewpointToRotation(1.0, 0.5, 0.25)),
      1e-15);
  EXPECT_EQ(info.units, AngleUnits::kRadians);
}

}  // namespace
}  // namespace posereg::eval
