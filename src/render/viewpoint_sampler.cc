#include "src/render/viewpoint_sampler.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "src/data/pascal3d_types.h"

namespace posereg::render {
namespace {

struct AzimuthMode {
  double centre;  // degrees
  double spread;  // standard deviation, degrees
  double weight;
};

struct ClassPrior {
  std::vector<AzimuthMode> modes;
  double uniform_weight;  // remaining mass spread uniformly
  double elevation_mean, elevation_sd, elevation_min, elevation_max;
  double theta_sd;
};

// Hand-made priors with the shapes of the PASCAL3D+ viewpoint histograms
// (azimuth 0 = front, 90 = left side, 180 = back, 270 = right side).
ClassPrior PriorFor(int class_id) {
  switch (class_id) {
    case 0:  // aeroplane: broad, side views common, seen from below too
      return {{{90, 30, 0.2}, {270, 30, 0.2}, {0, 30, 0.1}},
              0.5,
              5,
              15,
              -40,
              50,
              8};
    case 1:  // bicycle: side on
      return {{{90, 25, 0.3}, {270, 25, 0.3}, {0, 30, 0.05}, {180, 30, 0.05}},
              0.3,
              8,
              8,
              -5,
              35,
              3};
    case 2:  // boat
      return {{{90, 35, 0.25}, {270, 35, 0.25}}, 0.5, 10, 8, -5, 40, 4};
    case 3:  // bottle: rotationally symmetric, rendered at any azimuth
             // (labelled 0: AnnotatedPose)
      return {{}, 1.0, 12, 12, -20, 60, 4};
    case 4:  // bus: front and the front diagonals, sides
      return {{{0, 20, 0.2},
               {330, 20, 0.15},
               {30, 20, 0.15},
               {90, 25, 0.12},
               {270, 25, 0.12}},
              0.26,
              6,
              6,
              -5,
              30,
              2};
    case 5:  // car: all around with front/side/back modes and diagonals
      return {{{0, 15, 0.12},
               {180, 15, 0.1},
               {90, 15, 0.12},
               {270, 15, 0.12},
               {45, 15, 0.1},
               {135, 15, 0.08},
               {225, 15, 0.08},
               {315, 15, 0.1}},
              0.18,
              8,
              6,
              -5,
              35,
              2};
    case 6:  // chair: mostly frontal half
      return {{{0, 35, 0.45}, {60, 30, 0.1}, {300, 30, 0.1}},
              0.35,
              18,
              10,
              0,
              50,
              3};
    case 7:  // diningtable
      return {{{0, 40, 0.3}, {180, 40, 0.1}}, 0.6, 20, 10, 0, 55, 3};
    case 8:  // motorbike: side on
      return {{{90, 25, 0.28}, {270, 25, 0.28}, {0, 30, 0.07}, {180, 30, 0.05}},
              0.32,
              7,
              7,
              -5,
              35,
              3};
    case 9:  // sofa: frontal
      return {{{0, 30, 0.55}, {45, 25, 0.1}, {315, 25, 0.1}},
              0.25,
              14,
              8,
              0,
              45,
              2};
    case 10:  // train: front and front diagonals
      return {{{0, 20, 0.25},
               {35, 20, 0.2},
               {325, 20, 0.2},
               {90, 20, 0.08},
               {270, 20, 0.08}},
              0.19,
              8,
              8,
              -5,
              40,
              2};
    case 11:  // tvmonitor: frontal
      return {{{0, 25, 0.7}}, 0.3, 10, 8, -10, 40, 2};
    default:
      return {{}, 1.0, 10, 10, -10, 40, 3};
  }
}

double TruncatedNormal(util::Random* rng, double mean, double sd, double lo,
                       double hi) {
  for (int attempt = 0; attempt < 64; ++attempt) {
    const double x = rng->Normal(mean, sd);
    if (x >= lo && x <= hi) return x;
  }
  return std::clamp(mean, lo, hi);
}

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) {
    while (!cell.empty() && (cell.back() == '\r' || cell.back() == ' '))
      cell.pop_back();
    while (!cell.empty() && cell.front() == ' ') cell.erase(cell.begin());
    out.push_back(cell);
  }
  return out;
}

}  // namespace

bool ParseSamplerKind(const std::string& name, SamplerKind* kind) {
  if (name == "real") {
    *kind = SamplerKind::kReal;
  } else if (name == "uniform") {
    *kind = SamplerKind::kUniform;
  } else {
    return false;
  }
  return true;
}

const char* SamplerKindName(SamplerKind kind) {
  return kind == SamplerKind::kUniform ? "uniform" : "real";
}

PoseDegrees CanonicalPose(PoseDegrees pose) {
  auto wrap180 = [](double a) {
    a = std::fmod(a, 360.0);
    if (a > 180) a -= 360;
    if (a <= -180) a += 360;
    return a;
  };
  pose.azimuth = std::fmod(pose.azimuth, 360.0);
  if (pose.azimuth < 0) pose.azimuth += 360;
  if (pose.azimuth >= 360) pose.azimuth -= 360;
  pose.elevation = std::clamp(wrap180(pose.elevation), -90.0, 90.0);
  pose.theta = wrap180(pose.theta);
  return pose;
}

