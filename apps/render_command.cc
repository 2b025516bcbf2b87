// posereg render: synthetic PASCAL3D+ datasets (procedural CAD, software
// rasteriser) and contact sheets. Logic lives in src/render/.
#include "apps/render_command.h"

#include <cstdio>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/data/pascal3d_types.h"
#include "src/render/contact_sheet.h"
#include "src/render/dataset_generator.h"
#include "src/render/procedural_cad.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {

void RenderCommandOptions::AddFlags(FlagTable* flags) {
  render::RenderDatasetOptions& o = render;
  flags->Add("out", &o.out_dir, "Output dataset directory (PASCAL3D+ layout)");
  AddSharedFlag(flags, "classes", &o.classes);
  flags->Add("images_per_class", &o.images_per_class,
             "Images to render per class");
  AddEnumFlag(flags, "sampler", &o.sampler, render::ParseSamplerKind,
              render::SamplerKindName, "real, uniform",
              "Viewpoint sampler: real (PASCAL3D+-shaped priors) or uniform "
              "(Render-for-CNN style)");
  flags->Add("pose_list", &o.pose_list,
             "CSV of poses to render (header: class, azimuth_deg, "
             "elevation_deg, theta_deg [, voc_image_id, object_index]); one "
             "image per row; overrides --sampler and --images_per_class");
  flags->Add("size", &o.synth.width, "Image width and height in pixels");
  flags->Add("seed", &o.seed, "Seed of poses, appearance and backgrounds");
  flags->Add("cad_seed", &o.cad_seed, "Seed of the procedural CAD models");
  flags->Add("cad_per_class", &o.cad_per_class,
             "CAD instances per class (CAD/<cls>/NN.off)");
  flags->Add("split", &o.split,
             "Split name: ids are <split>_<source>_<cls>_NNNNNN (with "
             "--pose_list: <split>_<source>_<cls>_<voc_image_id>_"
             "<object_index>) and go to Image_sets/<cls>_<source>_<split>.txt");
  flags->Add("source", &o.source,
             "Folder suffix: Annotations/<cls>_<source>/ (imagenet matches "
             "the per-class ImageNet split files)");
  AddSharedFlag(flags, "backgrounds", &o.backgrounds_dir);
  flags->Add("supersample", &o.synth.supersample,
             "Anti-aliasing: s x s samples per pixel (1-4)");
  flags->Add("viewport", &o.synth.viewport,
             "PASCAL3D+ viewport M recorded and used");
  flags->Add("fill_min", &o.synth.fill_min,
             "Smallest object size (bounding sphere / side)");
  flags->Add("fill_max", &o.synth.fill_max,
             "Largest object size (bounding sphere / side)");
  flags->Add("truncation", &o.synth.truncation_probability,
             "Probability of moving the object partly out of the image");
  flags->Add("occlusion", &o.synth.occlusion_probability,
             "Probability of drawing occluders over the object");
  flags->Add(
      "occlusion_flag_fraction", &o.synth.occlusion_flag_fraction,
      "Set `occluded` when at least this fraction of the mask is covered");
  flags->Add("noise", &o.synth.noise_sigma,
             "Sensor noise (fraction of full scale)");
  flags->Add("image_format", &o.image_format, "jpg or png");
  flags->Add("jpeg_quality", &o.jpeg_quality, "JPEG quality");
  flags->Add("write_masks", &o.write_masks,
             "Also write Masks/<cls>_<source>/<id>.png");
  flags->Add("overwrite", &o.overwrite,
             "Re-render images whose annotation exists (default: resume)");
  flags->Add("contact_sheet", &contact_sheet,
             "Write a PNG grid of samples per class with the CAD wireframe "
             "at the annotated viewpoint drawn over each");
  flags->Add("dataset", &dataset,
             "Contact sheet from this rendered dataset (default: --out if "
             "given, else render fresh samples in memory)");
  flags->Add("sheet_per_class", &sheet_per_class,
             "Contact sheet columns (samples per class)");
  flags->Add("sheet_cell", &sheet_cell, "Contact sheet cell size in pixels");
  flags->SetsField("out", "out_dir");
  flags->SetsField("size", "width");
  flags->SetsField("backgrounds", "backgrounds_dir");
  flags->SetsField("truncation", "truncation_probability");
  flags->SetsField("occlusion", "occlusion_probability");
  flags->SetsField("noise", "noise_sigma");
}

namespace {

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

}  // namespace

std::string RenderCommandOptions::Check(
    render::RenderDatasetOptions* resolved) const {
  render::RenderDatasetOptions o = render;
  o.synth.height = o.synth.width;  // square images
  o.threads = Common().threads;
  o.show_progress = !Common().quiet;
  if (o.out_dir.empty() && contact_sheet.empty())
    return "--out: required (or --contact_sheet=FILE.png)";
  if (!contact_sheet.empty() && (sheet_per_class < 1 || sheet_cell < 32))
    return "--sheet_per_class must be >= 1 and --sheet_cell >= 32";
  // A contact sheet of fresh samples writes no dataset: only the
  // synthesizer's settings matter then.
  const std::string error =
      FlagsExplain(*this, o.out_dir.empty() ? o.synth.Check() : o.Check());
  if (error.empty() && resolved != nullptr) *resolved = o;
  return error;
}

namespace {

int RunRender(int argc, char** argv) {
  RenderCommandOptions cmd;
  ParseCommandOptions("render", argc, argv, &cmd);
  render::RenderDatasetOptions o;
  std::string error = cmd.Check(&o);
  if (!error.empty()) return Fail(error);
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
  if (cmd.contact_sheet.empty()) return 0;
  std::vector<std::vector<render::SheetItem>> rows;
  const std::string dataset = !cmd.dataset.empty() ? cmd.dataset : o.out_dir;
  if (!dataset.empty()) {
    if (!render::LoadSheetItems(dataset, o.source, cmd.sheet_per_class, &rows,
                                &error))
      return Fail(error);
  } else {
    // Fresh samples in memory, nothing written but the sheet.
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
    o.images_per_class = cmd.sheet_per_class;
    std::vector<render::RenderJob> jobs;
    if (!render::PlanRenderJobs(o, &jobs, &error)) return Fail(error);
    const render::Synthesizer synth(cad, &backgrounds, o.synth);
    int last_class = -1;
    for (const auto& job : jobs) {
      if (job.class_id != last_class) {
        rows.emplace_back();
        last_class = job.class_id;
      }
      if (static_cast<int>(rows.back().size()) >= cmd.sheet_per_class) continue;
      const render::SynthSample s =
          synth.Render(job.class_id, job.pose, job.sample_seed);
      const data::CadModel model =
          synth.cad()[job.class_id][s.object.cad_index - 1].ToCadModel();
      rows.back().push_back({s.image, s.object, model});
    }
  }
  const cv::Mat sheet = render::MakeContactSheet(rows, cmd.sheet_cell);
  if (!WritePng(cmd.contact_sheet, sheet, &error)) return Fail(error);
  std::printf("{\"contact_sheet\": \"%s\", \"rows\": %zu}\n",
              cmd.contact_sheet.c_str(), rows.size());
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
    "docs/render.md).",
    RunRender);

}  // namespace
}  // namespace posereg::apps
