#include "network/model_file.h"

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <map>
#include <sstream>

#include "src/util/atomic_file.h"

namespace posereg::network {
namespace {

using util::HdfError;
using util::HdfFile;

// "/" + "architecture" -> "/architecture"; "/heads/car" -> "/heads/car/...".
std::string Join(const std::string& group, const std::string& child) {
  std::string g = group;
  while (!g.empty() && g.back() == '/') g.pop_back();
  return g + "/" + child;
}

std::string NormalizedGroup(const std::string& group) {
  std::string g = group;
  while (g.size() > 1 && g.back() == '/') g.pop_back();
  if (g.empty()) g = "/";
  if (g[0] != '/') g = "/" + g;
  return g;
}

// "model.h5" for the root group, "heads.h5: /heads/car" otherwise.
std::string Where(const HdfFile& file, const std::string& group) {
  const std::string g = NormalizedGroup(group);
  return g == "/" ? file.path() : file.path() + ": " + g;
}

std::vector<int64_t> ShapeVector(const Shape& shape) {
  std::vector<int64_t> dims;
  for (int i = 0; i < shape.rank(); ++i) dims.push_back(shape[i]);
  return dims;
}

std::string DimsToString(const std::vector<int64_t>& dims) {
  std::string s = "[";
  for (size_t i = 0; i < dims.size(); ++i) {
    if (i) s += ",";
    s += std::to_string(dims[i]);
  }
  return s + "]";
}

// Children of a group: (name, is_group) pairs; empty if it does not exist.
std::vector<std::pair<std::string, bool>> ListChildren(
    const HdfFile& file, const std::string& group) {
  std::vector<std::pair<std::string, bool>> children;
  if (!file.Exists(group)) return children;
  hid_t g = H5Oopen(file.id(), group.c_str(), H5P_DEFAULT);
  if (g < 0) return children;
  if (H5Iget_type(g) != H5I_GROUP) {
    H5Oclose(g);
    return children;
  }
  std::vector<std::string> names;
  hsize_t index = 0;
  H5Literate(
      g, H5_INDEX_NAME, H5_ITER_INC, &index,
      [](hid_t, const char* name, const H5L_info_t*, void* data) -> herr_t {
        static_cast<std::vector<std::string>*>(data)->push_back(name);
        return 0;
      },
      &names);
  for (const std::string& name : names) {
    hid_t child = H5Oopen(g, name.c_str(), H5P_DEFAULT);
    if (child < 0) continue;
    children.emplace_back(name, H5Iget_type(child) == H5I_GROUP);
    H5Oclose(child);
  }
  H5Oclose(g);
  std::sort(children.begin(), children.end());
  return children;
}

std::vector<std::string> ListDatasets(const HdfFile& file,
                                      const std::string& group) {
  std::vector<std::string> names;
  for (const auto& [name, is_group] : ListChildren(file, group))
    if (!is_group) names.push_back(name);
  return names;
}

void DeleteIfExists(HdfFile& file, const std::string& name) {
  if (file.Exists(name) &&
      H5Ldelete(file.id(), name.c_str(), H5P_DEFAULT) < 0) {
    throw HdfError(file.path() + ": " + name + ": cannot delete");
  }
}

void ReadTypedInto(const HdfFile& file, const std::string& name, float* out,
                   int64_t count) {
  file.ReadFloatInto(name, out, count);
}
void ReadTypedInto(const HdfFile& file, const std::string& name, double* out,
                   int64_t count) {
  file.ReadDoubleInto(name, out, count);
}

// Checks the stored shape of `dataset` against `expected`; `owner` names
// where the expected shape comes from in messages ("architecture").
bool CheckStoredShape(const HdfFile& file, const std::string& where,
                      const std::string& dataset,
                      const std::string& tensor_name, const Shape& expected,
                      const std::string& owner, std::string* error) {
  const std::vector<int64_t> stored = file.Shape(dataset);
  const std::vector<int64_t> wanted = ShapeVector(expected);
  const std::string prefix = where + ": " + tensor_name + ": ";
  if (stored.size() != wanted.size()) {
    *error = prefix + "rank " + std::to_string(stored.size()) +
             " in the file " + DimsToString(stored) + ", " +
             std::to_string(wanted.size()) + " in the " + owner + " " +
             DimsToString(wanted);
    return false;
  }
  for (size_t d = 0; d < stored.size(); ++d) {
    if (stored[d] != wanted[d]) {
      *error = prefix + "dimension " + std::to_string(d) + " is " +
               std::to_string(stored[d]) + " in the file, " +
               std::to_string(wanted[d]) + " in the " + owner;
      return false;
    }
  }
  return true;
}

// Checks the stored shape of `dataset` against `expected` and copies its
// values into `value` (a view of the same number of elements).
template <typename T>
bool ReadTensor(const HdfFile& file, const std::string& where,
                const std::string& dataset, const std::string& tensor_name,
                const Shape& expected, TensorT<T>* value, std::string* error,
                const std::string& owner = "architecture") {
  if (!CheckStoredShape(file, where, dataset, tensor_name, expected, owner,
                        error)) {
    return false;
  }
  const std::string prefix = where + ": " + tensor_name + ": ";
  // Straight into the tensor (the shape is checked): no staging copy of
  // VGG-M's 300 MB of fc6 weights. On a non-finite value the tensor is left
  // holding the file's values, and the load fails.
  value->Resize(expected);
  const int64_t n = expected.NumElements();
  ReadTypedInto(file, dataset, value->data(), n);
  const T* data = value->data();
  for (int64_t i = 0; i < n; ++i) {
    if (!std::isfinite(data[i])) {
      std::ostringstream s;
      s << prefix << "element " << i << " is " << data[i]
        << " (not a finite number)";
      *error = s.str();
      return false;
    }
  }
  return true;
}

// Checks that the file's tensors in `kind` ("parameters" or "buffers") are
// exactly `names` (or a superset, if extra tensors are allowed). `owner`
// says whose names they are, e.g. "architecture 'vggm'".
bool CheckTensorNames(const HdfFile& file, const std::string& group,
                      const std::string& kind,
                      const std::vector<std::string>& names,
                      const std::string& owner, const LoadOptions& options,
                      std::string* error) {
  const std::vector<std::string> stored = ListDatasets(file, Join(group, kind));
  for (const std::string& name : names) {
    if (!std::binary_search(stored.begin(), stored.end(), name)) {
      std::string have;
      for (size_t i = 0; i < stored.size() && i < 8; ++i)
        have += (i ? ", " : "") + stored[i];
      if (stored.size() > 8) have += ", ...";
      *error = Where(file, group) + ": " + name + ": missing from the file's " +
               kind + " (" + owner + "; the file has " +
               (stored.empty() ? std::string("none") : have) + ")";
      return false;
    }
  }
  if (!options.allow_extra_tensors) {
    std::vector<std::string> sorted = names;
    std::sort(sorted.begin(), sorted.end());
    for (const std::string& name : stored) {
      if (!std::binary_search(sorted.begin(), sorted.end(), name)) {
        *error = Where(file, group) + ": " + name + ": in the file's " + kind +
                 " but not in the " + owner;
        return false;
      }
    }
  }
  return true;
}

void WritePreprocessing(HdfFile& file, const Preprocessing& p) {
  file.CreateGroup("/preprocessing");
  file.Write("/preprocessing/mean", {static_cast<int64_t>(p.mean.size())},
             p.mean.data());
  file.SetAttribute("/preprocessing", "scale", p.scale);
  file.SetAttribute("/preprocessing", "channel_order", p.channel_order);
  file.SetAttribute("/preprocessing", "input_height",
                    static_cast<int64_t>(p.input_height));
  file.SetAttribute("/preprocessing", "input_width",
                    static_cast<int64_t>(p.input_width));
  if (p.context_padding >= 0) {
    file.SetAttribute("/preprocessing", "context_padding", p.context_padding);
  }
}

bool ReadMetadataFromOpenFile(const HdfFile& file, ModelMetadata* metadata,
                              std::string* error) {
  *metadata = ModelMetadata();
  if (!file.HasAttribute("/", "format")) {
    *error =
        file.path() + ": not a posereg model file (no 'format' attribute on /)";
    return false;
  }
  const std::string format = file.GetStringAttribute("/", "format");
  if (format != kModelFormat) {
    *error = file.path() + ": not a posereg model file (format is '" + format +
             "', expected '" + kModelFormat + "')";
    return false;
  }
  if (!file.HasAttribute("/", "version")) {
    *error = file.path() + ": model file without a 'version' attribute";
    return false;
  }
  const int64_t version = file.GetIntAttribute("/", "version");
  if (version < 1 || version > kModelVersion) {
    *error = file.path() + ": model file version " + std::to_string(version) +
             " is not supported (this program reads version " +
             std::to_string(kModelVersion) + ")";
    return false;
  }
  if (file.HasAttribute("/", "source"))
    metadata->source = file.GetStringAttribute("/", "source");
  if (file.Exists("/preprocessing")) {
    metadata->has_preprocessing = true;
    Preprocessing& p = metadata->preprocessing;
    std::vector<int64_t> shape;
    if (file.Exists("/preprocessing/mean"))
      p.mean = file.ReadDouble("/preprocessing/mean", &shape);
    if (file.HasAttribute("/preprocessing", "scale"))
      p.scale = file.GetDoubleAttribute("/preprocessing", "scale");
    if (file.HasAttribute("/preprocessing", "channel_order"))
      p.channel_order =
          file.GetStringAttribute("/preprocessing", "channel_order");
    if (file.HasAttribute("/preprocessing", "input_height"))
      p.input_height = static_cast<int>(
          file.GetIntAttribute("/preprocessing", "input_height"));
    if (file.HasAttribute("/preprocessing", "input_width"))
      p.input_width = static_cast<int>(
          file.GetIntAttribute("/preprocessing", "input_width"));
    if (file.HasAttribute("/preprocessing", "context_padding"))
      p.context_padding =
          file.GetDoubleAttribute("/preprocessing", "context_padding");
    std::string why;
    if (!p.Check(0, &why)) {
      *error = file.path() + ": /preprocessing: " + why;
      return false;
    }
  }
  return true;
}

// Opens an existing file for reading with clear messages for a missing file.
std::unique_ptr<HdfFile> OpenForReading(const std::string& path,
                                        std::string* error) {
  if (!util::FileExists(path)) {
    *error = path + ": no such file";
    return nullptr;
  }
  try {
    return std::make_unique<HdfFile>(path, HdfFile::Mode::kRead);
  } catch (const HdfError& e) {
    *error = e.what();
    return nullptr;
  }
}

}  // namespace

bool Preprocessing::Check(int channels, std::string* error) const {
  if (!(scale > 0) || !std::isfinite(scale)) {
    *error = "scale must be a positive number, got " + std::to_string(scale);
    return false;
  }
  if (channel_order != "BGR" && channel_order != "RGB") {
    *error = "channel_order must be BGR or RGB, got '" + channel_order + "'";
    return false;
  }
  if (!(context_padding < 0 || context_padding <= 1)) {
    *error = "context_padding must be in [0, 1] (or absent), got " +
             std::to_string(context_padding);
    return false;
  }
  if (input_height < 0 || input_width < 0) {
    *error = "input size must be >= 0, got " + std::to_string(input_height) +
             "x" + std::to_string(input_width);
    return false;
  }
  for (double m : mean) {
    if (!std::isfinite(m)) {
      *error = "mean values must be finite";
      return false;
    }
  }
  if (channels > 0 && !mean.empty() &&
      static_cast<int>(mean.size()) != channels) {
    *error = "mean has " + std::to_string(mean.size()) +
             " values but the network input has " + std::to_string(channels) +
             " channels";
    return false;
  }
  return true;
}

template <typename T>
void SaveNetwork(HdfFile& file, const std::string& group, NetworkT<T>& net) {
  const std::string g = NormalizedGroup(group);
  if (g != "/") file.CreateGroup(g);
  // Replace a network stored here before (tensors it had must not survive).
  DeleteIfExists(file, Join(g, "parameters"));
  DeleteIfExists(file, Join(g, "buffers"));
  file.WriteStrings(Join(g, "architecture"),
                    {ArchitectureToJson(net.spec()).dump(1)});
  file.CreateGroup(Join(g, "parameters"));
  file.CreateGroup(Join(g, "buffers"));
  for (ParameterT<T>* p : net.parameters()) {
    file.Write(Join(g, "parameters/" + p->name), ShapeVector(p->shape),
               p->value.data());
  }
  for (BufferT<T>* b : net.buffers()) {
    file.Write(Join(g, "buffers/" + b->name), ShapeVector(b->value.shape()),
               b->value.data());
  }
  file.SetAttribute(g, "network", net.spec().name);
  file.SetAttribute(g, "num_parameters",
                    static_cast<int64_t>(net.num_parameters()));
}

bool ReadNetworkArchitecture(const HdfFile& file, const std::string& group,
                             ArchitectureSpec* spec, std::string* error) {
  try {
    const std::string name = Join(NormalizedGroup(group), "architecture");
    if (!file.Exists(name)) {
      *error = Where(file, group) +
               ": no architecture (missing dataset 'architecture')";
      return false;
    }
    const std::vector<std::string> text = file.ReadStrings(name);
    if (text.size() != 1) {
      *error = Where(file, group) + ": architecture: expected 1 string, got " +
               std::to_string(text.size());
      return false;
    }
    return ParseArchitectureString(text[0], file.path() + ":" + name, spec,
                                   error);
  } catch (const std::exception& e) {
    *error = e.what();
    return false;
  }
}

template <typename T>
bool LoadNetworkWeights(const HdfFile& file, const std::string& group,
                        NetworkT<T>* net, std::string* error,
                        const LoadOptions& options) {
  try {
    const std::string g = NormalizedGroup(group);
    const std::string where = Where(file, g);
    std::vector<std::string> parameter_names, buffer_names;
    for (ParameterT<T>* p : net->parameters())
      parameter_names.push_back(p->name);
    for (BufferT<T>* b : net->buffers()) buffer_names.push_back(b->name);
    const std::string owner = "architecture '" + net->spec().name + "'";
    if (!CheckTensorNames(file, g, "parameters", parameter_names, owner,
                          options, error) ||
        !CheckTensorNames(file, g, "buffers", buffer_names, owner, options,
                          error)) {
      return false;
    }
    for (ParameterT<T>* p : net->parameters()) {
      if (!ReadTensor(file, where, Join(g, "parameters/" + p->name), p->name,
                      p->shape, &p->value, error)) {
        return false;
      }
    }
    for (BufferT<T>* b : net->buffers()) {
      const Shape shape = b->value.shape();
      if (!ReadTensor(file, where, Join(g, "buffers/" + b->name), b->name,
                      shape, &b->value, error)) {
        return false;
      }
    }
    return true;
  } catch (const std::exception& e) {
    *error = e.what();
    return false;
  }
}

template <typename T>
std::unique_ptr<NetworkT<T>> LoadNetwork(const HdfFile& file,
                                         const std::string& group,
                                         std::string* error,
                                         const std::string& last_layer) {
  ArchitectureSpec spec;
  if (!ReadNetworkArchitecture(file, group, &spec, error)) return nullptr;
  if (!last_layer.empty()) {
    ArchitectureSpec cut;
    if (!CutArchitecture(spec, last_layer, &cut, error)) {
      *error = Where(file, group) + ": " + *error;
      return nullptr;
    }
    spec = cut;
  }
  // LoadNetworkWeights reads every parameter and buffer (it fails on a
  // missing one), so nothing of the initial values would survive.
  auto net = std::make_unique<NetworkT<T>>(spec, NetworkT<T>::Init::kZeros);
  LoadOptions options;
  options.allow_extra_tensors = !last_layer.empty();
  if (!LoadNetworkWeights(file, group, net.get(), error, options))
    return nullptr;
  return net;
}

std::vector<std::string> ListGroups(const HdfFile& file,
                                    const std::string& group) {
  std::vector<std::string> names;
  for (const auto& [name, is_group] :
       ListChildren(file, NormalizedGroup(group)))
    if (is_group) names.push_back(name);
  return names;
}

template <typename T>
bool SaveModel(const std::string& path, NetworkT<T>& net,
               const ModelMetadata& metadata, std::string* error) {
  if (metadata.has_preprocessing) {
    const int channels =
        net.input_shape().rank() == 3 ? net.input_shape()[0] : 0;
    std::string why;
    if (!metadata.preprocessing.Check(channels, &why)) {
      *error = path + ": preprocessing: " + why;
      return false;
    }
  }
  const std::string tmp = util::TemporaryPathFor(path);
  try {
    {
      HdfFile file(tmp, HdfFile::Mode::kCreate);
      file.SetAttribute("/", "format", std::string(kModelFormat));
      file.SetAttribute("/", "version", static_cast<int64_t>(kModelVersion));
      if (!metadata.source.empty())
        file.SetAttribute("/", "source", metadata.source);
      SaveNetwork(file, "/", net);
      if (metadata.has_preprocessing)
        WritePreprocessing(file, metadata.preprocessing);
      file.Flush();
    }
    if (!util::CommitTemporary(tmp, path, error)) {
      std::remove(tmp.c_str());
      return false;
    }
    return true;
  } catch (const std::exception& e) {
    std::remove(tmp.c_str());
    *error = path + ": cannot write model: " + e.what();
    return false;
  }
}

template <typename T>
bool SaveOptimizerState(HdfFile& file, const std::string& group,
                        OptimizerT<T>& optimizer, std::string* error) {
  const std::string g = NormalizedGroup(group);
  const std::vector<std::pair<std::string, TensorT<T>*>> state =
      optimizer.StateTensors();
  std::vector<std::string> names;
  for (const auto& entry : state) names.push_back(entry.first);
  std::sort(names.begin(), names.end());
  for (size_t i = 1; i < names.size(); ++i) {
    if (names[i] == names[i - 1]) {
      *error = Where(file, g) + ": " + names[i] +
               ": two optimizer state tensors have this name (two "
               "parameters share a name); cannot save";
      return false;
    }
  }
  try {
    if (g != "/") file.CreateGroup(g);
    DeleteIfExists(file, Join(g, "state"));
    file.CreateGroup(Join(g, "state"));
    for (const auto& [name, tensor] : state)
      file.Write(Join(g, "state/" + name), ShapeVector(tensor->shape()),
                 tensor->data());
    file.SetAttribute(g, "optimizer", std::string(optimizer.type()));
    file.SetAttribute(g, "steps", optimizer.steps());
    return true;
  } catch (const std::exception& e) {
    *error = Where(file, g) + ": cannot write optimizer state: " + e.what();
    return false;
  }
}

template <typename T>
bool LoadOptimizerState(const HdfFile& file, const std::string& group,
                        OptimizerT<T>* optimizer, std::string* error) {
  try {
    const std::string g = NormalizedGroup(group);
    const std::string where = Where(file, g);
    if (!file.Exists(g) || !file.HasAttribute(g, "optimizer") ||
        !file.HasAttribute(g, "steps")) {
      *error = where +
               ": no optimizer state (missing 'optimizer' or 'steps' "
               "attribute)";
      return false;
    }
    const std::string type = file.GetStringAttribute(g, "optimizer");
    if (type != optimizer->type()) {
      *error = where + ": optimizer state is for '" + type +
               "', the optimizer is '" + optimizer->type() + "'";
      return false;
    }
    const int64_t steps = file.GetIntAttribute(g, "steps");
    if (steps < 0) {
      *error =
          where + ": steps is " + std::to_string(steps) + " (must be >= 0)";
      return false;
    }
    const std::vector<std::pair<std::string, TensorT<T>*>> state =
        optimizer->StateTensors();
    std::vector<std::string> names;
    for (const auto& entry : state) names.push_back(entry.first);
    LoadOptions exact;
    if (!CheckTensorNames(file, g, "state", names,
                          std::string(optimizer->type()) + " optimizer", exact,
                          error)) {
      return false;
    }
    for (const auto& [name, tensor] : state) {
      if (!CheckStoredShape(file, where, Join(g, "state/" + name), name,
                            tensor->shape(), "optimizer", error)) {
        return false;
      }
    }
    for (const auto& [name, tensor] : state) {
      const Shape shape = tensor->shape();
      if (!ReadTensor(file, where, Join(g, "state/" + name), name, shape,
                      tensor, error, "optimizer")) {
        return false;
      }
    }
    optimizer->set_steps(steps);
    return true;
  } catch (const std::exception& e) {
    *error = e.what();
    return false;
  }
}

std::unique_ptr<Network> LoadModel(const std::string& path,
                                   const std::string& last_layer,
                                   std::string* error,
                                   ModelMetadata* metadata) {
  std::unique_ptr<HdfFile> file = OpenForReading(path, error);
  if (!file) return nullptr;
  try {
    ModelMetadata local;
    if (!ReadMetadataFromOpenFile(*file, metadata ? metadata : &local, error))
      return nullptr;
    return LoadNetwork<float>(*file, "/", error, last_layer);
  } catch (const std::exception& e) {
    *error = e.what();
    return nullptr;
  }
}

std::unique_ptr<Network> LoadModel(const std::string& path, std::string* error,
                                   ModelMetadata* metadata) {
  return LoadModel(path, "", error, metadata);
}

template <typename T>
bool LoadModelWeights(const std::string& path, NetworkT<T>* net,
                      std::string* error, const LoadOptions& options) {
  std::unique_ptr<HdfFile> file = OpenForReading(path, error);
  if (!file) return false;
  try {
    ModelMetadata metadata;
    if (!ReadMetadataFromOpenFile(*file, &metadata, error)) return false;
    return LoadNetworkWeights(*file, "/", net, error, options);
  } catch (const std::exception& e) {
    *error = e.what();
    return false;
  }
}

bool ReadModelMetadata(const std::string& path, ModelMetadata* metadata,
                       std::string* error) {
  std::unique_ptr<HdfFile> file = OpenForReading(path, error);
  if (!file) return false;
  try {
    return ReadMetadataFromOpenFile(*file, metadata, error);
  } catch (const std::exception& e) {
    *error = e.what();
    return false;
  }
}

#define POSEREG_INSTANTIATE_MODEL_FILE(T)                                    \
  template void SaveNetwork<T>(HdfFile&, const std::string&, NetworkT<T>&);  \
  template bool LoadNetworkWeights<T>(const HdfFile&, const std::string&,    \
                                      NetworkT<T>*, std::string*,            \
                                      const LoadOptions&);                   \
  template std::unique_ptr<NetworkT<T>> LoadNetwork<T>(                      \
      const HdfFile&, const std::string&, std::string*, const std::string&); \
  template bool SaveModel<T>(const std::string&, NetworkT<T>&,               \
                             const ModelMetadata&, std::string*);            \
  template bool LoadModelWeights<T>(const std::string&, NetworkT<T>*,        \
                                    std::string*, const LoadOptions&);       \
  template bool SaveOptimizerState<T>(HdfFile&, const std::string&,          \
                                      OptimizerT<T>&, std::string*);         \
  template bool LoadOptimizerState<T>(const HdfFile&, const std::string&,    \
                                      OptimizerT<T>*, std::string*);

POSEREG_INSTANTIATE_MODEL_FILE(float)
POSEREG_INSTANTIATE_MODEL_FILE(double)
#undef POSEREG_INSTANTIATE_MODEL_FILE

}  // namespace posereg::network
