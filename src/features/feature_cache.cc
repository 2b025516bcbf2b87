#include "src/features/feature_cache.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "src/util/atomic_file.h"

namespace posereg::features {
namespace {

using util::HdfFile;
using util::HdfType;

void WriteMetadataAttributes(HdfFile& file, const CacheMetadata& m) {
  file.SetAttribute("/", "format", std::string(kCacheFormat));
  file.SetAttribute("/", "version", kCacheVersion);
  file.SetAttribute("/", "model", m.model);
  file.SetAttribute("/", "layer", m.layer);
  file.SetAttribute("/", "input_size", int64_t{m.input_size});
  file.SetAttribute("/", "augmentation", m.augmentation);
  file.SetAttribute("/", "feature_dim", m.feature_dim);
}

void CreateDatasets(HdfFile& file, const CacheMetadata& m, int64_t chunk_rows) {
  file.CreateExtendable("/features",
                        m.float16 ? HdfType::kFloat16 : HdfType::kFloat32,
                        {m.feature_dim}, chunk_rows);
  file.CreateExtendable("/rotations", HdfType::kFloat64, {3, 3}, chunk_rows);
  file.CreateExtendable("/viewpoints", HdfType::kFloat64, {3}, chunk_rows);
  file.CreateExtendable("/class_ids", HdfType::kInt32, {}, chunk_rows);
  file.CreateExtendable("/source_index", HdfType::kInt32, {}, chunk_rows);
  file.CreateExtendableStrings("/sample_ids", chunk_rows);
  file.WriteStrings("/class_names", m.class_names);
  WriteMetadataAttributes(file, m);
  file.SetAttribute("/", "num_samples", int64_t{0});
  file.SetAttribute("/", "complete", int64_t{0});
}

[[noreturn]] void Invalid(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": " + what);
}

CacheMetadata ReadMetadataFrom(const HdfFile& file) {
  const std::string& path = file.path();
  if (!file.HasAttribute("/", "format") ||
      file.GetStringAttribute("/", "format") != kCacheFormat) {
    Invalid(path,
            "not a posereg feature cache (attribute format != "
            "\"posereg.features\")");
  }
  const int64_t version = file.GetIntAttribute("/", "version");
  if (version != kCacheVersion) {
    Invalid(path, "unsupported cache version " + std::to_string(version));
  }
  CacheMetadata m;
  m.model = file.GetStringAttribute("/", "model");
  m.layer = file.GetStringAttribute("/", "layer");
  m.input_size = static_cast<int>(file.GetIntAttribute("/", "input_size"));
  m.augmentation = file.GetStringAttribute("/", "augmentation");
  m.class_names = file.ReadStrings("/class_names");
  const std::vector<int64_t> shape = file.Shape("/features");
  if (shape.size() != 2) Invalid(path, "/features: expected rank 2 [N, D]");
  m.feature_dim = shape[1];
  hid_t d = H5Dopen2(file.id(), "/features", H5P_DEFAULT);
  hid_t t = H5Dget_type(d);
  m.float16 = H5Tget_size(t) == 2;
  H5Tclose(t);
  H5Dclose(d);
  return m;
}

bool SameRun(const CacheMetadata& a, const CacheMetadata& b) {
  return a.model == b.model && a.layer == b.layer &&
         a.input_size == b.input_size && a.augmentation == b.augmentation &&
         a.class_names == b.class_names && a.feature_dim == b.feature_dim &&
         a.float16 == b.float16;
}

}  // namespace

std::vector<int64_t> FeatureCache::IndicesOfClass(int32_t class_id) const {
  std::vector<int64_t> out;
  for (int64_t i = 0; i < num_samples; ++i) {
    if (class_ids[i] == class_id) out.push_back(i);
  }
  return out;
}

FeatureCacheWriter::FeatureCacheWriter(std::string path, CacheMetadata metadata,
                                       std::unique_ptr<HdfFile> file,
                                       int64_t num_samples)
    : path_(std::move(path)),
      metadata_(std::move(metadata)),
      file_(std::move(file)),
      num_samples_(num_samples) {}

std::unique_ptr<FeatureCacheWriter> FeatureCacheWriter::Create(
    const std::string& path, const CacheMetadata& metadata,
    int64_t chunk_rows) {
  if (metadata.feature_dim <= 0)
    throw std::runtime_error(path + ": feature_dim must be > 0");
  auto file =
      std::make_unique<HdfFile>(PartialPath(path), HdfFile::Mode::kCreate);
  CreateDatasets(*file, metadata, chunk_rows);
  file->Flush();
  return std::unique_ptr<FeatureCacheWriter>(
      new FeatureCacheWriter(path, metadata, std::move(file), 0));
}

