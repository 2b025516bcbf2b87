#include "src/eval/pose_csv.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::eval {
namespace {

using testing::HasSubstr;

class PoseCsvTest : public testing::Test {
 protected:
  void SetUp() override { dir_ = temp_dir_.path(); }

  std::string Write(const std::string& name, const std::string& contents) {
    const std::string path = (dir_ / name).string();
    std::ofstream(path) << contents;
    return path;
  }

  // Reads predictions expecting failure; returns the error.
  std::string ReadError(const std::string& contents) {
    const std::string path = Write("bad.csv", contents);
    std::vector<PosePrediction> predictions;
    std::string error;
    EXPECT_FALSE(ReadPredictionsCsv(path, &predictions, &error));
    EXPECT_TRUE(predictions.empty());
    EXPECT_THAT(error, HasSubstr(path));
    return error;
  }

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
  PoseCsvForm form;
  ASSERT_TRUE(ReadPredictionsCsv(path, &predictions, &error, &form)) << error;
  EXPECT_EQ(form, PoseCsvForm::kViewpointDegrees);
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
  PoseCsvForm form;
  ASSERT_TRUE(ReadGroundTruthCsv(path, &gt, &error, &form)) << error;
  EXPECT_EQ(form, PoseCsvForm::kRotationMatrix);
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
  ASSERT_TRUE(ReadPredictionsCsv(path, &p, &error)) << error;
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
  EXPECT_THAT(ReadError("sample_id,class,azimuth,elevation,theta,score\n"),
              HasSubstr(":1: field 'score': unknown column"));
  EXPECT_THAT(ReadError("sample_id,class,azimuth,elevation,theta,r11\n"),
              HasSubstr("both viewpoint"));
  EXPECT_THAT(ReadError("sample_id,class,foo\n"),
              HasSubstr("needs columns azimuth,elevation,theta"));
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
  EXPECT_FALSE(ReadPredictionsCsv((dir_ / "nope.csv").string(), &p, &error));
  EXPECT_THAT(error, HasSubstr("nope.csv: cannot open the file"));
}

}  // namespace
}  // namespace posereg::eval
