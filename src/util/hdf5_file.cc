#include "src/util/hdf5_file.h"

#include <cstring>
#include <numeric>

namespace posereg::util {
namespace {

// Turns HDF5's automatic error-stack printing off once per process: errors
// are reported through HdfError instead.
void SilenceHdf5() {
  static const bool silenced = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    return true;
  }();
  (void)silenced;
}

// IEEE half precision, which HDF5 1.10 has no predefined type for (h5py
// reads it as numpy float16).
hid_t Float16Type() {
  static const hid_t type = [] {
    hid_t t = H5Tcopy(H5T_IEEE_F32LE);
    H5Tset_fields(t, 15, 10, 5, 0, 10);
    H5Tset_size(t, 2);
    H5Tset_ebias(t, 15);
    return t;
  }();
  return type;
}

hid_t FileTypeOf(HdfType type) {
  switch (type) {
    case HdfType::kFloat32:
      return H5T_IEEE_F32LE;
    case HdfType::kFloat64:
      return H5T_IEEE_F64LE;
    case HdfType::kInt32:
      return H5T_STD_I32LE;
    case HdfType::kInt64:
      return H5T_STD_I64LE;
    case HdfType::kUInt8:
      return H5T_STD_U8LE;
    case HdfType::kFloat16:
      return Float16Type();
  }
  return H5T_IEEE_F32LE;
}

hid_t MemoryTypeOf(HdfType type) {
  switch (type) {
    case HdfType::kFloat32:
      return H5T_NATIVE_FLOAT;
    case HdfType::kFloat64:
      return H5T_NATIVE_DOUBLE;
    case HdfType::kInt32:
      return H5T_NATIVE_INT32;
    case HdfType::kInt64:
      return H5T_NATIVE_INT64;
    case HdfType::kUInt8:
      return H5T_NATIVE_UINT8;
    case HdfType::kFloat16:
      return H5T_NATIVE_FLOAT;
  }
  return H5T_NATIVE_FLOAT;
}

// Dataset creation properties without HDF5's object modification times:
// the same content written at another time gives the same bytes, so file
// fingerprints (a cache's model_fingerprint) survive a rewrite of an
// unchanged model, e.g. a finished `posereg finetune` rerun.
HdfHandle UntimedDatasetPlist() {
  HdfHandle plist(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  H5Pset_obj_track_times(plist.get(), 0);
  return plist;
}

HdfHandle VariableStringType() {
  hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, H5T_VARIABLE);
  H5Tset_cset(t, H5T_CSET_UTF8);
  return HdfHandle(t, H5Tclose);
}

std::vector<hsize_t> ToHsize(const std::vector<int64_t>& shape) {
  return std::vector<hsize_t>(shape.begin(), shape.end());
}

int64_t Product(const std::vector<int64_t>& shape, size_t from = 0) {
  int64_t p = 1;
  for (size_t i = from; i < shape.size(); ++i) p *= shape[i];
  return p;
}

}  // namespace

HdfHandle& HdfHandle::operator=(HdfHandle&& other) noexcept {
  if (this != &other) {
    Reset();
    id_ = other.id_;
    close_ = other.close_;
    other.id_ = -1;
  }
  return *this;
}

void HdfHandle::Reset() {
  if (id_ >= 0 && close_) close_(id_);
  id_ = -1;
}

bool IsHdf5File(const std::string& path) {
  SilenceHdf5();
  return H5Fis_hdf5(path.c_str()) > 0;
}

HdfFile::HdfFile(const std::string& path, Mode mode) : path_(path) {
  SilenceHdf5();
  hid_t id = -1;
  if (mode == Mode::kCreate) {
    id = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  } else {
    if (H5Fis_hdf5(path.c_str()) <= 0) {
      throw HdfError(
          path +
          ": not an HDF5 file (missing, truncated or of another format)");
    }
    id = H5Fopen(path.c_str(),
                 mode == Mode::kRead ? H5F_ACC_RDONLY : H5F_ACC_RDWR,
                 H5P_DEFAULT);
  }
  if (id < 0) throw HdfError(path + ": cannot open HDF5 file");
  file_ = HdfHandle(id, H5Fclose);
}

void HdfFile::Fail(const std::string& what, const std::string& name) const {
  throw HdfError(path_ + ": " + (name.empty() ? "" : name + ": ") + what);
}

