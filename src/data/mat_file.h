// Reading MATLAB MAT files with matio, safely: a file that is not a MAT
// file, is truncated or corrupt, or lacks the variable is an error with one
// line naming the file (never a crash or a partially filled variable), and
// values are read by value whatever their stored class. The PASCAL3D+
// annotation and CAD readers (pascal3d_reader.h, cad_reader.h) are built on
// these.
#ifndef POSEREG_SRC_DATA_MAT_FILE_H_
#define POSEREG_SRC_DATA_MAT_FILE_H_

#include <matio.h>

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace posereg::data::mat {

struct VarFreer {
  void operator()(matvar_t* var) const { Mat_VarFree(var); }
};
using VarPtr = std::unique_ptr<matvar_t, VarFreer>;

// Opens `path` and reads `variable` completely. A MAT v5 file's element
// chain is checked first (every element fits, every compressed element
// inflates with a valid checksum), because matio can loop forever on a
// corrupt stream; matio's own error messages during the read fail it.
bool ReadMatVariable(const std::string& path, const std::string& variable,
                     VarPtr* var, std::string* error);

// Number of elements (0 for null, or on overflow).
size_t Numel(const matvar_t* var);

// MATLAB's name of the class ("double", "struct", "logical", ...).
const char* ClassName(const matvar_t* var);

// All values of a numeric, logical or char (digits) array, column-major.
// Empty arrays give an empty vector. `why` says what is wrong otherwise.
bool ReadNumbers(const matvar_t* var, std::vector<double>* out,
                 std::string* why);

// A char array (or a 1 x 1 cell holding one) as UTF-8.
bool ReadText(const matvar_t* var, std::string* out, std::string* why);

// Field `name` of element `index` of a struct array; null when absent.
matvar_t* Field(matvar_t* s, const char* name, size_t index);

// Context for error messages: "<file>: <prefix>.<field>".
struct Where {
  std::string file;
  std::string prefix;  // e.g. "record.objects(3)"
  std::string Of(const std::string& field) const {
    return file + ": " + prefix + "." + field;
  }
};

// A numeric N x expected_cols matrix (column-major in *values, N in *rows;
// an empty array is 0 rows) with finite values.
bool ParseMatrix(matvar_t* var, const Where& where, const char* name,
                 size_t expected_cols, std::vector<double>* values,
                 size_t* rows, std::string* error);

}  // namespace posereg::data::mat

#endif  // POSEREG_SRC_DATA_MAT_FILE_H_
