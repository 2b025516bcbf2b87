// `posereg render`: writes a synthetic PASCAL3D+ dataset.
//
// Layout (pascal3d_writer.h), with source = "imagenet" by default so that
// rendered data uses the per-class ImageNet-style split files:
//   Annotations/<cls>_<source>/<split>_<source>_<cls>_<NNNNNN>.mat  (pose list
//   rows:
//                        <split>_<source>_<cls>_<voc_image_id>_<object_index>;
//                        source and class keep ids unique in a dataset)
//   Images/<cls>_<source>/<id>.jpg (or .png)
//   Masks/<cls>_<source>/<id>.png  255 visible object, 128 occluded, 0 rest
//   Image_sets/<cls>_<source>_<split>.txt  ids of that split, merged with
//                                  the file's existing ids
//   CAD/<cls>.mat, CAD/<cls>/NN.off
//   render_info.json               cad_seed, cad_per_class (checked when
//                                  more images are added to the directory),
//                                  and per set <source>_<split> the settings
//                                  its images were rendered with (checked
//                                  when the set is resumed or extended)
// Image ids carry the split name, so train and val renders can share a
// directory. Each image depends only on (seed, split, class, index): the
// output bytes are the same for any thread count. Existing annotations are
// kept (an interrupted run resumes) unless `overwrite`.
#ifndef POSEREG_SRC_RENDER_DATASET_GENERATOR_H_
#define POSEREG_SRC_RENDER_DATASET_GENERATOR_H_

#include <cstdint>
#include <string>
#include <vector>

#include "src/render/synthesizer.h"
#include "src/render/viewpoint_sampler.h"
#include "src/util/option_error.h"

namespace posereg::render {

struct RenderDatasetOptions {
  std::string out_dir;
  std::vector<int> classes;  // class ids; empty = all 12
  int images_per_class = 100;
  SamplerKind sampler = SamplerKind::kReal;
  std::string pose_list;  // CSV; when set, one image per row instead
  std::string split = "train";
  std::string source = "imagenet";
  uint64_t seed = 1;
  uint64_t cad_seed = 1;
  int cad_per_class = 10;
  std::string backgrounds_dir;       // empty: procedural clutter
  std::string image_format = "jpg";  // jpg or png
  int jpeg_quality = 92;
  bool write_masks = true;
  bool overwrite = false;
  int threads = 0;  // 0: all cores
  bool show_progress = true;
  SynthOptions synth;

  // Names the offending field, e.g. {"jpeg_quality", ": must be in [1,
  // 100]"}.
  util::OptionError Check() const;
};

struct RenderDatasetStats {
  int64_t rendered = 0;
  int64_t skipped = 0;  // already present (resume)
  double seconds = 0;
};

bool RenderDataset(const RenderDatasetOptions& options,
                   RenderDatasetStats* stats, std::string* error);

// One image to render (the job list RenderDataset works through).
struct RenderJob {
  int class_id = 0;
  std::string id;
  PoseDegrees pose;        // rendered
  PoseDegrees label_pose;  // annotated (AnnotatedPose of a sampled pose)
  uint64_t sample_seed = 0;
};

// The jobs of a run (poses drawn or read, ids and seeds assigned).
bool PlanRenderJobs(const RenderDatasetOptions& options,
                    std::vector<RenderJob>* jobs, std::string* error);

}  // namespace posereg::render

#endif  // POSEREG_SRC_RENDER_DATASET_GENERATOR_H_
