#include "src/data/mat_file.h"

#include <zlib.h>

#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

namespace posereg::data::mat {
namespace {

// matio reports trouble (bad header, unexpected end of file, inflate errors)
// through its log function and then often returns a partially filled
// variable. The messages of the current thread's read are collected here and
// make the read fail.
thread_local std::string* t_matio_messages = nullptr;

void CaptureMatioLog(int log_level, char* message) {
  // Levels: 1 error, 2 critical, 4 warning, 8 message, 16 debug.
  if (t_matio_messages == nullptr || (log_level & 7) == 0) return;
  if (!t_matio_messages->empty()) *t_matio_messages += "; ";
  *t_matio_messages += message ? message : "?";
}

class MatioMessages {
 public:
  MatioMessages() : previous_(t_matio_messages) {
    Mat_LogInitFunc("posereg", CaptureMatioLog);
    t_matio_messages = &messages_;
  }
  ~MatioMessages() { t_matio_messages = previous_; }
  MatioMessages(const MatioMessages&) = delete;
  MatioMessages& operator=(const MatioMessages&) = delete;

  const std::string& text() const { return messages_; }

 private:
  std::string messages_;
  std::string* previous_;
};

struct MatCloser {
  void operator()(mat_t* mat) const { Mat_Close(mat); }
};
using MatPtr = std::unique_ptr<mat_t, MatCloser>;

bool FileReadable(const std::string& path, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    *error = path + ": cannot open (" + std::strerror(errno) + ")";
    return false;
  }
  return true;
}

uint32_t ReadU32(const unsigned char* p, bool swap) {
  uint32_t v;
  std::memcpy(&v, p, 4);
  if (swap) {
    v = (v >> 24) | ((v >> 8) & 0xFF00) | ((v << 8) & 0xFF0000) | (v << 24);
  }
  return v;
}

// Checks the top-level element chain of a MAT v5 file before matio sees it:
// every element must fit in the file, and every compressed element must
// inflate completely with a valid zlib checksum. matio 1.5.23 can loop
// forever on a corrupt compressed stream, and reads truncated files into
// partially filled variables. Files that are not v5 (v7.3 is HDF5) are left
// to matio.
bool ValidateMat5(const std::string& path, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)),
                    std::istreambuf_iterator<char>());
  if (bytes.size() < 128) return true;  // matio says "not a MAT file"
  const auto* data = reinterpret_cast<const unsigned char*>(bytes.data());
  const bool little = data[126] == 'I' && data[127] == 'M';
  const bool big = data[126] == 'M' && data[127] == 'I';
  if (!little && !big) return true;
  const uint16_t version =
      little ? static_cast<uint16_t>(data[124] | (data[125] << 8))
             : static_cast<uint16_t>((data[124] << 8) | data[125]);
  if (version != 0x0100) return true;
  const bool swap = big;  // this code runs on little-endian machines
  size_t pos = 128;
  std::vector<unsigned char> sink(1 << 16);
  while (pos < bytes.size()) {
    if (bytes.size() - pos < 8) {
      *error = path + ": truncated: " + std::to_string(bytes.size() - pos) +
               " stray bytes after the last variable";
      return false;
    }
    const uint32_t type = ReadU32(data + pos, swap);
    const uint64_t size = ReadU32(data + pos + 4, swap);
    if (size > bytes.size() - pos - 8) {
      *error = path + ": truncated: the element at byte " +
               std::to_string(pos) + " needs " + std::to_string(size) +
               " bytes, the file has " + std::to_string(bytes.size() - pos - 8);
      return false;
    }
    if (type == MAT_T_COMPRESSED) {
      z_stream z{};
      if (inflateInit(&z) != Z_OK) {
        *error = path + ": cannot initialise zlib";
        return false;
      }
      z.next_in = const_cast<unsigned char*>(data + pos + 8);
      z.avail_in = static_cast<uInt>(size);
      int status = Z_OK;
      while (status == Z_OK) {
        z.next_out = sink.data();
        z.avail_out = static_cast<uInt>(sink.size());
        status = inflate(&z, Z_NO_FLUSH);
        if (status == Z_BUF_ERROR && z.avail_in == 0) break;
      }
      const std::string message = z.msg ? z.msg : "incomplete stream";
      inflateEnd(&z);
      if (status != Z_STREAM_END) {
        *error = path + ": corrupt or truncated compressed variable at byte " +
                 std::to_string(pos) + " (zlib: " + message + ")";
        return false;
      }
    } else if (type != MAT_T_MATRIX) {
      *error = path + ": corrupt: unexpected element type " +
               std::to_string(type) + " at byte " + std::to_string(pos);
      return false;
    }
    pos += 8 + size;
  }
  return true;
}

