#include "src/render/dataset_generator.h"

#include <omp.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>

#include "src/data/pascal3d_writer.h"
#include "src/render/dataset_readback.h"
#include "src/render/procedural_cad.h"
#include "src/util/atomic_file.h"
#include "src/util/options_fingerprint.h"
#include "src/util/progress.h"

namespace posereg::render {
namespace {

uint64_t HashString(const std::string& s) {
  uint64_t h = 1469598103934665603ull;  // FNV-1a
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

bool ValidName(const std::string& s) {
  if (s.empty()) return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-'))
      return false;
  }
  return true;
}

bool EncodeAndWrite(const std::string& path, const std::string& ext,
                    const cv::Mat& image, int jpeg_quality,
                    std::string* error) {
  std::vector<uchar> bytes;
  std::vector<int> params;
  if (ext == ".jpg") params = {cv::IMWRITE_JPEG_QUALITY, jpeg_quality};
  if (ext == ".png") params = {cv::IMWRITE_PNG_COMPRESSION, 3};
  if (!cv::imencode(ext, image, bytes, params)) {
    *error = "cannot encode " + path;
    return false;
  }
  return util::WriteFileAtomically(
      path, std::string(bytes.begin(), bytes.end()), error);
}

// What an image of the set <source>_<split> is, given its class and index
// (each image depends only on those and these): every setting but the
// counts (images_per_class, classes), which a later run may raise to extend
// the set, and where and how the work runs.
nlohmann::json SetSettings(const RenderDatasetOptions& o) {
  const SynthOptions& s = o.synth;
  return {{"sampler", SamplerKindName(o.sampler)},
          {"pose_list", o.pose_list},
          {"seed", o.seed},
          {"backgrounds", o.backgrounds_dir},
          {"image_format", o.image_format},
          {"jpeg_quality", o.jpeg_quality},
          {"write_masks", o.write_masks},
          {"width", s.width},
          {"height", s.height},
          {"supersample", s.supersample},
          {"viewport", s.viewport},
          {"fill_min", s.fill_min},
          {"fill_max", s.fill_max},
          {"centre_jitter", s.centre_jitter},
          {"truncation_probability", s.truncation_probability},
          {"occlusion_probability", s.occlusion_probability},
          {"occlusion_flag_fraction", s.occlusion_flag_fraction},
          {"noise_sigma", s.noise_sigma}};
}

// Checks or writes render_info.json so that images added later refer to
// the same CAD models, and so that a run resuming a set (skipping the
// images it finds) renders the missing ones as the present ones were
// rendered: the settings of each set are kept under "sets" (directories
// from before they were kept get their entry now, unchecked).
bool CheckRenderInfo(const RenderDatasetOptions& o, std::string* error) {
  const std::string path = o.out_dir + "/render_info.json";
  nlohmann::json info = {{"generator", "posereg render"},
                         {"cad_seed", o.cad_seed},
                         {"cad_per_class", o.cad_per_class},
                         {"sets", nlohmann::json::object()}};
  const std::string set = o.source + "_" + o.split;
  const nlohmann::json settings = SetSettings(o);
  std::string existing;
  const bool exists = util::ReadFile(path, &existing);
  nlohmann::json old =
      exists ? nlohmann::json::parse(existing, nullptr, false) : nullptr;
  // overwrite re-renders this set: the other sets' entries stay.
  if (o.overwrite && old.is_object() && old.contains("sets") &&
      old["sets"].is_object()) {
    info["sets"] = old["sets"];
  }
  if (!o.overwrite && exists) {
    if (old.is_discarded() || !old.contains("cad_seed") ||
        !old.contains("cad_per_class")) {
      *error = path + ": not a posereg render_info.json (use overwrite)";
      return false;
    }
    if (old["cad_seed"].get<uint64_t>() != o.cad_seed ||
        old["cad_per_class"].get<int>() != o.cad_per_class) {
      *error = path + ": field cad_seed/cad_per_class: directory holds " +
               old["cad_seed"].dump() + "/" + old["cad_per_class"].dump() +
               ", this run asks for " + std::to_string(o.cad_seed) + "/" +
               std::to_string(o.cad_per_class) +
               " (CAD indices would not match; use the same values or "
               "overwrite)";
      return false;
    }
    if (old.contains("sets") && old["sets"].is_object())
      info["sets"] = old["sets"];
    if (info["sets"].contains(set)) {
      const std::string difference =
          util::FirstDifference(info["sets"][set], settings);
      if (!difference.empty()) {
        *error = path + ": set " + set + " was rendered with other settings (" +
                 difference +
                 "); its present images would be kept: use the same "
                 "settings, another --out or --split, or overwrite";
        return false;
      }
      return true;
    }
  }
  info["sets"][set] = settings;
  return util::WriteFileAtomically(path, info.dump(2) + "\n", error);
}

}  // namespace

util::OptionError RenderDatasetOptions::Check() const {
  using Error = util::OptionError;
  if (out_dir.empty()) return Error{"out_dir", ": required"};
  for (int c : classes)
    if (c < 0 || c >= 12)
      return Error{"classes", ": unknown class id " + std::to_string(c)};
  if (pose_list.empty() &&
      (images_per_class < 1 || images_per_class > 10000000))
    return Error{"images_per_class",
                 ": must be >= 1, got " + std::to_string(images_per_class)};
  if (!ValidName(split))
    return Error{"split", ": must be letters, digits, '_' or '-', got \"" +
                              split + "\""};
  if (!ValidName(source))
    return Error{"source", ": must be letters, digits, '_' or '-', got \"" +
                               source + "\""};
  if (cad_per_class < 1 || cad_per_class > 99)
    return Error{"cad_per_class",
                 ": must be in [1, 99], got " + std::to_string(cad_per_class)};
  if (image_format != "jpg" && image_format != "png")
    return Error{"image_format",
                 ": must be jpg or png, got \"" + image_format + "\""};
  if (jpeg_quality < 1 || jpeg_quality > 100)
    return Error{"jpeg_quality", ": must be in [1, 100]"};
  // The synthesizer's settings by their names in SynthOptions
  // ("supersample must be ...").
  return synth.Check();
}

bool PlanRenderJobs(const RenderDatasetOptions& o, std::vector<RenderJob>* jobs,
                    std::string* error) {
  std::vector<int> classes = o.classes;
  if (classes.empty())
    for (int c = 0; c < 12; ++c) classes.push_back(c);
  const uint64_t split_hash = HashString(o.split);
  jobs->clear();
  char number[32];
  if (!o.pose_list.empty()) {
    std::vector<PoseListEntry> entries;
    if (!ReadPoseList(o.pose_list, &entries, error)) return false;
    const std::set<int> wanted(classes.begin(), classes.end());
    std::vector<int> per_class(12, 0);
    std::set<std::string> seen;
    for (size_t row = 0; row < entries.size(); ++row) {
      const PoseListEntry& e = entries[row];
      if (!wanted.count(e.class_id)) continue;
      RenderJob job;
      job.class_id = e.class_id;
      job.pose = e.pose;
      job.label_pose = e.pose;
      const int index = per_class[e.class_id]++;
      std::snprintf(number, sizeof(number), "%06d", index);
      // The source and class in the id keep ids (and so sample ids) unique
      // across the sources and classes of one dataset, as PASCAL3D+'s are
      // (VOC ids vs ImageNet synset prefixes); a VOC image of the pose list
      // may hold objects of several classes.
      job.id = o.split + "_" + o.source + "_" +
               data::Pascal3dClasses()[e.class_id] + "_" +
               (e.source_id.empty() ? number : e.source_id);
      if (!seen.insert(std::to_string(e.class_id) + job.id).second)
        job.id += std::string("_") + number;  // duplicate ids in the list
      job.sample_seed = util::DeriveSeed({o.seed, split_hash, 0x5A3Full,
                                          static_cast<uint64_t>(e.class_id),
                                          static_cast<uint64_t>(row)});
      jobs->push_back(job);
    }
    if (jobs->empty()) {
      *error = o.pose_list + ": no rows for the requested classes";
      return false;
    }
    return true;
  }
  for (int c : classes) {
    for (int k = 0; k < o.images_per_class; ++k) {
      RenderJob job;
      job.class_id = c;
      std::snprintf(number, sizeof(number), "%06d", k);
      job.id = o.split + "_" + o.source + "_" + data::Pascal3dClasses()[c] +
               "_" + number;
      util::Random pose_rng(util::DeriveSeed({o.seed, split_hash, 0x9053ull,
                                              static_cast<uint64_t>(c),
                                              static_cast<uint64_t>(k)}));
      job.pose = SamplePose(o.sampler, c, &pose_rng);
      job.label_pose = AnnotatedPose(c, job.pose);
      job.sample_seed = util::DeriveSeed({o.seed, split_hash, 0x5A3Full,
                                          static_cast<uint64_t>(c),
                                          static_cast<uint64_t>(k)});
      jobs->push_back(job);
    }
  }
  return true;
}

bool RenderDataset(const RenderDatasetOptions& o, RenderDatasetStats* stats,
                   std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  *stats = RenderDatasetStats();
  if (!util::OptionsValid(o.Check(), error)) return false;
  std::vector<RenderJob> jobs;
  if (!PlanRenderJobs(o, &jobs, error)) return false;
  BackgroundSource backgrounds;
  if (!o.backgrounds_dir.empty() &&
      !backgrounds.LoadPhotos(o.backgrounds_dir, error))
    return false;
  if (!util::MakeDirectories(o.out_dir, error)) return false;
  if (!CheckRenderInfo(o, error)) return false;

  const data::Pascal3dLayout layout{o.out_dir};
  std::set<int> used_classes;
  for (const auto& j : jobs) used_classes.insert(j.class_id);
  // CAD models of every class (all 12, so any later run finds them).
  std::vector<std::vector<Mesh>> cad(12);
  for (int c = 0; c < 12; ++c) {
    cad[c] = MakeCadSet(c, o.cad_per_class, o.cad_seed);
  }
  for (int c : used_classes) {
    const std::string cls = data::Pascal3dClasses()[c];
    std::vector<data::CadModel> models;
    for (const Mesh& m : cad[c]) models.push_back(m.ToCadModel());
    if (!util::MakeDirectories(o.out_dir + "/CAD/" + cls, error) ||
        !util::MakeDirectories(layout.AnnotationDir(cls, o.source), error) ||
        !util::MakeDirectories(layout.ImageDir(cls, o.source), error) ||
        !util::MakeDirectories(o.out_dir + "/Image_sets", error) ||
        (o.write_masks &&
         !util::MakeDirectories(o.out_dir + "/Masks/" + cls + "_" + o.source,
                                error)))
      return false;
    if (!data::WriteCadMat(layout.CadMatPath(cls), cls, models, error))
      return false;
    for (size_t k = 0; k < models.size(); ++k) {
      if (!data::WriteCadOff(layout.CadOffPath(cls, static_cast<int>(k) + 1),
                             models[k], error))
        return false;
    }
  }

  const Synthesizer synthesizer(std::move(cad), &backgrounds, o.synth);
  const std::string ext = "." + o.image_format;
  util::Progress::SetEnabled(o.show_progress);
  util::Progress progress("render", static_cast<int64_t>(jobs.size()));
  std::atomic<bool> failed{false};
  std::atomic<int64_t> rendered{0}, skipped{0};
  std::mutex error_mutex;
  const int threads = o.threads > 0 ? o.threads : omp_get_max_threads();
  const int cv_threads = cv::getNumThreads();
  cv::setNumThreads(1);  // parallel over images instead
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
  for (size_t j = 0; j < jobs.size(); ++j) {
    if (failed.load()) continue;
    const RenderJob& job = jobs[j];
    const std::string cls = data::Pascal3dClasses()[job.class_id];
    const std::string annotation = layout.AnnotationPath(cls, o.source, job.id);
    if (!o.overwrite && util::FileExists(annotation)) {
      ++skipped;
      progress.Add();
      continue;
    }
    const SynthSample sample =
        synthesizer.Render(job.class_id, job.pose, job.sample_seed);
    data::Record record;
    record.filename = job.id + ext;
    record.width = o.synth.width;
    record.height = o.synth.height;
    record.depth = 3;
    record.objects.push_back(sample.object);
    data::Viewpoint& viewpoint = *record.objects.back().viewpoint;
    viewpoint.azimuth = viewpoint.azimuth_coarse = job.label_pose.azimuth;
    viewpoint.elevation = viewpoint.elevation_coarse = job.label_pose.elevation;
    viewpoint.theta = job.label_pose.theta;
    std::string local_error;
    // The annotation is written last: its presence means the sample is
    // complete (that is what resuming checks).
    bool ok = EncodeAndWrite(layout.ImagePath(cls, o.source, record.filename),
                             ext, sample.image, o.jpeg_quality, &local_error);
    if (ok && o.write_masks) {
      ok = EncodeAndWrite(
          o.out_dir + "/Masks/" + cls + "_" + o.source + "/" + job.id + ".png",
          ".png", sample.mask, 0, &local_error);
    }
    if (ok) ok = data::WriteRecordMat(annotation, record, &local_error);
    if (!ok) {
      std::lock_guard<std::mutex> lock(error_mutex);
      if (!failed.exchange(true)) *error = local_error;
      continue;
    }
    ++rendered;
    progress.Add();
  }
  cv::setNumThreads(cv_threads);
  progress.Finish();
  stats->rendered = rendered;
  stats->skipped = skipped;
  if (failed) return false;
  // Split files: existing ids first, then this run's, without duplicates.
  for (int c : used_classes) {
    const std::string cls = data::Pascal3dClasses()[c];
    const std::string path =
        layout.ImageSetPath(cls + "_" + o.source + "_" + o.split);
    std::vector<std::string> ids = ReadImageSet(path);
    std::set<std::string> present(ids.begin(), ids.end());
    for (const auto& job : jobs) {
      if (job.class_id == c && present.insert(job.id).second)
        ids.push_back(job.id);
    }
    if (!data::WriteImageSet(path, ids, error)) return false;
  }
  stats->seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
          .count();
  return true;
}

}  // namespace posereg::render
