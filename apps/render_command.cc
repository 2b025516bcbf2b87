// posereg render: synthetic PASCAL3D+ datasets (procedural CAD, software
// rasteriser) and contact sheets. Logic lives in src/render/.
#include <gflags/gflags.h>

#include <cstdio>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "src/data/pascal3d_types.h"
#include "src/render/contact_sheet.h"
#include "src/render/dataset_generator.h"
#include "src/render/procedural_cad.h"
#include "src/util/atomic_file.h"

DECLARE_int32(threads);
DECLARE_bool(quiet);

DEFINE_string(render_out, "", "Output dataset directory (PASCAL3D+ layout)");
DEFINE_string(render_classes, "all",
              "Comma-separated class names, or 'all' for the 12 classes");
DEFINE_int32(render_images_per_class, 100, "Images to render per class");
DEFINE_string(render_sampler, "real",
              "Viewpoint sampler: real (PASCAL3D+-shaped priors) or uniform "
              "(Render-for-CNN style)");
DEFINE_string(render_pose_list, "",
              "CSV of poses to render (header: class, azimuth_deg, "
              "elevation_deg, theta_deg [, voc_image_id, object_index]); one "
              "image per row; overrides --sampler and --images_per_class");
DEFINE_int32(render_size, 224, "Image width and height in pixels");
DEFINE_uint64(render_seed, 1, "Seed of poses, appearance and backgrounds");
DEFINE_uint64(render_cad_seed, 1, "Seed of the procedural CAD models");
DEFINE_int32(render_cad_per_class, 10,
             "CAD instances per class (CAD/<cls>/NN.off)");
DEFINE_string(
    render_split, "train",
    "Split name: ids are <split>_<source>_<cls>_NNNNNN (with "
    "--pose_list: <split>_<source>_<cls>_<voc_image_id>_"
    "<object_index>) and go to Image_sets/<cls>_<source>_<split>.txt");
DEFINE_string(render_source, "imagenet",
              "Folder suffix: Annotations/<cls>_<source>/ (imagenet matches "
              "the per-class ImageNet split files)");
DEFINE_string(render_backgrounds, "",
              "Directory of background photos (default: procedural clutter)");
DEFINE_int32(render_supersample, 2,
             "Anti-aliasing: s x s samples per pixel (1-4)");
DEFINE_double(render_viewport, 3000, "PASCAL3D+ viewport M recorded and used");
DEFINE_double(render_fill_min, 0.6,
              "Smallest object size (bounding sphere / side)");
DEFINE_double(render_fill_max, 0.85,
              "Largest object size (bounding sphere / side)");
DEFINE_double(render_truncation, 0.0,
              "Probability of moving the object partly out of the image");
DEFINE_double(render_occlusion, 0.0,
              "Probability of drawing occluders over the object");
DEFINE_double(
    render_occlusion_flag_fraction, 0.15,
    "Set `occluded` when at least this fraction of the mask is covered");
DEFINE_double(render_noise, 0.01, "Sensor noise (fraction of full scale)");
DEFINE_string(render_image_format, "jpg", "jpg or png");
DEFINE_int32(render_jpeg_quality, 92, "JPEG quality");
DEFINE_bool(render_write_masks, true,
            "Also write Masks/<cls>_<source>/<id>.png");
DEFINE_bool(render_overwrite, false,
            "Re-render images whose annotation exists (default: resume)");
DEFINE_string(render_contact_sheet, "",
              "Write a PNG grid of samples per class with the CAD wireframe "
              "at the annotated viewpoint drawn over each");
DEFINE_string(render_dataset, "",
              "Contact sheet from this rendered dataset (default: --out if "
              "given, else render fresh samples in memory)");
DEFINE_int32(render_sheet_per_class, 6,
             "Contact sheet columns (samples per class)");
DEFINE_int32(render_sheet_cell, 160, "Contact sheet cell size in pixels");