std::unique_ptr<FeatureCacheWriter> FeatureCacheWriter::Resume(
    const std::string& path, const CacheMetadata& metadata) {
  const std::string partial = PartialPath(path);
  if (!util::FileExists(partial)) return nullptr;
  auto file = std::make_unique<HdfFile>(partial, HdfFile::Mode::kReadWrite);
  const CacheMetadata stored = ReadMetadataFrom(*file);
  if (!SameRun(stored, metadata)) {
    throw std::runtime_error(
        partial +
        ": partial cache from a run with different settings (model, layer, "
        "input size, augmentation or classes); delete it to start afresh");
  }
  // The committed row count is the attribute written after each append;
  // datasets may hold a few rows more if the process died mid-append.
  const int64_t n = file->GetIntAttribute("/", "num_samples");
  for (const char* name : {"/features", "/rotations", "/viewpoints",
                           "/class_ids", "/source_index", "/sample_ids"}) {
    if (file->Shape(name)[0] < n) {
      throw std::runtime_error(partial + ": " + name +
                               " has fewer rows than num_samples");
    }
    file->ResizeRows(name, n);
  }
  return std::unique_ptr<FeatureCacheWriter>(
      new FeatureCacheWriter(path, metadata, std::move(file), n));
}

void FeatureCacheWriter::Append(const std::vector<CacheSample>& samples,
                                const float* features) {
  const int64_t n = static_cast<int64_t>(samples.size());
  if (n == 0) return;
  std::vector<double> rotations(n * 9), viewpoints(n * 3);
  std::vector<int32_t> class_ids(n), source_index(n);
  std::vector<std::string> sample_ids(n);
  for (int64_t i = 0; i < n; ++i) {
    const CacheSample& s = samples[i];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c)
        rotations[i * 9 + r * 3 + c] = s.rotation(r, c);
      viewpoints[i * 3 + r] = s.viewpoint[r];
    }
    class_ids[i] = s.class_id;
    source_index[i] = s.source_index;
    sample_ids[i] = s.sample_id;
  }
  file_->AppendRows("/features", n, features, HdfType::kFloat32);
  file_->AppendRows("/rotations", n, rotations.data(), HdfType::kFloat64);
  file_->AppendRows("/viewpoints", n, viewpoints.data(), HdfType::kFloat64);
  file_->AppendRows("/class_ids", n, class_ids.data(), HdfType::kInt32);
  file_->AppendRows("/source_index", n, source_index.data(), HdfType::kInt32);
  file_->AppendStrings("/sample_ids", sample_ids);
  num_samples_ += n;
  file_->SetAttribute("/", "num_samples", num_samples_);
  file_->Flush();
}

void FeatureCacheWriter::Finish() {
  file_->SetAttribute("/", "complete", int64_t{1});
  file_->Flush();
  file_.reset();
  std::string error;
  if (!util::CommitTemporary(PartialPath(path_), path_, &error))
    throw std::runtime_error(error);
}

CacheMetadata ReadCacheMetadata(const std::string& path) {
  HdfFile file(path, HdfFile::Mode::kRead);
  return ReadMetadataFrom(file);
}

FeatureCache ReadFeatureCache(const std::string& path) {
  try {
    HdfFile file(path, HdfFile::Mode::kRead);
    FeatureCache cache;
    cache.metadata = ReadMetadataFrom(file);
    if (!file.HasAttribute("/", "complete") ||
        file.GetIntAttribute("/", "complete") != 1) {
      Invalid(path, "cache is not complete (an interrupted run?)");
    }
    std::vector<int64_t> shape;
    cache.features = file.ReadFloat("/features", &shape);
    cache.num_samples = shape[0];
    const int64_t n = cache.num_samples;
    auto check_rows = [&](const char* name,
                          const std::vector<int64_t>& expected_tail) {
      std::vector<int64_t> s = file.Shape(name);
      std::vector<int64_t> expected = {n};
      expected.insert(expected.end(), expected_tail.begin(),
                      expected_tail.end());
      if (s != expected) {
        std::string got;
        for (int64_t v : s)
          got += (got.empty() ? "" : ", ") + std::to_string(v);
        Invalid(path, std::string(name) + ": shape [" + got +
                          "] does not match " + std::to_string(n) + " samples");
      }
    };
    check_rows("/rotations", {3, 3});
    check_rows("/viewpoints", {3});
    check_rows("/class_ids", {});
    check_rows("/source_index", {});
    check_rows("/sample_ids", {});
    const std::vector<double> rot = file.ReadDouble("/rotations", nullptr);
    const std::vector<double> vp = file.ReadDouble("/viewpoints", nullptr);
    cache.class_ids = file.ReadInt32("/class_ids", nullptr);
    cache.source_index = file.ReadInt32("/source_index", nullptr);
    cache.sample_ids = file.ReadStrings("/sample_ids");
    cache.rotations.resize(n);
    cache.viewpoints.resize(n);
    const int32_t num_classes =
        static_cast<int32_t>(cache.metadata.class_names.size());
    for (int64_t i = 0; i < n; ++i) {
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c)
          cache.rotations[i](r, c) = rot[i * 9 + r * 3 + c];
        cache.viewpoints[i][r] = vp[i * 3 + r];
      }
      const Eigen::Matrix3d& R = cache.rotations[i];
      if (!R.allFinite() ||
          (R.transpose() * R - Eigen::Matrix3d::Identity()).norm() > 1e-6 ||
          std::abs(R.determinant() - 1) > 1e-6) {
        Invalid(path, "/rotations[" + std::to_string(i) +
                          "] is not a rotation matrix");
      }
      if (cache.class_ids[i] < 0 || cache.class_ids[i] >= num_classes) {
        Invalid(path, "/class_ids[" + std::to_string(i) +
                          "] = " + std::to_string(cache.class_ids[i]) +
                          " outside /class_names (" +
                          std::to_string(num_classes) + " classes)");
      }
    }
    for (size_t i = 0; i < cache.features.size(); ++i) {
      if (!std::isfinite(cache.features[i])) {
        Invalid(path,
                "/features[" + std::to_string(i / cache.metadata.feature_dim) +
                    ", " + std::to_string(i % cache.metadata.feature_dim) +
                    "] is not finite");
      }
    }
    return cache;
  } catch (const util::HdfError& e) {
    throw std::runtime_error(e.what());
  }
}