bool IsNumericClass(matio_classes c) {
  return c == MAT_C_DOUBLE || c == MAT_C_SINGLE || c == MAT_C_INT8 ||
         c == MAT_C_UINT8 || c == MAT_C_INT16 || c == MAT_C_UINT16 ||
         c == MAT_C_INT32 || c == MAT_C_UINT32 || c == MAT_C_INT64 ||
         c == MAT_C_UINT64;
}

template <typename T>
void AppendAs(const void* data, size_t n, std::vector<double>* out) {
  const T* values = static_cast<const T*>(data);
  for (size_t i = 0; i < n; ++i) out->push_back(static_cast<double>(values[i]));
}

// Decodes a char array into UTF-8 (matio keeps 8-bit or 16-bit code units).
bool CharData(const matvar_t* var, std::string* out, std::string* why) {
  out->clear();
  const size_t n = Numel(var);
  if (n == 0) return true;
  if (var->data == nullptr) {
    *why = "has no data";
    return false;
  }
  if (var->rank == 2 && var->dims[0] > 1 && var->dims[1] > 1) {
    *why = "is a multi-row char array";
    return false;
  }
  auto put = [out](uint32_t c) {
    if (c < 0x80) {
      out->push_back(static_cast<char>(c));
    } else if (c < 0x800) {
      out->push_back(static_cast<char>(0xC0 | (c >> 6)));
      out->push_back(static_cast<char>(0x80 | (c & 0x3F)));
    } else {
      out->push_back(static_cast<char>(0xE0 | ((c >> 12) & 0x0F)));
      out->push_back(static_cast<char>(0x80 | ((c >> 6) & 0x3F)));
      out->push_back(static_cast<char>(0x80 | (c & 0x3F)));
    }
  };
  switch (var->data_type) {
    case MAT_T_UINT8:
    case MAT_T_INT8:
    case MAT_T_UTF8:
      out->assign(static_cast<const char*>(var->data), n);
      return true;
    case MAT_T_UINT16:
    case MAT_T_INT16:
    case MAT_T_UTF16:
      for (size_t i = 0; i < n; ++i) {
        put(static_cast<const uint16_t*>(var->data)[i]);
      }
      return true;
    case MAT_T_UINT32:
    case MAT_T_INT32:
    case MAT_T_UTF32:
      for (size_t i = 0; i < n; ++i) {
        put(static_cast<const uint32_t*>(var->data)[i] & 0xFFFF);
      }
      return true;
    default:
      *why = "is char with unsupported storage type " +
             std::to_string(static_cast<int>(var->data_type));
      return false;
  }
}

}  // namespace

// Opens `path` and reads `variable` completely.
bool ReadMatVariable(const std::string& path, const std::string& variable,
                     VarPtr* var, std::string* error) {
  if (!FileReadable(path, error) || !ValidateMat5(path, error)) return false;
  MatioMessages messages;
  MatPtr mat(Mat_Open(path.c_str(), MAT_ACC_RDONLY));
  if (!mat) {
    *error = path + ": not a MAT file" +
             (messages.text().empty() ? "" : " (" + messages.text() + ")");
    return false;
  }
  var->reset(Mat_VarRead(mat.get(), variable.c_str()));
  if (!*var) {
    *error = path + ": no variable '" + variable + "'" +
             (messages.text().empty()
                  ? ""
                  : " (file corrupt or truncated: " + messages.text() + ")");
    return false;
  }
  if (!messages.text().empty()) {
    *error = path + ": file corrupt or truncated while reading '" + variable +
             "' (" + messages.text() + ")";
    var->reset();
    return false;
  }
  return true;
}

size_t Numel(const matvar_t* var) {
  if (var == nullptr || var->rank <= 0 || var->dims == nullptr) return 0;
  size_t n = 1;
  for (int r = 0; r < var->rank; ++r) {
    if (var->dims[r] != 0 &&
        n > std::numeric_limits<size_t>::max() / var->dims[r]) {
      return 0;
    }
    n *= var->dims[r];
  }
  return n;
}

const char* ClassName(const matvar_t* var) {
  switch (var->class_type) {
    case MAT_C_EMPTY:
      return "empty";
    case MAT_C_CELL:
      return "cell";
    case MAT_C_STRUCT:
      return "struct";
    case MAT_C_OBJECT:
      return "object";
    case MAT_C_CHAR:
      return "char";
    case MAT_C_SPARSE:
      return "sparse";
    case MAT_C_DOUBLE:
      return "double";
    case MAT_C_SINGLE:
      return "single";
    case MAT_C_INT8:
      return "int8";
    case MAT_C_UINT8:
      return var->isLogical ? "logical" : "uint8";
    case MAT_C_INT16:
      return "int16";
    case MAT_C_UINT16:
      return "uint16";
    case MAT_C_INT32:
      return "int32";
    case MAT_C_UINT32:
      return "uint32";
    case MAT_C_INT64:
      return "int64";
    case MAT_C_UINT64:
      return "uint64";
    case MAT_C_FUNCTION:
      return "function";
    case MAT_C_OPAQUE:
      return "opaque";
  }
  return "unknown";
}