bool HdfFile::Exists(const std::string& name) const {
  if (name == "/" || name.empty()) return true;
  // Check every prefix: H5Lexists fails on a missing intermediate group.
  size_t pos = 0;
  while (true) {
    pos = name.find('/', pos + 1);
    const std::string prefix = name.substr(0, pos);
    if (!prefix.empty() && prefix != "/") {
      if (H5Lexists(file_.get(), prefix.c_str(), H5P_DEFAULT) <= 0)
        return false;
    }
    if (pos == std::string::npos) return true;
  }
}

void HdfFile::CreateGroup(const std::string& name) {
  if (Exists(name)) return;
  HdfHandle plist(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
  H5Pset_create_intermediate_group(plist.get(), 1);
  HdfHandle group_plist(H5Pcreate(H5P_GROUP_CREATE), H5Pclose);
  H5Pset_obj_track_times(group_plist.get(), 0);  // see UntimedDatasetPlist
  hid_t g = H5Gcreate2(file_.get(), name.c_str(), plist.get(),
                       group_plist.get(), H5P_DEFAULT);
  if (g < 0) Fail("cannot create group", name);
  H5Gclose(g);
}

HdfHandle HdfFile::OpenDataset(const std::string& name) const {
  if (!Exists(name)) Fail("missing dataset", name);
  hid_t d = H5Dopen2(file_.get(), name.c_str(), H5P_DEFAULT);
  if (d < 0) Fail("not a dataset", name);
  return HdfHandle(d, H5Dclose);
}

HdfHandle HdfFile::OpenObject(const std::string& name) const {
  const std::string n = name.empty() ? "/" : name;
  if (!Exists(n)) Fail("missing object", n);
  hid_t o = H5Oopen(file_.get(), n.c_str(), H5P_DEFAULT);
  if (o < 0) Fail("cannot open object", n);
  return HdfHandle(o, H5Oclose);
}

std::vector<int64_t> HdfFile::Shape(const std::string& name) const {
  HdfHandle d = OpenDataset(name);
  HdfHandle space(H5Dget_space(d.get()), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) Fail("cannot read shape", name);
  std::vector<hsize_t> dims(rank);
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return std::vector<int64_t>(dims.begin(), dims.end());
}

void HdfFile::WriteTyped(const std::string& name,
                         const std::vector<int64_t>& shape, hid_t file_type,
                         hid_t mem_type, const void* data) {
  const size_t slash = name.find_last_of('/');
  if (slash != std::string::npos && slash > 0)
    CreateGroup(name.substr(0, slash));
  if (Exists(name) && H5Ldelete(file_.get(), name.c_str(), H5P_DEFAULT) < 0) {
    Fail("cannot replace dataset", name);
  }
  const auto dims = ToHsize(shape);
  HdfHandle space(
      H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
      H5Sclose);
  HdfHandle dataset_plist = UntimedDatasetPlist();
  HdfHandle d(H5Dcreate2(file_.get(), name.c_str(), file_type, space.get(),
                         H5P_DEFAULT, dataset_plist.get(), H5P_DEFAULT),
              H5Dclose);
  if (!d.valid()) Fail("cannot create dataset", name);
  if (Product(shape) > 0 &&
      H5Dwrite(d.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) {
    Fail("cannot write dataset", name);
  }
}

void HdfFile::Write(const std::string& name, const std::vector<int64_t>& shape,
                    const float* data) {
  WriteTyped(name, shape, H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, data);
}
void HdfFile::Write(const std::string& name, const std::vector<int64_t>& shape,
                    const double* data) {
  WriteTyped(name, shape, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, data);
}
void HdfFile::Write(const std::string& name, const std::vector<int64_t>& shape,
                    const int32_t* data) {
  WriteTyped(name, shape, H5T_STD_I32LE, H5T_NATIVE_INT32, data);
}
void HdfFile::Write(const std::string& name, const std::vector<int64_t>& shape,
                    const int64_t* data) {
  WriteTyped(name, shape, H5T_STD_I64LE, H5T_NATIVE_INT64, data);
}

void HdfFile::WriteStrings(const std::string& name,
                           const std::vector<std::string>& strings) {
  std::vector<const char*> ptrs;
  ptrs.reserve(strings.size());
  for (const auto& s : strings) ptrs.push_back(s.c_str());
  HdfHandle type = VariableStringType();
  WriteTyped(name, {static_cast<int64_t>(strings.size())}, type.get(),
             type.get(), ptrs.data());
}

// The whole numeric dataset `name` (`count` elements) into out, converted
// to mem_type.
static void ReadInto(const HdfFile& file, const std::string& name,
                     hid_t mem_type, int64_t count, void* out) {
  const int64_t stored = Product(file.Shape(name));
  if (stored != count) {
    throw HdfError(file.path() + ": " + name + ": has " +
                   std::to_string(stored) + " elements, expected " +
                   std::to_string(count));
  }
  if (count == 0) return;
  HdfHandle d(H5Dopen2(file.id(), name.c_str(), H5P_DEFAULT), H5Dclose);
  HdfHandle type(H5Dget_type(d.get()), H5Tclose);
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls != H5T_FLOAT && cls != H5T_INTEGER) {
    throw HdfError(file.path() + ": " + name + ": not a numeric dataset");
  }
  if (H5Dread(d.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) < 0) {
    throw HdfError(file.path() + ": " + name +
                   ": cannot read dataset (corrupt or truncated)");
  }
}

template <typename T>
static std::vector<T> ReadAs(const HdfFile& file, const std::string& name,
                             std::vector<int64_t>* shape, hid_t mem_type) {
  std::vector<int64_t> s = file.Shape(name);
  if (shape) *shape = s;
  std::vector<T> values(Product(s));
  ReadInto(file, name, mem_type, static_cast<int64_t>(values.size()),
           values.data());
  return values;
}

void HdfFile::ReadFloatInto(const std::string& name, float* out,
                            int64_t count) const {
  ReadInto(*this, name, H5T_NATIVE_FLOAT, count, out);
}
void HdfFile::ReadDoubleInto(const std::string& name, double* out,
                             int64_t count) const {
  ReadInto(*this, name, H5T_NATIVE_DOUBLE, count, out);
}

std::vector<float> HdfFile::ReadFloat(const std::string& name,
                                      std::vector<int64_t>* shape) const {
  return ReadAs<float>(*this, name, shape, H5T_NATIVE_FLOAT);
}
std::vector<double> HdfFile::ReadDouble(const std::string& name,
                                        std::vector<int64_t>* shape) const {
  return ReadAs<double>(*this, name, shape, H5T_NATIVE_DOUBLE);
}
std::vector<int32_t> HdfFile::ReadInt32(const std::string& name,
                                        std::vector<int64_t>* shape) const {
  return ReadAs<int32_t>(*this, name, shape, H5T_NATIVE_INT32);
}

std::vector<std::string> HdfFile::ReadStrings(const std::string& name) const {
  HdfHandle d = OpenDataset(name);
  HdfHandle file_type(H5Dget_type(d.get()), H5Tclose);
  if (H5Tget_class(file_type.get()) != H5T_STRING)
    Fail("not a string dataset", name);
  const std::vector<int64_t> shape = Shape(name);
  const int64_t n = Product(shape);
  std::vector<std::string> out(n);
  if (n == 0) return out;
  if (H5Tis_variable_str(file_type.get()) > 0) {
    std::vector<char*> ptrs(n, nullptr);
    HdfHandle type = VariableStringType();
    if (H5Dread(d.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT,
                ptrs.data()) < 0) {
      Fail("cannot read strings", name);
    }
    for (int64_t i = 0; i < n; ++i) out[i] = ptrs[i] ? ptrs[i] : "";
    HdfHandle space(H5Dget_space(d.get()), H5Sclose);
    H5Dvlen_reclaim(type.get(), space.get(), H5P_DEFAULT, ptrs.data());
  } else {
    const size_t width = H5Tget_size(file_type.get());
    std::vector<char> buffer(width * n);
    if (H5Dread(d.get(), file_type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT,
                buffer.data()) < 0) {
      Fail("cannot read strings", name);
    }
    for (int64_t i = 0; i < n; ++i) {
      const char* s = buffer.data() + i * width;
      out[i] = std::string(s, strnlen(s, width));
    }
  }
  return out;
}

void HdfFile::ReadRowsFloat(const std::string& name, int64_t row_begin,
                            int64_t rows, float* out) const {
  HdfHandle d = OpenDataset(name);
  HdfHandle space(H5Dget_space(d.get()), H5Sclose);
  const std::vector<int64_t> shape = Shape(name);
  if (shape.empty() || row_begin < 0 || rows < 0 ||
      row_begin + rows > shape[0]) {
    Fail("row range [" + std::to_string(row_begin) + ", " +
             std::to_string(row_begin + rows) + ") outside the dataset's " +
             std::to_string(shape.empty() ? 0 : shape[0]) + " rows",
         name);
  }
  if (rows == 0) return;
  std::vector<hsize_t> start(shape.size(), 0), count = ToHsize(shape);
  start[0] = row_begin;
  count[0] = rows;
  H5Sselect_hyperslab(space.get(), H5S_SELECT_SET, start.data(), nullptr,
                      count.data(), nullptr);
  HdfHandle mem(
      H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr),
      H5Sclose);
  if (H5Dread(d.get(), H5T_NATIVE_FLOAT, mem.get(), space.get(), H5P_DEFAULT,
              out) < 0) {
    Fail("cannot read rows (corrupt or truncated)", name);
  }
}

