// The hand-made dataset of the `posereg stats` tests (the library in
// tests/data/viewpoint_stats_test.cc, the command in
// tests/apps/stats_cli_test.cc): few enough poses that Cost1 and Cost2 are
// computed by hand in the comment below.
#ifndef POSEREG_TESTS_DATA_STATS_TEST_DATASET_H_
#define POSEREG_TESTS_DATA_STATS_TEST_DATASET_H_

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "src/data/pascal3d_types.h"
#include "src/data/pascal3d_writer.h"
#include "tests/data/mat_test_util.h"

namespace posereg::data::testing {

inline Object CarAt(const std::string& cls, double azimuth,
                    double elevation = 0) {
  Object o;
  o.class_name = cls;
  o.bbox = {1, 1, 50, 50};
  Viewpoint v;
  v.azimuth = azimuth;
  v.elevation = elevation;
  v.distance = 5;
  v.has_fine = true;
  o.viewpoint = v;
  return o;
}

// car: train azimuths {0, 90}, test {10, 50, 200, 91} (elevation 0, theta
//      0, so distances are azimuth differences): nearest 10, 40, 110, 1 deg.
// bus: train elevation 0, test elevation 20: nearest 20 deg.
inline void WriteStatsDataset(const std::string& root) {
  Pascal3dLayout layout{root};
  std::string error;
  auto write = [&](const std::string& cls, const std::string& id,
                   const Object& object) {
    std::filesystem::create_directories(layout.AnnotationDir(cls, "pascal"));
    Record record;
    record.filename = id + ".jpg";
    record.width = 64;
    record.height = 64;
    record.objects = {object};
    EXPECT_TRUE(WriteRecordMat(layout.AnnotationPath(cls, "pascal", id), record,
                               &error))
        << error;
  };
  write("car", "t1", CarAt("car", 0));
  write("car", "t2", CarAt("car", 90));
  write("car", "v1", CarAt("car", 10));
  write("car", "v2", CarAt("car", 50));
  write("car", "v3", CarAt("car", 200));
  write("car", "v4", CarAt("car", 91));
  Object occluded = CarAt("car", 12);
  occluded.occluded = true;  // V&K drops it from the test set
  write("car", "v5", occluded);
  write("bus", "t3", CarAt("bus", 30, 0));
  write("bus", "v6", CarAt("bus", 30, 20));
  WriteText(root + "/Image_sets/pascal_train.txt", "t1\nt2\nt3\n");
  WriteText(root + "/Image_sets/pascal_val.txt", "v1\nv2\nv3\nv4\nv5\nv6\n");
}

}  // namespace posereg::data::testing

#endif  // POSEREG_TESTS_DATA_STATS_TEST_DATASET_H_
