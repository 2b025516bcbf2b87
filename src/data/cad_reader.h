// Readers of PASCAL3D+ CAD models: CAD/<cls>.mat (MAT, through
// mat_file.h) and CAD/<cls>/NN.off (text).
#ifndef POSEREG_SRC_DATA_CAD_READER_H_
#define POSEREG_SRC_DATA_CAD_READER_H_

#include <string>
#include <vector>

#include "src/data/pascal3d_types.h"

namespace posereg::data {

// CAD/<cls>.mat: the struct array named `class_name` with fields vertices
// (N x 3) and faces (F x 3, one-based). Faces are checked to index existing
// vertices and converted to zero-based.
bool ReadCadMat(const std::string& path, const std::string& class_name,
                std::vector<CadModel>* models, std::string* error);

// CAD/<cls>/NN.off (zero-based indices in the file). Accepts comments (#),
// the header glued to the counts ("OFF12 20 0"), and polygons with more than
// three vertices (fan-triangulated).
bool ReadCadOff(const std::string& path, CadModel* model, std::string* error);

}  // namespace posereg::data

#endif  // POSEREG_SRC_DATA_CAD_READER_H_