namespace {

// Reads rows [begin, begin + count) of dataset `name` (rank >= 1) as
// `memory_type` into out (count * prod(shape[1:]) elements).
void ReadRowBlock(const HdfFile& file, const std::string& name, int64_t begin,
                  int64_t count, hid_t memory_type, void* out) {
  const std::vector<int64_t> shape = file.Shape(name);
  if (shape.empty() || begin < 0 || count < 0 || begin + count > shape[0]) {
    throw util::HdfError(
        file.path() + ": " + name + ": rows [" + std::to_string(begin) + ", " +
        std::to_string(begin + count) + ") outside the dataset's " +
        std::to_string(shape.empty() ? 0 : shape[0]) + " rows");
  }
  if (count == 0) return;
  util::HdfHandle d(H5Dopen2(file.id(), name.c_str(), H5P_DEFAULT), H5Dclose);
  if (!d.valid())
    throw util::HdfError(file.path() + ": " + name + ": cannot open dataset");
  util::HdfHandle space(H5Dget_space(d.get()), H5Sclose);
  std::vector<hsize_t> start(shape.size(), 0),
      block(shape.begin(), shape.end());
  start[0] = static_cast<hsize_t>(begin);
  block[0] = static_cast<hsize_t>(count);
  H5Sselect_hyperslab(space.get(), H5S_SELECT_SET, start.data(), nullptr,
                      block.data(), nullptr);
  util::HdfHandle memory(
      H5Screate_simple(static_cast<int>(block.size()), block.data(), nullptr),
      H5Sclose);
  if (H5Dread(d.get(), memory_type, memory.get(), space.get(), H5P_DEFAULT,
              out) < 0) {
    throw util::HdfError(file.path() + ": " + name +
                         ": cannot read rows (corrupt or truncated)");
  }
}

void ReadStringRowBlock(const HdfFile& file, const std::string& name,
                        int64_t begin, int64_t count,
                        std::vector<std::string>* out) {
  out->assign(count, std::string());
  if (count == 0) return;
  util::HdfHandle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type.get(), H5T_VARIABLE);
  H5Tset_cset(type.get(), H5T_CSET_UTF8);
  std::vector<char*> pointers(count, nullptr);
  ReadRowBlock(file, name, begin, count, type.get(), pointers.data());
  for (int64_t i = 0; i < count; ++i) {
    if (pointers[i]) (*out)[i] = pointers[i];
  }
  const hsize_t n = static_cast<hsize_t>(count);
  util::HdfHandle memory(H5Screate_simple(1, &n, nullptr), H5Sclose);
  H5Dvlen_reclaim(type.get(), memory.get(), H5P_DEFAULT, pointers.data());
}

}  // namespace