void HdfFile::CreateExtendable(const std::string& name, HdfType type,
                               const std::vector<int64_t>& row_shape,
                               int64_t chunk_rows) {
  std::vector<hsize_t> dims = {0}, max_dims = {H5S_UNLIMITED},
                       chunk = {hsize_t(chunk_rows)};
  for (int64_t s : row_shape) {
    dims.push_back(s);
    max_dims.push_back(s);
    chunk.push_back(s);
  }
  const size_t slash = name.find_last_of('/');
  if (slash != std::string::npos && slash > 0)
    CreateGroup(name.substr(0, slash));
  HdfHandle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(),
                                   max_dims.data()),
                  H5Sclose);
  HdfHandle plist = UntimedDatasetPlist();
  H5Pset_chunk(plist.get(), static_cast<int>(chunk.size()), chunk.data());
  HdfHandle d(H5Dcreate2(file_.get(), name.c_str(), FileTypeOf(type),
                         space.get(), H5P_DEFAULT, plist.get(), H5P_DEFAULT),
              H5Dclose);
  if (!d.valid()) Fail("cannot create extendable dataset", name);
}

void HdfFile::CreateExtendableStrings(const std::string& name,
                                      int64_t chunk_rows) {
  hsize_t dims = 0, max_dims = H5S_UNLIMITED, chunk = chunk_rows;
  HdfHandle space(H5Screate_simple(1, &dims, &max_dims), H5Sclose);
  HdfHandle plist = UntimedDatasetPlist();
  H5Pset_chunk(plist.get(), 1, &chunk);
  HdfHandle type = VariableStringType();
  HdfHandle d(H5Dcreate2(file_.get(), name.c_str(), type.get(), space.get(),
                         H5P_DEFAULT, plist.get(), H5P_DEFAULT),
              H5Dclose);
  if (!d.valid()) Fail("cannot create extendable string dataset", name);
}

