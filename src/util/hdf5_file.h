// A thin RAII layer over the HDF5 C API for the project's files (feature
// caches, model files, head files). Errors are reported as HdfError with the
// file and the object name in the message; HDF5's own error stack printing
// is silenced.
#ifndef POSEREG_SRC_UTIL_HDF5_FILE_H_
#define POSEREG_SRC_UTIL_HDF5_FILE_H_

#include <hdf5.h>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace posereg::util {

class HdfError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Element types stored in posereg files.
enum class HdfType { kFloat32, kFloat64, kInt32, kInt64, kUInt8, kFloat16 };

// Owns one hid_t and closes it with the matching H5*close.
class HdfHandle {
 public:
  HdfHandle() = default;
  HdfHandle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  HdfHandle(HdfHandle&& other) noexcept { *this = std::move(other); }
  HdfHandle& operator=(HdfHandle&& other) noexcept;
  HdfHandle(const HdfHandle&) = delete;
  HdfHandle& operator=(const HdfHandle&) = delete;
  ~HdfHandle() { Reset(); }
  void Reset();
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

class HdfFile {
 public:
  enum class Mode { kRead, kReadWrite, kCreate /* truncate */ };
  HdfFile(const std::string& path, Mode mode);
  const std::string& path() const { return path_; }
  hid_t id() const { return file_.get(); }

  bool Exists(const std::string& name) const;  // dataset or group, "/a/b"
  void CreateGroup(const std::string& name);   // with parents

  // Shape of a dataset; throws if it does not exist.
  std::vector<int64_t> Shape(const std::string& name) const;

  // Whole-dataset writes of contiguous row-major data.
  void Write(const std::string& name, const std::vector<int64_t>& shape,
             const float* data);
  void Write(const std::string& name, const std::vector<int64_t>& shape,
             const double* data);
  void Write(const std::string& name, const std::vector<int64_t>& shape,
             const int32_t* data);
  void Write(const std::string& name, const std::vector<int64_t>& shape,
             const int64_t* data);
  void WriteStrings(const std::string& name,
                    const std::vector<std::string>& strings);

  // Whole-dataset reads; the stored type is converted to the requested one.
  // *shape receives the dataset's shape.
  std::vector<float> ReadFloat(const std::string& name,
                               std::vector<int64_t>* shape) const;
  std::vector<double> ReadDouble(const std::string& name,
                                 std::vector<int64_t>* shape) const;
  std::vector<int32_t> ReadInt32(const std::string& name,
                                 std::vector<int64_t>* shape) const;
  std::vector<std::string> ReadStrings(const std::string& name) const;
  // Whole-dataset reads into caller memory (no staging copy): `count` must
  // be the dataset's number of elements, else HdfError.
  void ReadFloatInto(const std::string& name, float* out, int64_t count) const;
  void ReadDoubleInto(const std::string& name, double* out,
                      int64_t count) const;

  // Rows [row_begin, row_begin + rows) of a dataset of rank >= 1, into out
  // (rows * prod(shape[1:]) values), converted to float.
  void ReadRowsFloat(const std::string& name, int64_t row_begin, int64_t rows,
                     float* out) const;

  // Datasets that grow along the first dimension, written in chunks, so
  // memory stays bounded whatever the final size.
  void CreateExtendable(const std::string& name, HdfType type,
                        const std::vector<int64_t>& row_shape,
                        int64_t chunk_rows);
  void CreateExtendableStrings(const std::string& name, int64_t chunk_rows);
  // Appends rows (row-major); `data` holds rows * prod(row_shape) values of
  // the dataset's C type for float/double/int32 (float for kFloat16).
  void AppendRows(const std::string& name, int64_t rows, const void* data,
                  HdfType memory_type);
  void AppendStrings(const std::string& name,
                     const std::vector<std::string>& strings);
  // Shrinks or grows the first dimension (used when resuming).
  void ResizeRows(const std::string& name, int64_t rows);

  // Attributes on the root ("/") or on a named object.
  void SetAttribute(const std::string& object, const std::string& key,
                    const std::string& value);
  void SetAttribute(const std::string& object, const std::string& key,
                    int64_t value);
  void SetAttribute(const std::string& object, const std::string& key,
                    double value);
  bool HasAttribute(const std::string& object, const std::string& key) const;
  std::string GetStringAttribute(const std::string& object,
                                 const std::string& key) const;
  int64_t GetIntAttribute(const std::string& object,
                          const std::string& key) const;
  double GetDoubleAttribute(const std::string& object,
                            const std::string& key) const;

  void Flush();

 private:
  [[noreturn]] void Fail(const std::string& what,
                         const std::string& name) const;
  HdfHandle OpenDataset(const std::string& name) const;
  HdfHandle OpenObject(const std::string& name) const;
  void WriteTyped(const std::string& name, const std::vector<int64_t>& shape,
                  hid_t file_type, hid_t mem_type, const void* data);

  std::string path_;
  HdfHandle file_;
};

// True if the file exists and HDF5 recognises its signature.
bool IsHdf5File(const std::string& path);

}  // namespace posereg::util

#endif  // POSEREG_SRC_UTIL_HDF5_FILE_H_
