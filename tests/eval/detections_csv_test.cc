// Detection files (src/eval/detections_csv.h): both kinds read by column
// name with RFC 4180 quoting, every error kind as one line naming file,
// line and field, and the posed file written and read back exactly.
#include "src/eval/detections_csv.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <vector>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::eval {
namespace {

using ::testing::HasSubstr;

class DetectionsCsvTest : public ::testing::Test {
 protected:
  std::string Write(const std::string& text) {
    const std::string path = dir_.path() + "/d" + std::to_string(n_++) + ".csv";
    std::ofstream(path, std::ios::binary) << text;
    return path;
  }

  // The error of reading `text`, which must fail.
  std::string ErrorOf(const std::string& text,
                      DetectionCsvKind kind = DetectionCsvKind::kBoxes) {
    const std::string path = Write(text);
    std::vector<DetectionRow> rows;
    std::string error;
    EXPECT_FALSE(ReadDetectionsCsv(path, kind, &rows, &error)) << text;
    EXPECT_TRUE(rows.empty());
    EXPECT_EQ(error.rfind(path, 0), 0u) << error;
    EXPECT_EQ(error.find('\n'), std::string::npos) << error;
    return error.substr(path.size());
  }

  test_util::ScopedTempDir dir_{"detections_csv"};
  int n_ = 0;
};

TEST(ImageIdOfTest, FileNameWithoutDirectoryAndExtension) {
  EXPECT_EQ(ImageIdOf("Images/car_pascal/2008_000021.jpg"), "2008_000021");
  EXPECT_EQ(ImageIdOf("2008_000021.jpg"), "2008_000021");
  EXPECT_EQ(ImageIdOf("2008_000021"), "2008_000021");
  EXPECT_EQ(ImageIdOf("/abs/dir.d/n02814533_10012.JPEG"), "n02814533_10012");
  EXPECT_EQ(ImageIdOf(".hidden"), ".hidden");
}

TEST_F(DetectionsCsvTest, BoxesByColumnNameInAnyOrderWithQuotes) {
  const std::string path = Write(
      "\xEF\xBB\xBF Score ,IMAGE,class,x1,y1,x2,y2,detector\r\n"
      "0.9,\"Images/car_pascal/a,b.jpg\",car,1,2,30.5,40,frcnn\r\n"
      "\n"
      "0.25,\"two\nlines.png\",chair, 5 ,6,5,6,\"say \"\"hi\"\"\"\n");
  std::vector<DetectionRow> rows;
  std::string error;
  DetectionCsvInfo info;
  ASSERT_TRUE(
      ReadDetectionsCsv(path, DetectionCsvKind::kBoxes, &rows, &error, &info))
      << error;
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].image, "Images/car_pascal/a,b.jpg");
  EXPECT_EQ(rows[0].detection.image_id, "a,b");
  EXPECT_EQ(rows[0].detection.class_id, 5);
  EXPECT_DOUBLE_EQ(rows[0].detection.score, 0.9);
  EXPECT_DOUBLE_EQ(rows[0].detection.box.x1, 1);
  EXPECT_DOUBLE_EQ(rows[0].detection.box.y1, 2);
  EXPECT_DOUBLE_EQ(rows[0].detection.box.x2, 30.5);
  EXPECT_DOUBLE_EQ(rows[0].detection.box.y2, 40);
  EXPECT_EQ(rows[0].source.line, 2);
  // A record spanning two lines is reported at its first; blank lines
  // count as lines.
  EXPECT_EQ(rows[1].image, "two\nlines.png");
  EXPECT_EQ(rows[1].source.line, 4);
  EXPECT_EQ(rows[1].detection.class_id, 6);
  EXPECT_DOUBLE_EQ(rows[1].detection.box.x1, 5);  // blanks trimmed
  EXPECT_EQ(info.ignored_columns, std::vector<std::string>{"detector"});
}

TEST_F(DetectionsCsvTest, PosedNeedsTheAnglesAndIgnoresTheMatrix) {
  const std::string path = Write(
      "image,class,score,x1,y1,x2,y2,theta,elevation,azimuth,r11,extra\n"
      "a.jpg,bus,1,1,1,2,2,-3.5,10,350,0.5,x\n");
  std::vector<DetectionRow> rows;
  std::string error;
  DetectionCsvInfo info;
  ASSERT_TRUE(
      ReadDetectionsCsv(path, DetectionCsvKind::kPosed, &rows, &error, &info))
      << error;
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_DOUBLE_EQ(rows[0].detection.azimuth_deg, 350);
  EXPECT_DOUBLE_EQ(rows[0].detection.elevation_deg, 10);
  EXPECT_DOUBLE_EQ(rows[0].detection.theta_deg, -3.5);
  EXPECT_EQ(info.ignored_columns, std::vector<std::string>{"extra"});
  // A boxes file needs no angles; a posed file does.
  EXPECT_THAT(ErrorOf("image,class,score,x1,y1,x2,y2\na,car,1,1,1,2,2\n",
                      DetectionCsvKind::kPosed),
              HasSubstr(":1: field 'azimuth': missing column"));
}