void HdfFile::ResizeRows(const std::string& name, int64_t rows) {
  HdfHandle d = OpenDataset(name);
  std::vector<int64_t> shape = Shape(name);
  shape[0] = rows;
  const auto dims = ToHsize(shape);
  if (H5Dset_extent(d.get(), dims.data()) < 0)
    Fail("cannot resize dataset", name);
}

static void AppendTyped(HdfFile& file, const std::string& name, int64_t rows,
                        const void* data, hid_t mem_type) {
  if (rows == 0) return;
  std::vector<int64_t> shape = file.Shape(name);
  const int64_t old_rows = shape[0];
  file.ResizeRows(name, old_rows + rows);
  HdfHandle d(H5Dopen2(file.id(), name.c_str(), H5P_DEFAULT), H5Dclose);
  HdfHandle space(H5Dget_space(d.get()), H5Sclose);
  std::vector<hsize_t> start(shape.size(), 0), count = ToHsize(shape);
  start[0] = old_rows;
  count[0] = rows;
  H5Sselect_hyperslab(space.get(), H5S_SELECT_SET, start.data(), nullptr,
                      count.data(), nullptr);
  HdfHandle mem(
      H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr),
      H5Sclose);
  if (H5Dwrite(d.get(), mem_type, mem.get(), space.get(), H5P_DEFAULT, data) <
      0) {
    throw HdfError(file.path() + ": " + name + ": cannot append rows");
  }
}

void HdfFile::AppendRows(const std::string& name, int64_t rows,
                         const void* data, HdfType memory_type) {
  AppendTyped(*this, name, rows, data, MemoryTypeOf(memory_type));
}

void HdfFile::AppendStrings(const std::string& name,
                            const std::vector<std::string>& strings) {
  std::vector<const char*> ptrs;
  for (const auto& s : strings) ptrs.push_back(s.c_str());
  HdfHandle type = VariableStringType();
  AppendTyped(*this, name, static_cast<int64_t>(strings.size()), ptrs.data(),
              type.get());
}