namespace posereg::apps {
namespace {

// gflags names are global to the binary and other commands define --out,
// --dataset, --seed, ...; this command's flags are therefore defined as
// --render_<name> and the plain spellings are rewritten before parsing.
const char* const kRenderFlagNames[] = {"out",
                                        "classes",
                                        "images_per_class",
                                        "sampler",
                                        "pose_list",
                                        "size",
                                        "seed",
                                        "cad_seed",
                                        "cad_per_class",
                                        "split",
                                        "source",
                                        "backgrounds",
                                        "supersample",
                                        "viewport",
                                        "fill_min",
                                        "fill_max",
                                        "truncation",
                                        "occlusion",
                                        "occlusion_flag_fraction",
                                        "noise",
                                        "image_format",
                                        "jpeg_quality",
                                        "write_masks",
                                        "overwrite",
                                        "contact_sheet",
                                        "dataset",
                                        "sheet_per_class",
                                        "sheet_cell"};

void RewriteFlagAliases(int* argc, char*** argv) {
  static std::vector<std::string> storage;
  static std::vector<char*> pointers;
  storage.assign(*argv, *argv + *argc);
  for (size_t i = 1; i < storage.size(); ++i) {
    std::string& arg = storage[i];
    if (arg == "--") break;
    if (arg.rfind('-', 0) != 0) continue;
    const size_t dashes = arg.rfind("--", 0) == 0 ? 2 : 1;
    const size_t eq = arg.find('=');
    std::string name = arg.substr(
        dashes, eq == std::string::npos ? std::string::npos : eq - dashes);
    auto known = [](const std::string& n) {
      for (const char* k : kRenderFlagNames)
        if (n == k) return true;
      return false;
    };
    std::string negation;
    if (!known(name) && name.rfind("no", 0) == 0 && known(name.substr(2))) {
      negation = "no";
      name = name.substr(2);
    }
    if (known(name)) {
      arg = "--" + negation + "render_" + name +
            (eq == std::string::npos ? "" : arg.substr(eq));
    }
  }
  pointers.clear();
  for (auto& s : storage) pointers.push_back(s.data());
  pointers.push_back(nullptr);
  *argv = pointers.data();
}

bool ParseClasses(const std::string& text, std::vector<int>* ids,
                  std::string* error) {
  ids->clear();
  if (text == "all" || text.empty()) return true;
  std::stringstream in(text);
  std::string name;
  while (std::getline(in, name, ',')) {
    const int id = data::Pascal3dClassId(name);
    if (id < 0) {
      *error = "--classes: unknown class \"" + name + "\"";
      return false;
    }
    ids->push_back(id);
  }
  return true;
}

bool WritePng(const std::string& path, const cv::Mat& image,
              std::string* error) {
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", image, bytes)) {
    *error = "cannot encode " + path;
    return false;
  }
  return util::WriteFileAtomically(
      path, std::string(bytes.begin(), bytes.end()), error);
}

int RunRender(int argc, char** argv) {
  RewriteFlagAliases(&argc, &argv);
  ParseCommandFlags("render", &argc, &argv);
  render::RenderDatasetOptions o;
  std::string error;
  if (!ParseClasses(FLAGS_render_classes, &o.classes, &error))
    return Fail(error);
  o.out_dir = FLAGS_render_out;
  o.images_per_class = FLAGS_render_images_per_class;
  if (!render::ParseSamplerKind(FLAGS_render_sampler, &o.sampler))
    return Fail("--sampler: must be real or uniform, got \"" +
                FLAGS_render_sampler + "\"");
  o.pose_list = FLAGS_render_pose_list;
  o.split = FLAGS_render_split;
  o.source = FLAGS_render_source;
  o.seed = FLAGS_render_seed;
  o.cad_seed = FLAGS_render_cad_seed;
  o.cad_per_class = FLAGS_render_cad_per_class;
  o.backgrounds_dir = FLAGS_render_backgrounds;
  o.image_format = FLAGS_render_image_format;
  o.jpeg_quality = FLAGS_render_jpeg_quality;
  o.write_masks = FLAGS_render_write_masks;
  o.overwrite = FLAGS_render_overwrite;
  o.threads = FLAGS_threads;
  o.show_progress = !FLAGS_quiet;
  o.synth.width = o.synth.height = FLAGS_render_size;
  o.synth.supersample = FLAGS_render_supersample;
  o.synth.viewport = FLAGS_render_viewport;
  o.synth.fill_min = FLAGS_render_fill_min;
  o.synth.fill_max = FLAGS_render_fill_max;
  o.synth.truncation_probability = FLAGS_render_truncation;
  o.synth.occlusion_probability = FLAGS_render_occlusion;
  o.synth.occlusion_flag_fraction = FLAGS_render_occlusion_flag_fraction;
  o.synth.noise_sigma = FLAGS_render_noise;

  if (o.out_dir.empty() && FLAGS_render_contact_sheet.empty())
    return Fail("--out: required (or --contact_sheet=FILE.png)");
  if (!o.out_dir.empty()) {
    render::RenderDatasetStats stats;
    if (!render::RenderDataset(o, &stats, &error)) return Fail(error);
    std::printf(
        "{\"rendered\": %lld, \"skipped\": %lld, \"seconds\": %.3f, "
        "\"images_per_second\": %.1f, \"out\": \"%s\"}\n",
        static_cast<long long>(stats.rendered),
        static_cast<long long>(stats.skipped), stats.seconds,
        stats.seconds > 0 ? stats.rendered / stats.seconds : 0.0,
        o.out_dir.c_str());
  }
  if (FLAGS_render_contact_sheet.empty()) return 0;
  if (FLAGS_render_sheet_per_class < 1 || FLAGS_render_sheet_cell < 32)
    return Fail("--sheet_per_class must be >= 1 and --sheet_cell >= 32");
  std::vector<std::vector<render::SheetItem>> rows;
  const std::string dataset =
      !FLAGS_render_dataset.empty() ? FLAGS_render_dataset : o.out_dir;
  if (!dataset.empty()) {
    if (!render::LoadSheetItems(dataset, o.source, FLAGS_render_sheet_per_class,
                                &rows, &error))
      return Fail(error);
  } else {
    // Fresh samples in memory, nothing written but the sheet.
    const std::string check = o.synth.Check();
    if (!check.empty()) return Fail(check);
    std::vector<int> classes = o.classes;
    if (classes.empty())
      for (int c = 0; c < 12; ++c) classes.push_back(c);
    std::vector<std::vector<render::Mesh>> cad(12);
    for (int c : classes)
      cad[c] = render::MakeCadSet(c, o.cad_per_class, o.cad_seed);
    render::BackgroundSource backgrounds;
    if (!o.backgrounds_dir.empty() &&
        !backgrounds.LoadPhotos(o.backgrounds_dir, &error))
      return Fail(error);
    o.images_per_class = FLAGS_render_sheet_per_class;
    std::vector<render::RenderJob> jobs;
    if (!render::PlanRenderJobs(o, &jobs, &error)) return Fail(error);
    const render::Synthesizer synth(cad, &backgrounds, o.synth);
    int last_class = -1;
    for (const auto& job : jobs) {
      if (job.class_id != last_class) {
        rows.emplace_back();
        last_class = job.class_id;
      }
      if (static_cast<int>(rows.back().size()) >= FLAGS_render_sheet_per_class)
        continue;
      const render::SynthSample s =
          synth.Render(job.class_id, job.pose, job.sample_seed);
      const data::CadModel model =
          synth.cad()[job.class_id][s.object.cad_index - 1].ToCadModel();
      rows.back().push_back({s.image, s.object, model});
    }
  }
  const cv::Mat sheet = render::MakeContactSheet(rows, FLAGS_render_sheet_cell);
  if (!WritePng(FLAGS_render_contact_sheet, sheet, &error)) return Fail(error);
  std::printf("{\"contact_sheet\": \"%s\", \"rows\": %zu}\n",
              FLAGS_render_contact_sheet.c_str(), rows.size());
  return 0;
}

POSEREG_COMMAND(
    20, "render", "Render a synthetic PASCAL3D+ dataset or a contact sheet",
    "posereg render --out=DIR [--classes=car,chair] [--images_per_class=N]\n"
    "               [--sampler=real|uniform | --pose_list=CSV] [--size=224]\n"
    "               [--seed=S] [--split=train|val] [--truncation=P] "
    "[--occlusion=P]\n"
    "posereg render --contact_sheet=FILE.png [--dataset=DIR]\n\n"
    "Writes Annotations/<cls>_<source>/<split>_<source>_<cls>_NNNNNN.mat,\n"
    "Images/, Masks/, Image_sets/<cls>_<source>_<split>.txt and CAD/ (see\n"
    "docs/render.md).\n"
    "Flags below are listed as --render_<name>; --<name> is accepted too.",
    RunRender);

}  // namespace
}  // namespace posereg::apps
