#include "src/data/dataset.h"

#include <algorithm>
#include <filesystem>
#include <set>
#include <sstream>
#include <system_error>
#include <tuple>
#include <unordered_map>
#include <utility>

#include "src/so3/distance.h"
#include "src/so3/pascal3d_camera.h"

namespace posereg::data {
namespace {

namespace fs = std::filesystem;

std::string JoinPath(const std::string& a, const std::string& b) {
  if (a.empty()) return b;
  return a.back() == '/' ? a + b : a + "/" + b;
}

bool IsDirectory(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec);
}

bool IsFile(const std::string& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

// Sorted regular files of `dir` whose name ends with `extension`.
std::vector<std::string> ListFiles(const std::string& dir,
                                   const std::string& extension) {
  std::vector<std::string> files;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end;
       it.increment(ec)) {
    std::error_code type_ec;
    if (!it->is_regular_file(type_ec)) continue;
    const std::string name = it->path().filename().string();
    if (name.size() > extension.size() &&
        name.compare(name.size() - extension.size(), extension.size(),
                     extension) == 0) {
      files.push_back(it->path().string());
    }
  }
  std::sort(files.begin(), files.end());
  return files;
}

std::string FileStem(const std::string& path) {
  return fs::path(path).stem().string();
}

// One annotation directory Annotations/<cls>_<source>.
struct AnnotationDir {
  int class_id;
  std::string class_name;
  std::string source;
  std::string path;
  std::vector<int> records;  // indices into Dataset::records
};

// An image-set list and where it came from.
struct IdList {
  std::set<std::string> ids;
  std::string path;
};

void AddImplicitSplits(Dataset* dataset) {
  std::vector<int> all(dataset->records.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  dataset->splits["all"] = all;
  for (size_t i = 0; i < dataset->records.size(); ++i) {
    const std::string& source = dataset->records[i].source;
    if (!source.empty()) {
      dataset->splits[source].push_back(static_cast<int>(i));
    }
  }
}

bool LoadCombined(const std::string& root, Dataset* dataset,
                  std::string* error) {
  const std::string records_path = JoinPath(root, "voc12val_records.mat");
  std::vector<Record> records;
  if (!ReadRecordsFile(records_path, "voc12val_records", &records, error,
                       &dataset->reader_notes)) {
    return false;
  }
  const std::string csv_path = JoinPath(root, "voc12val_easy_poses.csv");
  SkipCounter notes = dataset->reader_notes;
  *dataset = DatasetFromRecords(std::move(records), "pascal_val");
  dataset->root = root;
  dataset->reader_notes = notes;
  dataset->split_sources["pascal_val"] = records_path;
  if (IsFile(csv_path)) {
    std::vector<EasyPoseRow> rows;
    if (!ReadEasyPosesCsv(csv_path, &rows, error) ||
        !AttachEasyPoses(rows, dataset, error)) {
      return false;
    }
    dataset->split_sources["pascal_val"] += " (poses: " + csv_path + ")";
  }
  return true;
}

}  // namespace

Dataset DatasetFromRecords(std::vector<Record> records,
                           const std::string& split_name) {
  Dataset dataset;
  dataset.records = std::move(records);
  dataset.record_class.assign(dataset.records.size(), -1);
  for (Record& record : dataset.records) {
    if (record.source.empty()) record.source = "pascal";
  }
  std::vector<int> all(dataset.records.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  dataset.splits[split_name] = all;
  AddImplicitSplits(&dataset);
  return dataset;
}

bool AttachEasyPoses(const std::vector<EasyPoseRow>& rows, Dataset* dataset,
                     std::string* error) {
  std::unordered_map<std::string, std::vector<int>> by_id;
  for (size_t i = 0; i < dataset->records.size(); ++i) {
    by_id[dataset->records[i].image_id].push_back(static_cast<int>(i));
  }
  for (size_t r = 0; r < rows.size(); ++r) {
    const EasyPoseRow& row = rows[r];
    const std::string where = "pose row " + std::to_string(r + 1) + " (" +
                              row.class_name + " " + row.image_id + " object " +
                              std::to_string(row.object_index) + "): ";
    auto it = by_id.find(row.image_id);
    if (it == by_id.end()) {
      *error = where + "no record with that image id";
      return false;
    }
    bool attached = false;
    for (int record_index : it->second) {
      Record& record = dataset->records[record_index];
      const int cls = dataset->record_class[record_index];
      if (cls >= 0 && Pascal3dClasses()[cls] != row.class_name) continue;
      if (row.object_index < 1 ||
          row.object_index > static_cast<int>(record.objects.size())) {
        *error = where + "the record has " +
                 std::to_string(record.objects.size()) + " objects";
        return false;
      }
      Object& object = record.objects[row.object_index - 1];
      if (object.class_name != row.class_name) {
        *error = where + "the object's class is '" + object.class_name + "'";
        return false;
      }
      object.viewpoint = EasyPoseViewpoint(row);
      attached = true;
    }
    if (!attached) {
      *error = where + "no record of that class";
      return false;
    }
  }
  return true;
}

bool LoadDataset(const std::string& root, const DatasetOptions& options,
                 Dataset* dataset, std::string* error) {
  *dataset = Dataset();
  if (!IsDirectory(root)) {
    *error = "dataset directory '" + root + "' does not exist";
    return false;
  }
  const std::string annotations = JoinPath(root, "Annotations");
  if (!IsDirectory(annotations)) {
    if (IsFile(JoinPath(root, "voc12val_records.mat"))) {
      return LoadCombined(root, dataset, error);
    }
    *error = "'" + root +
             "' has neither an Annotations/ directory nor voc12val_records.mat";
    return false;
  }
  dataset->root = root;
  dataset->images_root = root;

  std::set<std::string> wanted_classes(options.classes.begin(),
                                       options.classes.end());
  for (const auto& name : wanted_classes) {
    if (Pascal3dClassId(name) < 0) {
      *error = "unknown class '" + name + "'";
      return false;
    }
  }
  const std::set<std::string> wanted_sources(options.sources.begin(),
                                             options.sources.end());

  // Annotations/<cls>_<source>, sorted by name.
  std::vector<AnnotationDir> dirs;
  {
    std::vector<std::string> names;
    std::error_code ec;
    for (fs::directory_iterator it(annotations, ec), end; !ec && it != end;
         it.increment(ec)) {
      std::error_code type_ec;
      if (it->is_directory(type_ec)) {
        names.push_back(it->path().filename().string());
      }
    }
    std::sort(names.begin(), names.end());
    for (const std::string& name : names) {
      const size_t underscore = name.find('_');
      if (underscore == std::string::npos) continue;
      const std::string cls = name.substr(0, underscore);
      const std::string source = name.substr(underscore + 1);
      const int class_id = Pascal3dClassId(cls);
      if (class_id < 0 || source.empty() ||
          source.find('_') != std::string::npos) {
        continue;
      }
      if (!wanted_classes.empty() && !wanted_classes.count(cls)) continue;
      if (!wanted_sources.empty() && !wanted_sources.count(source)) continue;
      dirs.push_back({class_id, cls, source, JoinPath(annotations, name), {}});
    }
  }
  if (dirs.empty()) {
    *error = annotations + " has no <class>_<source> directories" +
             (options.classes.empty() && options.sources.empty()
                  ? ""
                  : " for the selected classes/sources");
    return false;
  }

  for (AnnotationDir& dir : dirs) {
    std::vector<std::string> files = ListFiles(dir.path, ".mat");
    if (options.max_records_per_dir > 0 &&
        files.size() > options.max_records_per_dir) {
      files.resize(options.max_records_per_dir);
    }
    for (const std::string& file : files) {
      Record record;
      std::string read_error;
      if (!ReadRecordFile(file, &record, &read_error, &dataset->reader_notes)) {
        if (options.fail_on_bad_file) {
          *error = read_error;
          return false;
        }
        dataset->skipped_files.Add("unreadable annotation file", read_error);
        continue;
      }
      record.source = dir.source;
      dir.records.push_back(static_cast<int>(dataset->records.size()));
      dataset->records.push_back(std::move(record));
      dataset->record_class.push_back(dir.class_id);
    }
  }

  // Image-set lists, by precedence: Image_sets/<cls>_<source>_<set>.txt,
  // Image_sets/<source>_<set>.txt, and for pascal the VOC2012 lists
  // PASCAL/VOCdevkit/VOC2012/ImageSets/Main/<set>.txt.
  std::map<std::tuple<std::string, std::string, std::string>, IdList> lists;
  auto add_list = [&](const std::string& cls, const std::string& source,
                      const std::string& set, const std::string& path) {
    auto key = std::make_tuple(cls, source, set);
    if (lists.count(key)) return true;
    std::vector<std::string> ids;
    if (!ReadImageSet(path, &ids, error)) return false;
    IdList& list = lists[key];
    list.ids.insert(ids.begin(), ids.end());
    list.path = path;
    return true;
  };
  for (const std::string& path :
       ListFiles(JoinPath(root, "Image_sets"), ".txt")) {
    const std::string stem = FileStem(path);
    const size_t last = stem.find_last_of('_');
    if (last == std::string::npos || last + 1 == stem.size()) continue;
    const std::string set = stem.substr(last + 1);
    std::string head = stem.substr(0, last);
    std::string cls;
    const size_t first = head.find('_');
    if (first != std::string::npos &&
        Pascal3dClassId(head.substr(0, first)) >= 0) {
      cls = head.substr(0, first);
      head = head.substr(first + 1);
    }
    if (head.empty() || head.find('_') != std::string::npos) continue;
    if (!add_list(cls, head, set, path)) return false;
  }
  const std::string voc_main =
      JoinPath(root, "PASCAL/VOCdevkit/VOC2012/ImageSets/Main");
  for (const std::string& path : ListFiles(voc_main, ".txt")) {
    const std::string set = FileStem(path);
    if (set.find('_') != std::string::npos) continue;  // class lists
    if (!add_list("", "pascal", set, path)) return false;
  }

  std::set<std::pair<std::string, std::string>> source_sets;
  for (const auto& entry : lists) {
    source_sets.insert({std::get<1>(entry.first), std::get<2>(entry.first)});
  }
  for (const auto& [source, set] : source_sets) {
    const std::string split = source + "_" + set;
    std::set<std::string> used;
    std::vector<int>& members = dataset->splits[split];
    for (const AnnotationDir& dir : dirs) {
      if (dir.source != source) continue;
      const IdList* list = nullptr;
      auto per_class = lists.find({dir.class_name, source, set});
      auto per_source = lists.find({"", source, set});
      if (per_class != lists.end()) {
        list = &per_class->second;
      } else if (per_source != lists.end()) {
        list = &per_source->second;
      }
      if (list == nullptr) continue;
      used.insert(list->path);
      for (int index : dir.records) {
        if (list->ids.count(dataset->records[index].image_id)) {
          members.push_back(index);
        }
      }
    }
    std::sort(members.begin(), members.end());
    std::string sources;
    for (const auto& path : used)
      sources += (sources.empty() ? "" : ", ") + path;
    dataset->split_sources[split] = sources;
  }
  AddImplicitSplits(dataset);
  return true;
}

std::vector<std::string> AvailableSplits(const Dataset& dataset) {
  std::vector<std::string> names;
  for (const auto& entry : dataset.splits) names.push_back(entry.first);
  return names;
}

bool ResolveSplit(const Dataset& dataset, const std::string& expression,
                  std::vector<int>* record_indices, std::string* error) {
  record_indices->clear();
  std::set<int> members;
  std::stringstream parts(expression);
  std::string name;
  bool any = false;
  while (std::getline(parts, name, '+')) {
    if (name.empty()) continue;
    any = true;
    auto it = dataset.splits.find(name);
    if (it == dataset.splits.end()) {
      std::string available;
      for (const auto& n : AvailableSplits(dataset)) {
        available += (available.empty() ? "" : ", ") + n;
      }
      *error = "unknown split '" + name + "'" +
               (dataset.root.empty() ? "" : " in " + dataset.root) +
               " (available: " + available + ")";
      return false;
    }
    members.insert(it->second.begin(), it->second.end());
  }
  if (!any) {
    *error = "empty split expression '" + expression + "'";
    return false;
  }
  record_indices->assign(members.begin(), members.end());
  return true;
}

// ------------------------------------------------------------ viewpoints

ResolvedView ResolveViewpoint(const Viewpoint& viewpoint) {
  ResolvedView view;
  if (viewpoint.has_fine && viewpoint.distance != 0) {
    view.source = ViewSource::kFine;
    view.azimuth = viewpoint.azimuth;
    view.elevation = viewpoint.elevation;
    view.theta = viewpoint.theta;
  } else if (viewpoint.has_coarse) {
    view.source = ViewSource::kCoarse;
    view.azimuth = viewpoint.azimuth_coarse;
    view.elevation = viewpoint.elevation_coarse;
    view.theta = 0;
  }
  return view;
}

Eigen::Matrix3d ViewRotation(const ResolvedView& view) {
  return so3::ViewpointToRotation(so3::DegToRad(view.azimuth),
                                  so3::DegToRad(view.elevation),
                                  so3::DegToRad(view.theta));
}

// ---------------------------------------------------------------- samples

SampleFilter VkTestFilter() {
  SampleFilter filter;
  filter.splits = {"pascal_val"};
  filter.require_viewpoint = true;
  filter.allow_coarse_fallback = true;
  filter.exclude_difficult = true;
  filter.exclude_truncated = true;
  filter.exclude_occluded = true;
  filter.exclude_all_zero_angles = true;
  return filter;
}

SampleFilter PaperTrainFilter() {
  SampleFilter filter;
  filter.splits = {"pascal_train", "imagenet_train", "imagenet_val"};
  filter.require_viewpoint = true;
  filter.allow_coarse_fallback = true;
  filter.exclude_truncated = true;
  filter.exclude_occluded = true;
  return filter;
}

bool SampleFilterByName(const std::string& name, SampleFilter* filter) {
  if (name == "viewpoint") {
    *filter = SampleFilter();
  } else if (name == "paper") {
    *filter = PaperTrainFilter();
  } else if (name == "vk") {
    *filter = VkTestFilter();
  } else {
    return false;
  }
  return true;
}

bool ListSamples(const Dataset& dataset, const SampleFilter& filter,
                 std::vector<ObjectSample>* samples, std::string* error,
                 SkipCounter* skipped, bool drop_missing_splits) {
  samples->clear();
  std::vector<int> records;
  if (filter.splits.empty()) {
    records.resize(dataset.records.size());
    for (size_t i = 0; i < records.size(); ++i)
      records[i] = static_cast<int>(i);
  } else {
    std::set<int> members;
    for (const std::string& split : filter.splits) {
      std::vector<int> indices;
      if (!ResolveSplit(dataset, split, &indices, error)) {
        if (!drop_missing_splits) return false;
        if (skipped) skipped->Add("split not in the dataset", split);
        continue;
      }
      members.insert(indices.begin(), indices.end());
    }
    records.assign(members.begin(), members.end());
  }
  std::vector<bool> class_wanted(Pascal3dClasses().size(),
                                 filter.class_ids.empty());
  for (int id : filter.class_ids) {
    if (id >= 0 && id < static_cast<int>(class_wanted.size())) {
      class_wanted[id] = true;
    }
  }
  auto skip = [&](const char* reason, const Record& record, size_t k) {
    if (skipped) {
      skipped->Add(reason,
                   record.image_id + " object " + std::to_string(k + 1));
    }
  };
  for (int r : records) {
    const Record& record = dataset.records[r];
    const int record_class = r < static_cast<int>(dataset.record_class.size())
                                 ? dataset.record_class[r]
                                 : -1;
    for (size_t k = 0; k < record.objects.size(); ++k) {
      const Object& object = record.objects[k];
      const int class_id = Pascal3dClassId(object.class_name);
      if (class_id < 0) continue;  // person, dog, ...: not PASCAL3D+
      if (record_class >= 0 && class_id != record_class) continue;
      if (!class_wanted[class_id]) continue;
      if (filter.exclude_difficult && object.difficult) {
        skip("difficult", record, k);
        continue;
      }
      if (filter.exclude_truncated && object.truncated) {
        skip("truncated", record, k);
        continue;
      }
      if (filter.exclude_occluded && object.occluded) {
        skip("occluded", record, k);
        continue;
      }
      ResolvedView view;
      if (object.viewpoint) {
        const Viewpoint& vp = *object.viewpoint;
        if (filter.exclude_all_zero_angles &&
            (!vp.has_fine ||
             (vp.azimuth == 0 && vp.elevation == 0 && vp.theta == 0))) {
          skip("all-zero or missing fine angles", record, k);
          continue;
        }
        view = ResolveViewpoint(vp);
        if (view.source == ViewSource::kCoarse &&
            !filter.allow_coarse_fallback) {
          skip("coarse-only viewpoint", record, k);
          continue;
        }
        if (view.source == ViewSource::kNone && filter.require_viewpoint) {
          skip("viewpoint without usable angles", record, k);
          continue;
        }
      } else if (filter.require_viewpoint) {
        skip("no viewpoint", record, k);
        continue;
      }
      ObjectSample sample;
      if (dataset.images_root.empty()) {
        sample.image_path = record.filename;
      } else if (record_class >= 0) {
        sample.image_path =
            JoinPath(dataset.images_root,
                     "Images/" + std::string(Pascal3dClasses()[record_class]) +
                         "_" + record.source + "/" + record.filename);
      } else {
        sample.image_path = JoinPath(dataset.images_root, record.filename);
      }
      sample.image_id = record.image_id;
      sample.record_index = r;
      sample.object_index = static_cast<int>(k);
      sample.class_id = class_id;
      sample.bbox = object.bbox;
      if (object.viewpoint) sample.viewpoint = *object.viewpoint;
      sample.view = view;
      if (view.source != ViewSource::kNone) {
        sample.rotation = ViewRotation(view);
      }
      sample.cad_index = object.cad_index;
      sample.truncated = object.truncated;
      sample.occluded = object.occluded;
      sample.difficult = object.difficult;
      sample.source = record.source;
      sample.sample_id = record.image_id + "_" + std::to_string(k + 1);
      samples->push_back(std::move(sample));
    }
  }
  return true;
}

std::vector<ObjectSample> ListSamples(const Dataset& dataset,
                                      const SampleFilter& filter,
                                      SkipCounter* skipped) {
  std::vector<ObjectSample> samples;
  std::string error;
  if (!ListSamples(dataset, filter, &samples, &error, skipped,
                   /*drop_missing_splits=*/true)) {
    samples.clear();
  }
  return samples;
}

}  // namespace posereg::data