void ReadCacheRows(const HdfFile& file, int64_t begin, int64_t count,
                   std::vector<CacheSample>* samples,
                   std::vector<float>* features) {
  const std::vector<int64_t> feature_shape = file.Shape("/features");
  if (feature_shape.size() != 2) {
    throw util::HdfError(file.path() + ": /features: expected rank 2 [N, D]");
  }
  features->resize(count * feature_shape[1]);
  if (count > 0)
    file.ReadRowsFloat("/features", begin, count, features->data());
  std::vector<double> rotations(count * 9), viewpoints(count * 3);
  std::vector<int32_t> class_ids(count), source_index(count);
  std::vector<std::string> sample_ids;
  ReadRowBlock(file, "/rotations", begin, count, H5T_NATIVE_DOUBLE,
               rotations.data());
  ReadRowBlock(file, "/viewpoints", begin, count, H5T_NATIVE_DOUBLE,
               viewpoints.data());
  ReadRowBlock(file, "/class_ids", begin, count, H5T_NATIVE_INT32,
               class_ids.data());
  ReadRowBlock(file, "/source_index", begin, count, H5T_NATIVE_INT32,
               source_index.data());
  ReadStringRowBlock(file, "/sample_ids", begin, count, &sample_ids);
  samples->resize(count);
  for (int64_t i = 0; i < count; ++i) {
    CacheSample& s = (*samples)[i];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c)
        s.rotation(r, c) = rotations[i * 9 + r * 3 + c];
      s.viewpoint[r] = viewpoints[i * 3 + r];
    }
    s.class_id = class_ids[i];
    s.source_index = source_index[i];
    s.sample_id = std::move(sample_ids[i]);
  }
}

FeatureCache ConcatenateCaches(const std::vector<std::string>& names,
                               std::vector<FeatureCache> caches) {
  if (caches.empty() || names.size() != caches.size()) {
    throw std::runtime_error("ConcatenateCaches: need one name per cache");
  }
  if (caches.size() == 1) return std::move(caches[0]);
  FeatureCache out;
  out.metadata = caches[0].metadata;
  out.metadata.class_names.clear();
  nlohmann::json augmentation = nlohmann::json::array();
  std::map<std::string, int32_t> class_index;
  int32_t source_offset = 0;
  const CacheMetadata first = caches[0].metadata;  // parts are released below
  for (size_t k = 0; k < caches.size(); ++k) {
    FeatureCache& part = caches[k];
    const CacheMetadata& m = part.metadata;
    auto mismatch = [&](const std::string& what, const std::string& a,
                        const std::string& b) {
      return std::runtime_error(names[0] + " and " + names[k] + ": " + what +
                                " differs (" + a + " vs " + b +
                                "); only caches of the same features can be "
                                "trained on together");
    };
    if (m.layer != first.layer) throw mismatch("layer", first.layer, m.layer);
    if (m.feature_dim != first.feature_dim) {
      throw mismatch("feature dimension", std::to_string(first.feature_dim),
                     std::to_string(m.feature_dim));
    }
    if (m.input_size != first.input_size) {
      throw mismatch("network input size", std::to_string(first.input_size),
                     std::to_string(m.input_size));
    }
    augmentation.push_back(m.augmentation);
    std::vector<int32_t> remap(m.class_names.size());
    for (size_t c = 0; c < m.class_names.size(); ++c) {
      auto [it, inserted] = class_index.emplace(
          m.class_names[c], static_cast<int32_t>(class_index.size()));
      if (inserted) out.metadata.class_names.push_back(m.class_names[c]);
      remap[c] = it->second;
    }
    int32_t max_source = -1;
    for (int64_t i = 0; i < part.num_samples; ++i) {
      out.class_ids.push_back(remap[part.class_ids[i]]);
      out.source_index.push_back(part.source_index[i] + source_offset);
      max_source = std::max(max_source, part.source_index[i]);
    }
    source_offset += max_source + 1;
    out.features.insert(out.features.end(), part.features.begin(),
                        part.features.end());
    out.rotations.insert(out.rotations.end(), part.rotations.begin(),
                         part.rotations.end());
    out.viewpoints.insert(out.viewpoints.end(), part.viewpoints.begin(),
                          part.viewpoints.end());
    for (std::string& id : part.sample_ids)
      out.sample_ids.push_back(std::move(id));
    out.num_samples += part.num_samples;
    part = FeatureCache();  // release the part's memory as we go
  }
  out.metadata.augmentation = augmentation.dump();
  return out;
}

void WriteFeatureCache(const std::string& path, const FeatureCache& cache) {
  CacheMetadata m = cache.metadata;
  if (m.feature_dim <= 0 && cache.num_samples > 0) {
    m.feature_dim =
        static_cast<int64_t>(cache.features.size()) / cache.num_samples;
  }
  std::remove(FeatureCacheWriter::PartialPath(path).c_str());
  auto writer = FeatureCacheWriter::Create(path, m, 1024);
  std::vector<CacheSample> samples(cache.num_samples);
  for (int64_t i = 0; i < cache.num_samples; ++i) {
    samples[i].rotation = cache.rotations[i];
    samples[i].viewpoint = cache.viewpoints[i];
    samples[i].class_id = cache.class_ids[i];
    samples[i].sample_id = cache.sample_ids[i];
    samples[i].source_index = cache.source_index[i];
  }
  writer->Append(samples, cache.features.data());
  writer->Finish();
}

}  // namespace posereg::features