void HdfFile::SetAttribute(const std::string& object, const std::string& key,
                           const std::string& value) {
  HdfHandle o = OpenObject(object);
  if (H5Aexists(o.get(), key.c_str()) > 0) H5Adelete(o.get(), key.c_str());
  HdfHandle type = VariableStringType();
  HdfHandle space(H5Screate(H5S_SCALAR), H5Sclose);
  HdfHandle a(H5Acreate2(o.get(), key.c_str(), type.get(), space.get(),
                         H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose);
  const char* ptr = value.c_str();
  if (!a.valid() || H5Awrite(a.get(), type.get(), &ptr) < 0)
    Fail("cannot write attribute", key);
}

void HdfFile::SetAttribute(const std::string& object, const std::string& key,
                           int64_t value) {
  HdfHandle o = OpenObject(object);
  if (H5Aexists(o.get(), key.c_str()) > 0) H5Adelete(o.get(), key.c_str());
  HdfHandle space(H5Screate(H5S_SCALAR), H5Sclose);
  HdfHandle a(H5Acreate2(o.get(), key.c_str(), H5T_STD_I64LE, space.get(),
                         H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose);
  if (!a.valid() || H5Awrite(a.get(), H5T_NATIVE_INT64, &value) < 0) {
    Fail("cannot write attribute", key);
  }
}

void HdfFile::SetAttribute(const std::string& object, const std::string& key,
                           double value) {
  HdfHandle o = OpenObject(object);
  if (H5Aexists(o.get(), key.c_str()) > 0) H5Adelete(o.get(), key.c_str());
  HdfHandle space(H5Screate(H5S_SCALAR), H5Sclose);
  HdfHandle a(H5Acreate2(o.get(), key.c_str(), H5T_IEEE_F64LE, space.get(),
                         H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose);
  if (!a.valid() || H5Awrite(a.get(), H5T_NATIVE_DOUBLE, &value) < 0) {
    Fail("cannot write attribute", key);
  }
}

bool HdfFile::HasAttribute(const std::string& object,
                           const std::string& key) const {
  if (!Exists(object.empty() ? "/" : object)) return false;
  HdfHandle o = OpenObject(object);
  return H5Aexists(o.get(), key.c_str()) > 0;
}

std::string HdfFile::GetStringAttribute(const std::string& object,
                                        const std::string& key) const {
  HdfHandle o = OpenObject(object);
  if (H5Aexists(o.get(), key.c_str()) <= 0)
    Fail("missing attribute '" + key + "'", object);
  HdfHandle a(H5Aopen(o.get(), key.c_str(), H5P_DEFAULT), H5Aclose);
  HdfHandle type(H5Aget_type(a.get()), H5Tclose);
  if (H5Tget_class(type.get()) != H5T_STRING)
    Fail("attribute '" + key + "' is not a string", object);
  if (H5Tis_variable_str(type.get()) > 0) {
    char* ptr = nullptr;
    HdfHandle mem = VariableStringType();
    if (H5Aread(a.get(), mem.get(), &ptr) < 0)
      Fail("cannot read attribute '" + key + "'", object);
    std::string value = ptr ? ptr : "";
    H5free_memory(ptr);
    return value;
  }
  const size_t width = H5Tget_size(type.get());
  std::vector<char> buffer(width + 1, 0);
  if (H5Aread(a.get(), type.get(), buffer.data()) < 0) {
    Fail("cannot read attribute '" + key + "'", object);
  }
  return std::string(buffer.data(), strnlen(buffer.data(), width));
}

int64_t HdfFile::GetIntAttribute(const std::string& object,
                                 const std::string& key) const {
  HdfHandle o = OpenObject(object);
  if (H5Aexists(o.get(), key.c_str()) <= 0)
    Fail("missing attribute '" + key + "'", object);
  HdfHandle a(H5Aopen(o.get(), key.c_str(), H5P_DEFAULT), H5Aclose);
  int64_t value = 0;
  if (H5Aread(a.get(), H5T_NATIVE_INT64, &value) < 0) {
    Fail("attribute '" + key + "' is not an integer", object);
  }
  return value;
}

double HdfFile::GetDoubleAttribute(const std::string& object,
                                   const std::string& key) const {
  HdfHandle o = OpenObject(object);
  if (H5Aexists(o.get(), key.c_str()) <= 0)
    Fail("missing attribute '" + key + "'", object);
  HdfHandle a(H5Aopen(o.get(), key.c_str(), H5P_DEFAULT), H5Aclose);
  double value = 0;
  if (H5Aread(a.get(), H5T_NATIVE_DOUBLE, &value) < 0) {
    Fail("attribute '" + key + "' is not a number", object);
  }
  return value;
}

void HdfFile::Flush() { H5Fflush(file_.get(), H5F_SCOPE_GLOBAL); }

}  // namespace posereg::util