TEST_F(DetectionsCsvTest, EveryErrorIsOneLineNamingLineAndField) {
  const std::string header = "image,class,score,x1,y1,x2,y2\n";
  EXPECT_THAT(ErrorOf(""), HasSubstr(": empty file: expected a header line"));
  EXPECT_THAT(ErrorOf("image,class,score,x1,y1,x2\n"),
              HasSubstr(":1: field 'y2': missing column"));
  EXPECT_THAT(
      ErrorOf("image,class,score,x1,y1,x2,y2,X1\n"),
      HasSubstr(":1: field 'X1': column given twice (columns 4 and 8)"));
  EXPECT_THAT(ErrorOf(header + "a,car,1,1,1,2\n"),
              HasSubstr(":2: expected 7 comma-separated fields as in the "
                        "header, found 6"));
  EXPECT_THAT(ErrorOf(header + ",car,1,1,1,2,2\n"),
              HasSubstr(":2: field 'image': empty image name"));
  EXPECT_THAT(ErrorOf(header + "a,truck,1,1,1,2,2\n"),
              HasSubstr(":2: field 'class': unknown class 'truck' "
                        "(PASCAL3D+ classes: aeroplane,"));
  EXPECT_THAT(ErrorOf(header + "a,car,high,1,1,2,2\n"),
              HasSubstr(":2: field 'score': 'high' is not a number"));
  EXPECT_THAT(ErrorOf(header + "a,car,1,1,1,2,\n"),
              HasSubstr(":2: field 'y2': empty value"));
  EXPECT_THAT(ErrorOf(header + "a,car,nan,1,1,2,2\n"),
              HasSubstr(":2: field 'score': value 'nan' is not finite"));
  EXPECT_THAT(ErrorOf(header + "a,car,1,1,1,2,2\nb,car,1,5,1,4,2\n"),
              HasSubstr(":3: field 'x2': box 5,1,4,2 has x2 < x1"));
  EXPECT_THAT(ErrorOf(header + "a,car,1,1,3,2,2\n"),
              HasSubstr(":2: field 'y2': box 1,3,2,2 has y2 < y1"));
  EXPECT_THAT(ErrorOf(header + "a,car,1,1,1,2,2\n\"b,car,1,1,1,2,2\n"),
              HasSubstr(":3: a double quote opened on this line is never "
                        "closed"));
  EXPECT_THAT(ErrorOf(header + "\"a\"x,car,1,1,1,2,2\n"),
              HasSubstr(":2: malformed quoted field"));
  EXPECT_THAT(ErrorOf(header, DetectionCsvKind::kPosed),
              HasSubstr(":1: field 'azimuth': missing column"));
  std::vector<DetectionRow> rows;
  std::string error;
  EXPECT_FALSE(ReadDetectionsCsv(dir_.path() + "/none.csv",
                                 DetectionCsvKind::kBoxes, &rows, &error));
  EXPECT_THAT(error, HasSubstr("none.csv: cannot open the file"));
}

TEST_F(DetectionsCsvTest, PosedFileReadsBackExactly) {
  std::vector<DetectionRow> rows(3);
  std::vector<so3::Mat3<double>> rotations;
  const double scores[] = {0.95, 1.0 / 3, 0.95};  // a tie stays a tie
  for (int i = 0; i < 3; ++i) {
    Detection& d = rows[i].detection;
    rows[i].image = i == 1 ? "dir/with, comma.png" : "Images/x/img0.jpg";
    d.class_id = 2 * i + 1;
    d.score = scores[i];
    d.box = {1.0 / 7 + i, 2.5, 100.0 / 3, 64};
    const so3::Mat3<double> R = so3::ViewpointToRotation(
        so3::DegToRad(10.0 + 100 * i), so3::DegToRad(-20.0 + 7 * i),
        so3::DegToRad(3.25 * i));
    const so3::ViewAngles<double> v = so3::RotationToViewpoint(R);
    d.azimuth_deg = so3::RadToDeg(v.azimuth);
    d.elevation_deg = so3::RadToDeg(v.elevation);
    d.theta_deg = so3::RadToDeg(v.theta);
    rotations.push_back(R);
  }
  const std::string text = PosedDetectionsCsv(rows, rotations);
  EXPECT_EQ(text.substr(0, text.find('\n')),
            "image,class,score,x1,y1,x2,y2,azimuth,elevation,theta,r11,r12,"
            "r13,r21,r22,r23,r31,r32,r33");
  EXPECT_THAT(text, HasSubstr("Images/x/img0.jpg,bicycle,0.95,"));
  const std::string path = Write(text);
  std::vector<DetectionRow> back;
  std::string error;
  ASSERT_TRUE(ReadDetectionsCsv(path, DetectionCsvKind::kPosed, &back, &error))
      << error;
  ASSERT_EQ(back.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const Detection& a = rows[i].detection;
    const Detection& b = back[i].detection;
    EXPECT_EQ(back[i].image, rows[i].image);
    EXPECT_EQ(b.class_id, a.class_id);
    EXPECT_EQ(b.score, a.score);  // exactly
    EXPECT_EQ(b.box.x1, a.box.x1);
    EXPECT_EQ(b.box.y1, a.box.y1);
    EXPECT_EQ(b.box.x2, a.box.x2);
    EXPECT_EQ(b.box.y2, a.box.y2);
    EXPECT_NEAR(b.azimuth_deg, a.azimuth_deg, 5e-10);
    EXPECT_NEAR(b.elevation_deg, a.elevation_deg, 5e-10);
    EXPECT_NEAR(b.theta_deg, a.theta_deg, 5e-10);
  }
  EXPECT_EQ(back[0].detection.score, back[2].detection.score);
  // The boxes file of the same rows reads back as boxes.
  const std::string boxes = Write(DetectionBoxesCsv(rows));
  ASSERT_TRUE(ReadDetectionsCsv(boxes, DetectionCsvKind::kBoxes, &back, &error))
      << error;
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(back[1].detection.box.x1, rows[1].detection.box.x1);
  EXPECT_EQ(back[1].image, "dir/with, comma.png");
}

}  // namespace
}  // namespace posereg::eval
