// Viewpoints to render, in degrees (PASCAL3D+ ranges: azimuth [0, 360),
// elevation [-90, 90], theta [-180, 180]).
//
//  real     per-category priors shaped like PASCAL3D+: azimuth from a
//           mixture of modes per class (cars front/side/back and the
//           diagonals, bicycles and motorbikes mostly side on, bottles
//           uniform, tvmonitors and sofas frontal, ...), elevation mostly
//           0-30 degrees, theta a few degrees.
//  uniform  as Render-for-CNN: azimuth uniform in [0, 360), elevation
//           uniform in [-20, 70], theta uniform in [-30, 30].
//  a pose list (CSV with a header naming class, azimuth_deg, elevation_deg,
//           theta_deg; optional voc_image_id, object_index): one image per
//           row. Angles may be given mod 360 (359 means -1).
#ifndef POSEREG_SRC_RENDER_VIEWPOINT_SAMPLER_H_
#define POSEREG_SRC_RENDER_VIEWPOINT_SAMPLER_H_

#include <string>
#include <vector>

#include "src/util/random.h"

namespace posereg::render {

struct PoseDegrees {
  double azimuth = 0;
  double elevation = 0;
  double theta = 0;
};

enum class SamplerKind { kReal, kUniform };

// Parses "real" / "uniform"; false otherwise.
bool ParseSamplerKind(const std::string& name, SamplerKind* kind);
const char* SamplerKindName(SamplerKind kind);

PoseDegrees SamplePose(SamplerKind kind, int class_id, util::Random* rng);

// Brings angles into the PASCAL3D+ ranges: azimuth [0, 360), elevation and
// theta in (-180, 180] (elevation is then clamped to [-90, 90]).
PoseDegrees CanonicalPose(PoseDegrees pose);

// The pose a PASCAL3D+ annotator gives an object rendered at `rendered`.
// Annotators give a symmetric object a canonical azimuth (measured on the
// 2108 VOC 2012 val objects of ../shared/data/pascal3d, docs/render.md):
//   bottle       (rotationally symmetric): 247 of 248 azimuths in [0, 30),
//                169 exactly 0: the label's azimuth is 0;
//   diningtable  (the procedural tables, rectangular or elliptic, look the
//                same turned by 180 degrees): 19 of 21 azimuths in
//                [-90, 90): the label's azimuth is folded into [-90, 90)
//                (written in [0, 360)).
// Every other category keeps the rendered pose; elevation and theta are
// kept. Applied to sampled poses only: a pose list holds annotations.
PoseDegrees AnnotatedPose(int class_id, PoseDegrees rendered);

struct PoseListEntry {
  int class_id = -1;
  std::string source_id;  // "<voc_image_id>_<object_index>" when given
  PoseDegrees pose;
};

// Reads a pose list; false with *error naming the file, line and field.
bool ReadPoseList(const std::string& path, std::vector<PoseListEntry>* entries,
                  std::string* error);

}  // namespace posereg::render

#endif  // POSEREG_SRC_RENDER_VIEWPOINT_SAMPLER_H_