PoseDegrees SamplePose(SamplerKind kind, int class_id, util::Random* rng) {
  PoseDegrees pose;
  if (kind == SamplerKind::kUniform) {
    pose.azimuth = rng->Uniform(0, 360);
    pose.elevation = rng->Uniform(-20, 70);
    pose.theta = rng->Uniform(-30, 30);
    return CanonicalPose(pose);
  }
  const ClassPrior prior = PriorFor(class_id);
  double pick = rng->Uniform();
  pose.azimuth = rng->Uniform(0, 360);  // the uniform component
  for (const AzimuthMode& mode : prior.modes) {
    if (pick < mode.weight) {
      pose.azimuth = rng->Normal(mode.centre, mode.spread);
      break;
    }
    pick -= mode.weight;
  }
  pose.elevation =
      TruncatedNormal(rng, prior.elevation_mean, prior.elevation_sd,
                      prior.elevation_min, prior.elevation_max);
  pose.theta = TruncatedNormal(rng, 0, prior.theta_sd, -4 * prior.theta_sd,
                               4 * prior.theta_sd);
  return CanonicalPose(pose);
}

PoseDegrees AnnotatedPose(int class_id, PoseDegrees rendered) {
  constexpr int kBottle = 3;
  constexpr int kDiningTable = 7;
  PoseDegrees label = CanonicalPose(rendered);
  if (class_id == kBottle) {
    label.azimuth = 0;
  } else if (class_id == kDiningTable) {
    // [90, 270) -> [270, 360) u [0, 90): the same table turned half a turn.
    if (label.azimuth >= 90 && label.azimuth < 270) {
      label =
          CanonicalPose({label.azimuth + 180, label.elevation, label.theta});
    }
  }
  return label;
}

bool ReadPoseList(const std::string& path, std::vector<PoseListEntry>* entries,
                  std::string* error) {
  std::ifstream in(path);
  if (!in) {
    *error = "cannot open pose list " + path;
    return false;
  }
  std::string line;
  if (!std::getline(in, line)) {
    *error = path + ": empty file (expected a header line)";
    return false;
  }
  const std::vector<std::string> header = SplitCsv(line);
  auto column = [&](const std::vector<std::string>& names) {
    for (size_t i = 0; i < header.size(); ++i)
      for (const auto& n : names)
        if (header[i] == n) return static_cast<int>(i);
    return -1;
  };
  const int c_class = column({"class"});
  const int c_az = column({"azimuth_deg", "azimuth"});
  const int c_el = column({"elevation_deg", "elevation"});
  const int c_th = column({"theta_deg", "theta"});
  const int c_id = column({"voc_image_id", "image_id", "id"});
  const int c_obj = column({"object_index"});
  if (c_class < 0 || c_az < 0 || c_el < 0 || c_th < 0) {
    *error = path +
             ": header must name class, azimuth_deg, elevation_deg, "
             "theta_deg; got \"" +
             line + "\"";
    return false;
  }
  entries->clear();
  int line_number = 1;
  while (std::getline(in, line)) {
    ++line_number;
    if (line.empty() || line == "\r") continue;
    const std::vector<std::string> cells = SplitCsv(line);
    const int needed = std::max({c_class, c_az, c_el, c_th, c_id, c_obj});
    if (static_cast<int>(cells.size()) <= needed) {
      *error = path + ":" + std::to_string(line_number) + ": expected " +
               std::to_string(header.size()) + " fields, got " +
               std::to_string(cells.size());
      return false;
    }
    PoseListEntry e;
    e.class_id = data::Pascal3dClassId(cells[c_class]);
    if (e.class_id < 0) {
      *error = path + ":" + std::to_string(line_number) +
               ": field class: unknown class \"" + cells[c_class] + "\"";
      return false;
    }
    double angles[3];
    const int cols[3] = {c_az, c_el, c_th};
    const char* names[3] = {"azimuth", "elevation", "theta"};
    for (int k = 0; k < 3; ++k) {
      char* end = nullptr;
      angles[k] = std::strtod(cells[cols[k]].c_str(), &end);
      if (cells[cols[k]].empty() || *end != '\0' || !std::isfinite(angles[k])) {
        *error = path + ":" + std::to_string(line_number) + ": field " +
                 header[cols[k]] + " (" + names[k] + "): not a number: \"" +
                 cells[cols[k]] + "\"";
        return false;
      }
    }
    e.pose = CanonicalPose({angles[0], angles[1], angles[2]});
    if (c_id >= 0) {
      e.source_id = cells[c_id];
      if (c_obj >= 0) e.source_id += "_" + cells[c_obj];
    }
    entries->push_back(e);
  }
  return true;
}

}  // namespace posereg::render