// All values of a numeric, logical or char (digits) array, column-major.
// Empty arrays give an empty vector. `why` says what is wrong otherwise.
bool ReadNumbers(const matvar_t* var, std::vector<double>* out,
                 std::string* why) {
  out->clear();
  if (var == nullptr) {
    *why = "is missing";
    return false;
  }
  const size_t n = Numel(var);
  if (var->class_type == MAT_C_EMPTY || n == 0) return true;
  if (var->class_type == MAT_C_CELL) {
    // A number wrapped in a 1 x 1 cell.
    if (n != 1 || var->data == nullptr) {
      *why = "is a cell array, expected numbers";
      return false;
    }
    return ReadNumbers(static_cast<matvar_t**>(var->data)[0], out, why);
  }
  if (var->class_type == MAT_C_CHAR) {
    std::string text;
    if (!CharData(var, &text, why)) return false;
    std::istringstream in(text);
    std::string token;
    while (in >> token) {
      char* end = nullptr;
      const double value = std::strtod(token.c_str(), &end);
      if (end == token.c_str() || *end != '\0') {
        *why = "is the text '" + text + "', not a number";
        return false;
      }
      out->push_back(value);
    }
    return true;
  }
  if (!IsNumericClass(var->class_type)) {
    *why = std::string("is a ") + ClassName(var) + ", expected numbers";
    return false;
  }
  if (var->isComplex) {
    *why = "is complex";
    return false;
  }
  if (var->data == nullptr) {
    *why = "has no data (file truncated?)";
    return false;
  }
  out->reserve(n);
  switch (var->data_type) {
    case MAT_T_DOUBLE:
      AppendAs<double>(var->data, n, out);
      break;
    case MAT_T_SINGLE:
      AppendAs<float>(var->data, n, out);
      break;
    case MAT_T_INT8:
      AppendAs<int8_t>(var->data, n, out);
      break;
    case MAT_T_UINT8:
      AppendAs<uint8_t>(var->data, n, out);
      break;
    case MAT_T_INT16:
      AppendAs<int16_t>(var->data, n, out);
      break;
    case MAT_T_UINT16:
      AppendAs<uint16_t>(var->data, n, out);
      break;
    case MAT_T_INT32:
      AppendAs<int32_t>(var->data, n, out);
      break;
    case MAT_T_UINT32:
      AppendAs<uint32_t>(var->data, n, out);
      break;
    case MAT_T_INT64:
      AppendAs<int64_t>(var->data, n, out);
      break;
    case MAT_T_UINT64:
      AppendAs<uint64_t>(var->data, n, out);
      break;
    default:
      *why = std::string("is ") + ClassName(var) +
             " with unsupported storage type " +
             std::to_string(static_cast<int>(var->data_type));
      return false;
  }
  return true;
}

bool ReadText(const matvar_t* var, std::string* out, std::string* why) {
  if (var == nullptr) {
    *why = "is missing";
    return false;
  }
  if (var->class_type == MAT_C_CELL && Numel(var) == 1 &&
      var->data != nullptr) {
    return ReadText(static_cast<matvar_t**>(var->data)[0], out, why);
  }
  if (var->class_type != MAT_C_CHAR) {
    *why = std::string("is a ") + ClassName(var) + ", expected text";
    return false;
  }
  return CharData(var, out, why);
}

matvar_t* Field(matvar_t* s, const char* name, size_t index) {
  if (s == nullptr || s->class_type != MAT_C_STRUCT) return nullptr;
  if (index >= Numel(s)) return nullptr;
  return Mat_VarGetStructFieldByName(s, name, index);
}

bool ParseMatrix(matvar_t* var, const Where& where, const char* name,
                 size_t expected_cols, std::vector<double>* values,
                 size_t* rows, std::string* error) {
  std::string why;
  if (var == nullptr) {
    *error = where.Of(name) + " is missing";
    return false;
  }
  if (!ReadNumbers(var, values, &why)) {
    *error = where.Of(name) + " " + why;
    return false;
  }
  if (values->empty()) {
    *rows = 0;
    return true;
  }
  if (var->rank != 2 || var->dims[1] != expected_cols) {
    *error = where.Of(name) + " is " + std::to_string(var->dims[0]) + " x " +
             (var->rank >= 2 ? std::to_string(var->dims[1]) : "?") +
             ", expected N x " + std::to_string(expected_cols);
    return false;
  }
  *rows = var->dims[0];
  for (double v : *values) {
    if (!std::isfinite(v)) {
      *error = where.Of(name) + " has a non-finite value";
      return false;
    }
  }
  return true;
}

}  // namespace posereg::data::mat
