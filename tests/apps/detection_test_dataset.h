// Annotation-only PASCAL3D+ datasets for the detection CLI tests
// (eval_cli_test.cc, detection_reference_cli_test.cc): records written with
// the project's writer (src/data/pascal3d_writer.h), so that `posereg eval
// --detections --dataset=DIR` reads them as it reads the real release.
#ifndef POSEREG_TESTS_APPS_DETECTION_TEST_DATASET_H_
#define POSEREG_TESTS_APPS_DETECTION_TEST_DATASET_H_

#include <gtest/gtest.h>

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include "src/data/pascal3d_types.h"
#include "src/data/pascal3d_writer.h"

namespace posereg::test_util {

// An object of `cls` with box [x1 y1 x2 y2] and the fine viewpoint (a, e,
// t) in degrees, or none when `has_viewpoint` is false.
inline data::Object DetectionObject(const std::string& cls,
                                    const std::array<double, 4>& box,
                                    double azimuth, double elevation = 0,
                                    double theta = 0, bool difficult = false,
                                    bool has_viewpoint = true) {
  data::Object o;
  o.class_name = cls;
  o.bbox = box;
  o.difficult = difficult;
  if (has_viewpoint) {
    data::Viewpoint v;
    v.azimuth = azimuth;
    v.elevation = elevation;
    v.theta = theta;
    v.distance = 5;
    v.has_fine = true;
    o.viewpoint = v;
  }
  return o;
}

// Annotations/<cls>_pascal/<id>.mat: image <id>.jpg of width x height with
// `objects` (those of other classes are listed as a VOC record lists them;
// only the directory's class counts).
inline void WriteDetectionRecord(const std::string& root,
                                 const std::string& cls, const std::string& id,
                                 const std::vector<data::Object>& objects,
                                 int width = 400, int height = 300) {
  const data::Pascal3dLayout layout{root};
  std::filesystem::create_directories(layout.AnnotationDir(cls, "pascal"));
  data::Record record;
  record.filename = id + ".jpg";
  record.width = width;
  record.height = height;
  record.objects = objects;
  std::string error;
  EXPECT_TRUE(data::WriteRecordMat(layout.AnnotationPath(cls, "pascal", id),
                                   record, &error))
      << error;
}

// Image_sets/pascal_<set>.txt.
inline void WriteDetectionSplit(const std::string& root, const std::string& set,
                                const std::vector<std::string>& ids) {
  const data::Pascal3dLayout layout{root};
  std::filesystem::create_directories(root + "/Image_sets");
  std::string error;
  EXPECT_TRUE(
      data::WriteImageSet(layout.ImageSetPath("pascal_" + set), ids, &error))
      << error;
}

}  // namespace posereg::test_util

#endif  // POSEREG_TESTS_APPS_DETECTION_TEST_DATASET_H_
