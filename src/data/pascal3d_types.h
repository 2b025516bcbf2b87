// In-memory form of PASCAL3D+ 1.1 annotations (see
// ../shared/docs/pascal3d_conventions.md). The reader (pascal3d_reader.h)
// fills these from the .mat files; the writer (pascal3d_writer.h) writes
// them back in exactly the same layout, so rendered datasets and real ones
// go through the same code.
#ifndef POSEREG_SRC_DATA_PASCAL3D_TYPES_H_
#define POSEREG_SRC_DATA_PASCAL3D_TYPES_H_

#include <Eigen/Core>
#include <array>
#include <optional>
#include <string>
#include <vector>

namespace posereg::data {

// The 12 PASCAL3D+ categories, in the order class ids use everywhere.
inline const std::array<const char*, 12>& Pascal3dClasses() {
  static const std::array<const char*, 12> kClasses = {
      "aeroplane", "bicycle",     "boat",      "bottle", "bus",   "car",
      "chair",     "diningtable", "motorbike", "sofa",   "train", "tvmonitor"};
  return kClasses;
}

// Index of a class name in Pascal3dClasses(), or -1.
int Pascal3dClassId(const std::string& name);

// objects(k).viewpoint. Angles in degrees as in the files.
struct Viewpoint {
  double azimuth = 0;    // [0, 360)
  double elevation = 0;  // [-90, 90]
  double theta = 0;      // [-180, 180]
  double distance = 0;   // 0: only the coarse view was annotated
  double focal = 1;
  double viewport = 3000;
  double px = 0;  // principal point, pixels
  double py = 0;
  double azimuth_coarse = 0;
  double elevation_coarse = 0;
  bool has_fine = false;    // azimuth/elevation/theta/distance fields present
  bool has_coarse = false;  // azimuth_coarse/elevation_coarse present
};

struct Object {
  std::string class_name;
  // [x1 y1 x2 y2], one-based inclusive pixels (may be non-integer).
  std::array<double, 4> bbox = {0, 0, 0, 0};
  bool truncated = false;
  bool occluded = false;
  bool difficult = false;
  int cad_index = 0;  // one-based into CAD/<cls>.mat; 0 when absent
  std::optional<Viewpoint> viewpoint;  // empty for objects of other classes
};

struct Record {
  std::string filename;  // image file name, e.g. "2008_000003.jpg"
  int width = 0;         // record.imgsize = [width height depth]
  int height = 0;
  int depth = 3;
  std::vector<Object> objects;
  // Not stored in the .mat: where the record came from.
  std::string annotation_path;
  std::string image_id;  // file stem, e.g. "2008_000003"
  std::string source;    // "pascal" or "imagenet"
};

// One CAD model: CAD/<cls>.mat(k) or CAD/<cls>/NN.off.
struct CadModel {
  Eigen::Matrix3Xd vertices;  // 3 x N, object frame, z up
  Eigen::Matrix3Xi faces;     // 3 x F, zero-based vertex indices
};

}  // namespace posereg::data

#endif  // POSEREG_SRC_DATA_PASCAL3D_TYPES_H_
