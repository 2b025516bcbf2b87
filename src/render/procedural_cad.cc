#include "src/render/procedural_cad.h"

#include <algorithm>
#include <cmath>

#include "src/util/random.h"

namespace posereg::render {
namespace {

using Eigen::Vector3d;
constexpr double kPi = 3.14159265358979323846;

int VertexCount(const Mesh& m) { return static_cast<int>(m.vertices.size()); }
int FaceCount(const Mesh& m) { return static_cast<int>(m.faces.size()); }

// Adds whatever `build` adds at +x, then its mirror image at -x.
template <typename F>
void Mirrored(Mesh* mesh, F build) {
  const int v0 = VertexCount(*mesh), f0 = FaceCount(*mesh);
  build();
  MirrorCopyX(mesh, v0, f0);
}

// Rounded rectangle ring in the x-z plane whose half width shrinks linearly
// from hw at z0 to hw * top_taper at z1 (a car cabin's tumblehome).
Ring TaperedRingXZ(double y, double hw, double z0, double z1, double r,
                   double top_taper, int n_per_corner) {
  Ring ring = RoundedRectRingXZ(y, hw, z0, z1, r, n_per_corner);
  for (auto& p : ring) {
    const double s = (z1 > z0) ? (p.z() - z0) / (z1 - z0) : 0;
    p.x() *= 1 + (top_taper - 1) * s;
  }
  return ring;
}

// Ellipse in the y-z plane at x (an airfoil-like section): leading edge at
// y_le, chord c along +y, thickness t.
Ring AirfoilRingYZ(double x, double y_le, double z, double chord,
                   double thickness, int segments) {
  Ring ring(segments);
  for (int k = 0; k < segments; ++k) {
    const double phi = 2 * kPi * k / segments;
    ring[k] = Vector3d(x, y_le + chord / 2 * (1 - std::cos(phi)),
                       z + thickness / 2 * std::sin(phi));
  }
  return ring;
}

// Same in the x-y plane at height z (vertical fins).
Ring AirfoilRingXY(double z, double y_le, double chord, double thickness,
                   int segments) {
  Ring ring(segments);
  for (int k = 0; k < segments; ++k) {
    const double phi = 2 * kPi * k / segments;
    ring[k] = Vector3d(thickness / 2 * std::sin(phi),
                       y_le + chord / 2 * (1 - std::cos(phi)), z);
  }
  return ring;
}

// A wheel with axle along x: tyre, hub disc.
void AddWheel(Mesh* mesh, const Vector3d& centre, double radius,
              double tyre_width, int tyre_part, int hub_part, bool torus) {
  if (torus) {
    const double minor = tyre_width / 2;
    AddTorus(mesh, centre, Vector3d::UnitX(), radius - minor, minor, 24, 8,
             tyre_part);
    AddCylinder(mesh, centre - Vector3d(tyre_width * 0.3, 0, 0),
                centre + Vector3d(tyre_width * 0.3, 0, 0),
                (radius - tyre_width) * 0.35, (radius - tyre_width) * 0.35, 12,
                hub_part);
  } else {
    AddCylinder(mesh, centre - Vector3d(tyre_width / 2, 0, 0),
                centre + Vector3d(tyre_width / 2, 0, 0), radius, radius, 20,
                tyre_part);
    AddCylinder(mesh, centre - Vector3d(tyre_width / 2 + 0.004, 0, 0),
                centre + Vector3d(tyre_width / 2 + 0.004, 0, 0), radius * 0.6,
                radius * 0.6, 16, hub_part);
  }
}

// ---------------------------------------------------------------- aeroplane
Mesh MakeAeroplane(util::Random* rng, int instance) {
  Mesh m;
  const int body = m.AddPart("fuselage", Material::kPaint);
  const int wing_part = m.AddPart("wing", Material::kTrim);
  const int glass = m.AddPart("cockpit", Material::kGlass);
  const int engine_part = m.AddPart("engine", Material::kMetal);

  const double length = 1.0;
  const double radius = rng->Uniform(0.04, 0.07);
  const int style = instance % 3;  // 0 airliner, 1 prop high-wing, 2 jet
  // Fuselage: circular sections along y, nose at -y, tail cone raised.
  std::vector<Ring> rings;
  const double ts[] = {0.0, 0.015, 0.05, 0.1,  0.18, 0.3,
                       0.5, 0.65,  0.78, 0.88, 0.95, 1.0};
  const double nose = rng->Uniform(0.1, 0.2);
  const double tail_start = rng->Uniform(0.6, 0.72);
  const double tail_rise = radius * rng->Uniform(0.4, 0.9);
  for (double t : ts) {
    double r = radius;
    double zc = 0;
    if (t < nose) r = radius * std::sqrt(std::max(0.02, t / nose));
    if (t > tail_start) {
      const double s = (t - tail_start) / (1 - tail_start);
      r = radius * (1 - 0.8 * s);
      zc = tail_rise * s;
    }
    rings.push_back(CircleRing(Vector3d(0, -length / 2 + t * length, zc),
                               Vector3d::UnitY(), r, 16));
  }
  AddLoft(&m, rings, body, true, true);
  // Cockpit windows: a flattened glass ellipsoid near the nose.
  AddEllipsoid(&m, Vector3d(0, -length / 2 + nose * 0.9, radius * 0.45),
               Vector3d(radius * 0.7, nose * 0.45, radius * 0.45), 12, glass);

  // Main wings.
  const double span = rng->Uniform(0.8, 1.1);
  const double root_chord = rng->Uniform(0.15, 0.24);
  const double tip_chord = root_chord * rng->Uniform(0.3, 0.6);
  const double sweep =
      style == 1 ? rng->Uniform(0, 0.03) : rng->Uniform(0.08, 0.28);
  const double wing_y = rng->Uniform(-0.12, 0.0);
  const double wing_z =
      style == 1 ? radius * 0.85 : -radius * rng->Uniform(0.2, 0.5);
  const double dihedral = style == 1 ? 0.0 : rng->Uniform(0.02, 0.1);
  Mirrored(&m, [&] {
    std::vector<Ring> wing;
    for (int k = 0; k <= 3; ++k) {
      const double s = k / 3.0;
      const double x = s * span / 2;
      const double chord = root_chord + (tip_chord - root_chord) * s;
      wing.push_back(AirfoilRingYZ(x, wing_y + sweep * s, wing_z + dihedral * x,
                                   chord, chord * 0.12, 10));
    }
    AddLoft(&m, wing, wing_part, true, true);
  });
  // Engines.
  const int engines = style == 1 ? 0 : (rng->Bernoulli(0.3) ? 4 : 2);
  if (style == 2) {
    // Jet: engines at the tail, beside the fuselage.
    Mirrored(&m, [&] {
      const double er = radius * 0.45;
      const Vector3d c(radius + er, length * 0.28, radius * 0.4);
      AddCylinder(&m, c - Vector3d(0, 0.08, 0), c + Vector3d(0, 0.08, 0), er,
                  er * 0.8, 12, engine_part);
    });
  } else if (engines > 0) {
    Mirrored(&m, [&] {
      for (int e = 0; e < engines / 2; ++e) {
        const double s = (e + 1.0) / (engines / 2 + 1.0) * 0.7;
        const double x = s * span / 2;
        const double er = radius * rng->Uniform(0.35, 0.5);
        const Vector3d c(x, wing_y + sweep * s - 0.04,
                         wing_z + dihedral * x - er * 1.1);
        AddCylinder(&m, c - Vector3d(0, 0.06, 0), c + Vector3d(0, 0.07, 0), er,
                    er * 0.85, 12, engine_part);
      }
    });
  } else {
    // Propeller: a spinner and two blades (vertical and horizontal).
    const Vector3d hub(0, -length / 2 - 0.01, 0);
    AddEllipsoid(&m, hub, Vector3d(0.02, 0.025, 0.02), 8, engine_part);
    AddBox(&m, hub, Vector3d(0.012, 0.005, 0.22), engine_part);
    AddBox(&m, hub, Vector3d(0.22, 0.005, 0.012), engine_part);
  }
  // Tail: horizontal stabiliser and fin.
  const double tail_y = length / 2 - rng->Uniform(0.1, 0.14);
  const double stab_span = span * rng->Uniform(0.3, 0.4);
  const double stab_chord = root_chord * rng->Uniform(0.5, 0.7);
  const bool t_tail = style == 2 && rng->Bernoulli(0.6);
  const double fin_height = rng->Uniform(0.12, 0.2);
  const double stab_z = t_tail ? tail_rise + fin_height : tail_rise;
  Mirrored(&m, [&] {
    std::vector<Ring> stab;
    for (int k = 0; k <= 1; ++k) {
      const double s = k;
      stab.push_back(AirfoilRingYZ(
          s * stab_span / 2, tail_y - stab_chord / 2 + 0.05 * s, stab_z,
          stab_chord * (1 - 0.4 * s), stab_chord * 0.1, 10));
    }
    AddLoft(&m, stab, wing_part, true, true);
  });
  const double fin_chord = stab_chord * 1.3;
  std::vector<Ring> fin;
  for (int k = 0; k <= 1; ++k) {
    const double s = k;
    fin.push_back(AirfoilRingXY(
        tail_rise + s * fin_height, tail_y - fin_chord / 2 + 0.08 * s,
        fin_chord * (1 - 0.45 * s), fin_chord * 0.1, 10));
  }
  AddLoft(&m, fin, body, true, true);
  return m;
}

// ------------------------------------------------------------------ bicycle
Mesh MakeBicycle(util::Random* rng, int instance) {
  Mesh m;
  const int frame = m.AddPart("frame", Material::kPaint);
  const int tyre = m.AddPart("tyre", Material::kRubber);
  const int metal = m.AddPart("metal", Material::kMetal);
  const int saddle = m.AddPart("saddle", Material::kRubber);

  const double rw = rng->Uniform(0.14, 0.22);
  const double wb = rng->Uniform(0.52, 0.72);
  const double tube = rng->Uniform(0.01, 0.016);
  const Vector3d front(0, -wb / 2, rw), rear(0, wb / 2, rw);
  for (const Vector3d& c : {front, rear}) {
    AddTorus(&m, c, Vector3d::UnitX(), rw - 0.012, 0.012, 28, 6, tyre);
    AddTorus(&m, c, Vector3d::UnitX(), rw - 0.03, 0.006, 28, 4, metal);
    const int spokes = 8;
    for (int s = 0; s < spokes; ++s) {
      const double a = kPi * s / spokes;
      const Vector3d d(0, std::cos(a), std::sin(a));
      AddCylinder(&m, c - d * (rw - 0.03), c + d * (rw - 0.03), 0.002, 0.002, 3,
                  metal);
    }
    AddCylinder(&m, c - Vector3d(0.03, 0, 0), c + Vector3d(0.03, 0, 0), 0.012,
                0.012, 8, metal);
  }
  const Vector3d bb(0, wb * rng->Uniform(0.05, 0.12), rw * 0.85);
  const Vector3d seat_top(0, bb.y() + rng->Uniform(0.08, 0.14),
                          rw + rng->Uniform(0.3, 0.38));
  const Vector3d head_top(0, -wb / 2 + rng->Uniform(0.1, 0.14),
                          seat_top.z() + rng->Uniform(-0.02, 0.04));
  const Vector3d head_bottom = head_top + Vector3d(0, -0.03, -0.09);
  const bool step_through = instance % 3 == 1;
  const Vector3d top_tube_rear =
      step_through ? (bb * 0.6 + seat_top * 0.4) : seat_top;
  AddCylinder(&m, top_tube_rear, step_through ? head_bottom : head_top, tube,
              tube, 8, frame);
  AddCylinder(&m, bb, head_bottom, tube * 1.2, tube * 1.2, 8, frame);
  AddCylinder(&m, bb, seat_top, tube, tube, 8, frame);
  AddCylinder(&m, head_bottom, head_top + Vector3d(0, 0.01, 0.02), tube * 1.2,
              tube * 1.2, 8, frame);
  Mirrored(&m, [&] {
    const Vector3d side(0.025, 0, 0);
    AddCylinder(&m, bb + side * 0.4, rear + side, tube * 0.7, tube * 0.7, 6,
                frame);
    AddCylinder(&m, seat_top + side * 0.3, rear + side, tube * 0.7, tube * 0.7,
                6, frame);
    AddCylinder(&m, head_bottom + side * 0.6, front + side, tube * 0.8,
                tube * 0.7, 6, frame);
    // Crank arm and pedal.
    AddCylinder(&m, bb + Vector3d(0.03, 0, 0), bb + Vector3d(0.05, 0.0, -0.08),
                0.006, 0.006, 6, metal);
    AddBox(&m, bb + Vector3d(0.07, 0, -0.08), Vector3d(0.04, 0.03, 0.01),
           metal);
  });
  AddCylinder(&m, bb - Vector3d(0.03, 0, 0), bb + Vector3d(0.03, 0, 0), 0.05,
              0.05, 16, metal);  // chain ring, centred for symmetry
  // Seat post and saddle.
  const Vector3d post_top = seat_top + Vector3d(0, 0.02, 0.06);
  AddCylinder(&m, seat_top, post_top, tube * 0.7, tube * 0.7, 6, metal);
  AddEllipsoid(&m, post_top + Vector3d(0, -0.01, 0.01),
               Vector3d(0.045, 0.1, 0.018), 10, saddle);
  // Stem and handlebar.
  const Vector3d stem_top = head_top + Vector3d(0, -0.02, 0.06);
  AddCylinder(&m, head_top, stem_top, tube, tube, 6, metal);
  const double bar = rng->Uniform(0.3, 0.56);
  const bool drops = instance % 2 == 1;
  AddCylinder(&m, stem_top - Vector3d(bar / 2, 0, 0),
              stem_top + Vector3d(bar / 2, 0, 0), 0.01, 0.01, 8, metal);
  Mirrored(&m, [&] {
    const Vector3d end = stem_top + Vector3d(bar / 2, 0, 0);
    if (drops) {
      AddCylinder(&m, end, end + Vector3d(0, -0.06, -0.08), 0.01, 0.01, 6,
                  saddle);
    } else {
      AddCylinder(&m, end - Vector3d(0.06, 0, 0), end, 0.014, 0.014, 8, saddle);
    }
  });
  return m;
}

// --------------------------------------------------------------------- boat
Mesh MakeBoat(util::Random* rng, int instance) {
  Mesh m;
  const int hull = m.AddPart("hull", Material::kPaint);
  const int deck = m.AddPart("cabin", Material::kTrim);
  const int glass = m.AddPart("windows", Material::kGlass);
  const int mast_part = m.AddPart("mast", Material::kMetal);
  const int sail_part = m.AddPart("sail", Material::kFabric);

  const int style = instance % 4;  // 0 motor, 1 sail, 2 ship, 3 rowing
  const double length = 1.0;
  const double beam = rng->Uniform(0.24, 0.4) * (style == 3 ? 0.9 : 1.0);
  const double depth =
      style == 2 ? rng->Uniform(0.14, 0.2) : rng->Uniform(0.08, 0.14);
  const double vee = rng->Uniform(0.5, 1.0);  // section fullness
  std::vector<Ring> rings;
  const double ts[] = {0.0, 0.04, 0.12, 0.25, 0.4, 0.6, 0.8, 0.93, 1.0};
  const int half = 7;
  for (double t : ts) {
    const double w = beam / 2 *
                     std::max(0.03, std::sqrt(std::min(1.0, t / 0.45))) *
                     (t > 0.8 ? 1 - 0.6 * (t - 0.8) : 1.0);
    const double sheer = depth * 0.35 * (1 - t) * (1 - t);
    const double deck_z = depth + sheer;
    const double keel_z = depth * 0.25 * (1 - t) * (1 - t) * (t < 0.2 ? 3 : 1);
    Ring ring;
    // Around the section: starboard deck edge, down to the keel, up to the
    // port deck edge (the closing segment is the deck line).
    for (int k = 0; k <= 2 * half; ++k) {
      const double a = kPi * k / (2 * half);  // 0 .. pi
      const double x = w * std::cos(a);
      const double s = std::pow(std::sin(a), vee);
      ring.emplace_back(x, -length / 2 + t * length,
                        deck_z - (deck_z - keel_z) * s);
    }
    rings.push_back(ring);
  }
  AddLoft(&m, rings, hull, true, true);
  const double deck_z = depth;
  if (style == 0 || style == 2) {
    const int levels = style == 2 ? rng->Int(2, 3) : 1;
    double z = deck_z;
    double cab_len = rng->Uniform(0.25, 0.4);
    double cab_w = beam * rng->Uniform(0.55, 0.75);
    double y0 = rng->Uniform(-0.05, 0.12);
    for (int l = 0; l < levels; ++l) {
      const double h = rng->Uniform(0.05, 0.08);
      AddBox(&m, Vector3d(0, y0, z + h / 2), Vector3d(cab_w, cab_len, h), deck);
      // Window bands on both sides and at the front.
      Mirrored(&m, [&] {
        AddBox(&m, Vector3d(cab_w / 2 + 0.002, y0, z + h * 0.6),
               Vector3d(0.004, cab_len * 0.8, h * 0.35), glass);
      });
      AddBox(&m, Vector3d(0, y0 - cab_len / 2 - 0.002, z + h * 0.6),
             Vector3d(cab_w * 0.8, 0.004, h * 0.35), glass);
      z += h;
      cab_len *= 0.7;
      cab_w *= 0.85;
      y0 += 0.02;
    }
    if (style == 2) {
      const double fr = rng->Uniform(0.025, 0.04);
      AddCylinder(&m, Vector3d(0, y0 + 0.08, deck_z),
                  Vector3d(0, y0 + 0.1, z + rng->Uniform(0.08, 0.14)), fr,
                  fr * 0.9, 12, mast_part);
    }
  } else if (style == 1) {
    const double mast_h = rng->Uniform(0.6, 0.9);
    const double mast_y = rng->Uniform(-0.15, 0.0);
    AddCylinder(&m, Vector3d(0, mast_y, deck_z),
                Vector3d(0, mast_y, deck_z + mast_h), 0.008, 0.006, 8,
                mast_part);
    const double boom = rng->Uniform(0.3, 0.42);
    AddCylinder(&m, Vector3d(0, mast_y, deck_z + 0.08),
                Vector3d(0, mast_y + boom, deck_z + 0.08), 0.006, 0.006, 6,
                mast_part);
    // Main sail: a thin triangular prism behind the mast.
    const double th = 0.003;
    auto tri = [&](double x) {
      return Ring{Vector3d(x, mast_y + 0.01, deck_z + 0.09),
                  Vector3d(x, mast_y + 0.01, deck_z + mast_h * 0.97),
                  Vector3d(x, mast_y + boom, deck_z + 0.09)};
    };
    AddLoft(&m, {tri(-th), tri(th)}, sail_part, true, true);
    if (rng->Bernoulli(0.6)) {  // jib in front of the mast
      auto jib = [&](double x) {
        return Ring{Vector3d(x, mast_y - 0.01, deck_z + mast_h * 0.85),
                    Vector3d(x, -length / 2 + 0.05, deck_z + 0.05),
                    Vector3d(x, mast_y - 0.01, deck_z + 0.06)};
      };
      AddLoft(&m, {jib(-th), jib(th)}, sail_part, true, true);
    }
  } else {
    // Rowing boat: thwarts.
    for (int k = 0; k < 3; ++k) {
      AddBox(&m, Vector3d(0, -0.2 + 0.2 * k, deck_z - 0.02),
             Vector3d(beam * 0.85, 0.05, 0.015), deck);
    }
  }
  return m;
}

// ------------------------------------------------------------------- bottle
Mesh MakeBottle(util::Random* rng, int instance) {
  Mesh m;
  const int body = m.AddPart("body", Material::kGlass);
  const int label = m.AddPart("label", Material::kTrim);
  const int cap = m.AddPart("cap", Material::kPaint);
  const int style = instance % 4;  // wine, water, beer, jar
  const double height = 1.0;
  const double r = rng->Uniform(0.12, 0.2) * (style == 3 ? 1.6 : 1.0);
  const double shoulder = style == 3   ? rng->Uniform(0.8, 0.88)
                          : style == 2 ? rng->Uniform(0.5, 0.62)
                                       : rng->Uniform(0.55, 0.72);
  const double neck_r = style == 3 ? r * 0.75 : r * rng->Uniform(0.28, 0.4);
  const double neck_start = shoulder + (style == 0 ? rng->Uniform(0.1, 0.16)
                                                   : rng->Uniform(0.06, 0.2));
  // Profile (z, radius).
  std::vector<std::pair<double, double>> profile = {
      {0.0, r * 0.9}, {0.015, r}, {shoulder, r}};
  const int steps = 5;
  for (int k = 1; k <= steps; ++k) {
    const double s = k / static_cast<double>(steps);
    const double z = shoulder + (neck_start - shoulder) * s;
    const double blend = 0.5 - 0.5 * std::cos(kPi * s);
    profile.push_back({z, r + (neck_r - r) * blend});
  }
  const double top = height * 0.94;
  profile.push_back({top, neck_r});
  std::vector<Ring> rings;
  for (const auto& [z, radius] : profile) {
    rings.push_back(
        CircleRing(Vector3d(0, 0, z), Vector3d::UnitZ(), radius, 20));
  }
  AddLoft(&m, rings, body, true, true);
  if (style == 1) {
    // Water bottles: ridges.
    for (int k = 0; k < 3; ++k) {
      const double z = shoulder * (0.2 + 0.25 * k);
      AddCylinder(&m, Vector3d(0, 0, z), Vector3d(0, 0, z + 0.02), r * 1.03,
                  r * 1.03, 20, body);
    }
  }
  if (style != 1 || rng->Bernoulli(0.5)) {
    const double z0 = shoulder * rng->Uniform(0.2, 0.4);
    const double z1 = shoulder * rng->Uniform(0.6, 0.9);
    AddCylinder(&m, Vector3d(0, 0, z0), Vector3d(0, 0, z1), r * 1.015,
                r * 1.015, 20, label);
  }
  AddCylinder(&m, Vector3d(0, 0, top - 0.01), Vector3d(0, 0, height),
              neck_r * 1.12, neck_r * 1.12, 16, cap);
  return m;
}

// ---------------------------------------------------------------------- bus
Mesh MakeBus(util::Random* rng, int instance) {
  Mesh m;
  const int body = m.AddPart("body", Material::kPaint);
  const int glass = m.AddPart("windows", Material::kGlass);
  const int tyre = m.AddPart("tyre", Material::kRubber);
  const int hub = m.AddPart("hub", Material::kMetal);
  const int stripe = m.AddPart("stripe", Material::kTrim);
  const int lights = m.AddPart("lights", Material::kLight);

  const double length = 1.0;
  const bool double_decker = instance % 4 == 3;
  const double width = rng->Uniform(0.2, 0.25);
  const double height =
      double_decker ? rng->Uniform(0.38, 0.43) : rng->Uniform(0.26, 0.33);
  const double clearance = rng->Uniform(0.03, 0.05);
  const double corner = rng->Uniform(0.01, 0.04);
  const double front_slope = rng->Uniform(0.0, 0.04);
  std::vector<Ring> rings;
  rings.push_back(RoundedRectRingXZ(-length / 2, width / 2 - 0.01,
                                    clearance + 0.01, height - front_slope,
                                    corner, 4));
  rings.push_back(RoundedRectRingXZ(-length / 2 + 0.01 + front_slope, width / 2,
                                    clearance, height, corner, 4));
  rings.push_back(RoundedRectRingXZ(length / 2 - 0.01, width / 2, clearance,
                                    height, corner, 4));
  rings.push_back(RoundedRectRingXZ(length / 2, width / 2 - 0.01,
                                    clearance + 0.01, height - 0.01, corner,
                                    4));
  AddLoft(&m, rings, body, true, true);
  const double wheel_r = rng->Uniform(0.05, 0.065);
  const double tyre_w = 0.04;
  const bool three_axles = rng->Bernoulli(0.25);
  std::vector<double> axles = {-length / 2 + rng->Uniform(0.14, 0.2),
                               length / 2 - rng->Uniform(0.18, 0.26)};
  if (three_axles) axles.push_back(axles[1] - 2.2 * wheel_r);
  Mirrored(&m, [&] {
    for (double y : axles) {
      AddWheel(&m, Vector3d(width / 2 - tyre_w / 2 + 0.004, y, wheel_r),
               wheel_r, tyre_w, tyre, hub, false);
    }
    // Side windows: a row per deck.
    const int decks = double_decker ? 2 : 1;
    const int n = rng->Int(5, 8);
    const double y_begin = -length / 2 + 0.12, y_end = length / 2 - 0.04;
    const double pitch = (y_end - y_begin) / n;
    for (int d = 0; d < decks; ++d) {
      const double z0 = height * (double_decker ? 0.3 + 0.35 * d : 0.5);
      const double z1 = z0 + height * (double_decker ? 0.25 : 0.33);
      for (int k = 0; k < n; ++k) {
        AddBox(&m,
               Vector3d(width / 2 + 0.002, y_begin + pitch * (k + 0.5),
                        (z0 + z1) / 2),
               Vector3d(0.004, pitch * 0.85, z1 - z0), glass);
      }
    }
    AddBox(&m, Vector3d(width / 2 + 0.001, 0, height * rng->Uniform(0.2, 0.35)),
           Vector3d(0.004, length * 0.96, height * 0.05), stripe);
    AddBox(&m, Vector3d(width * 0.35, -length / 2 - 0.002, clearance + 0.04),
           Vector3d(0.04, 0.004, 0.025), lights);
  });
  // Windscreen, destination sign, rear window.
  AddBox(&m, Vector3d(0, -length / 2 - 0.003, height * 0.62),
         Vector3d(width * 0.9, 0.004, height * (double_decker ? 0.3 : 0.45)),
         glass);
  AddBox(&m, Vector3d(0, -length / 2 - 0.003, height * 0.92),
         Vector3d(width * 0.6, 0.004, height * 0.07), lights);
  AddBox(&m, Vector3d(0, length / 2 + 0.002, height * 0.7),
         Vector3d(width * 0.7, 0.004, height * 0.25), glass);
  return m;
}

// ---------------------------------------------------------------------- car
Mesh MakeCar(util::Random* rng, int instance) {
  Mesh m;
  const int body = m.AddPart("body", Material::kPaint);
  const int glass = m.AddPart("windows", Material::kGlass);
  const int tyre = m.AddPart("tyre", Material::kRubber);
  const int hub = m.AddPart("hub", Material::kMetal);
  const int head = m.AddPart("headlights", Material::kLight);
  const int tail = m.AddPart("taillights", Material::kRedLight);
  const int grille = m.AddPart("grille", Material::kTrim);

  const int style = instance % 4;  // 0 sedan, 1 hatchback, 2 SUV, 3 van
  const double length = 1.0;
  const double width = rng->Uniform(0.4, 0.46);
  const double clearance =
      style == 2 ? rng->Uniform(0.08, 0.1) : rng->Uniform(0.045, 0.07);
  const double wheel_r =
      style == 2 ? rng->Uniform(0.09, 0.105) : rng->Uniform(0.07, 0.085);
  const double belt =
      clearance + (style == 2 || style == 3 ? rng->Uniform(0.2, 0.25)
                                            : rng->Uniform(0.15, 0.19));
  const double hood_drop = rng->Uniform(0.02, 0.06);
  const double trunk_drop = style == 0 ? rng->Uniform(0.0, 0.03) : 0.0;
  // Lower body: rounded sections along y from the front (-y) to the back.
  std::vector<Ring> rings;
  const double ts[] = {0.0, 0.02, 0.08, 0.25, 0.5, 0.75, 0.92, 0.98, 1.0};
  for (double t : ts) {
    double top = belt;
    if (t < 0.25) top = belt - hood_drop * (1 - t / 0.25);
    if (t > 0.8) top = belt - trunk_drop * (t - 0.8) / 0.2;
    double hw = width / 2;
    double z0 = clearance;
    if (t < 0.02 || t > 0.98) {
      hw -= 0.02;
      z0 += 0.015;
      top -= 0.02;
    }
    rings.push_back(
        RoundedRectRingXZ(-length / 2 + t * length, hw, z0, top, 0.03, 4));
  }
  AddLoft(&m, rings, body, true, true);
  // Cabin (glass) from the windscreen base to the rear window base, and a
  // roof slab on top.
  double ws, r0, r1, rw;  // windscreen base, roof start/end, rear base
  double cabin_h;
  switch (style) {
    case 0:
      ws = rng->Uniform(0.28, 0.34);
      r0 = ws + rng->Uniform(0.14, 0.18);
      r1 = r0 + rng->Uniform(0.2, 0.26);
      rw = r1 + rng->Uniform(0.1, 0.15);
      cabin_h = rng->Uniform(0.13, 0.16);
      break;
    case 1:
      ws = rng->Uniform(0.26, 0.32);
      r0 = ws + rng->Uniform(0.14, 0.18);
      r1 = rng->Uniform(0.82, 0.88);
      rw = rng->Uniform(0.93, 0.97);
      cabin_h = rng->Uniform(0.14, 0.17);
      break;
    case 2:
      ws = rng->Uniform(0.24, 0.3);
      r0 = ws + rng->Uniform(0.1, 0.14);
      r1 = rng->Uniform(0.9, 0.94);
      rw = rng->Uniform(0.95, 0.98);
      cabin_h = rng->Uniform(0.15, 0.19);
      break;
    default:
      ws = rng->Uniform(0.08, 0.14);
      r0 = ws + rng->Uniform(0.1, 0.14);
      r1 = rng->Uniform(0.93, 0.96);
      rw = 0.98;
      cabin_h = rng->Uniform(0.16, 0.2);
      break;
  }
  auto y_of = [&](double t) { return -length / 2 + t * length; };
  const double roof = belt + cabin_h;
  const double cabin_hw = width / 2 - 0.015;
  const double taper = rng->Uniform(0.78, 0.9);
  const double belt_at_rw = belt - trunk_drop * std::max(0.0, rw - 0.8) / 0.2;
  std::vector<Ring> cabin = {
      TaperedRingXZ(y_of(ws), cabin_hw, belt - 0.02, belt, 0.005, 1.0, 3),
      TaperedRingXZ(y_of(r0), cabin_hw, belt - 0.02, roof, 0.02, taper, 3),
      TaperedRingXZ(y_of(r1), cabin_hw, belt_at_rw - 0.02, roof, 0.02, taper,
                    3),
      TaperedRingXZ(y_of(rw), cabin_hw, belt_at_rw - 0.02, belt_at_rw, 0.005,
                    1.0, 3)};
  AddLoft(&m, cabin, glass, true, true);
  AddBox(
      &m, Vector3d(0, (y_of(r0) + y_of(r1)) / 2, roof - 0.008),
      Vector3d(2 * cabin_hw * taper + 0.006, y_of(r1) - y_of(r0) + 0.01, 0.018),
      body);
  // Wheels and lights.
  const double front_axle = y_of(rng->Uniform(0.16, 0.2));
  const double rear_axle = y_of(rng->Uniform(0.78, 0.84));
  const double tyre_w = rng->Uniform(0.06, 0.075);
  Mirrored(&m, [&] {
    for (double y : {front_axle, rear_axle}) {
      AddWheel(&m, Vector3d(width / 2 - tyre_w / 2 + 0.008, y, wheel_r),
               wheel_r, tyre_w, tyre, hub, false);
    }
    const double light_z = belt - hood_drop - 0.03;
    AddBox(&m, Vector3d(width * 0.33, -length / 2 + 0.012, light_z),
           Vector3d(width * rng->Uniform(0.14, 0.22), 0.03, 0.03), head);
    AddBox(&m, Vector3d(width * 0.36, length / 2 - 0.012, belt - 0.04),
           Vector3d(width * 0.16, 0.03, 0.035), tail);
  });
  AddBox(&m, Vector3d(0, -length / 2 + 0.008, belt - hood_drop - 0.05),
         Vector3d(width * rng->Uniform(0.3, 0.5), 0.02, 0.05), grille);
  // Bumpers.
  AddBox(&m, Vector3d(0, -length / 2 + 0.01, clearance + 0.02),
         Vector3d(width - 0.03, 0.03, 0.035), grille);
  AddBox(&m, Vector3d(0, length / 2 - 0.01, clearance + 0.02),
         Vector3d(width - 0.03, 0.03, 0.035), grille);
  return m;
}

// -------------------------------------------------------------------- chair
Mesh MakeChair(util::Random* rng, int instance) {
  Mesh m;
  const int frame = m.AddPart("frame", Material::kWood);
  const int seat_part = m.AddPart("seat", Material::kFabric);
  const int metal = m.AddPart("base", Material::kMetal);
  const int style = instance % 4;  // 0 four legs, 1 office, 2 slatted, 3 arm
  const double w = rng->Uniform(0.42, 0.52);
  const double d = rng->Uniform(0.4, 0.5);
  const double h = rng->Uniform(0.42, 0.48);
  const double th = rng->Uniform(0.03, 0.06);
  const double back_h = rng->Uniform(0.35, 0.55);
  const double lean = rng->Uniform(0.0, 0.08);
  AddBox(&m, Vector3d(0, 0, h - th / 2), Vector3d(w, d, th), seat_part);
  if (style == 1) {
    AddCylinder(&m, Vector3d(0, 0, 0.08), Vector3d(0, 0, h - th), 0.025, 0.025,
                10, metal);
    for (int k = 0; k < 5; ++k) {
      const double a = 2 * kPi * k / 5;  // k = 0 points to the front (-y)
      const Vector3d tip(0.28 * std::sin(a), -0.28 * std::cos(a), 0.04);
      AddCylinder(&m, Vector3d(0, 0, 0.08), tip, 0.018, 0.014, 6, metal);
      AddEllipsoid(&m, tip - Vector3d(0, 0, 0.015),
                   Vector3d(0.025, 0.025, 0.025), 8, metal);
    }
  } else {
    const double leg = rng->Uniform(0.025, 0.04);
    const bool round_legs = rng->Bernoulli(0.5);
    Mirrored(&m, [&] {
      for (double y : {-d / 2 + leg, d / 2 - leg}) {
        const Vector3d top(w / 2 - leg, y, h - th);
        const Vector3d foot(w / 2 - leg + 0.02, y + (y < 0 ? -0.02 : 0.02), 0);
        if (round_legs) {
          AddCylinder(&m, foot, top, leg * 0.5, leg * 0.6, 8, frame);
        } else {
          AddBox(&m, (foot + top) / 2, Vector3d(leg, leg, h - th), frame);
        }
      }
      if (style == 3) {  // arm rests
        AddBox(&m, Vector3d(w / 2 - 0.02, 0, h + 0.2),
               Vector3d(0.04, d * 0.9, 0.03), frame);
        AddBox(&m, Vector3d(w / 2 - 0.02, -d / 2 + 0.06, h + 0.1),
               Vector3d(0.03, 0.03, 0.2), frame);
      }
    });
  }
  // Back rest at +y, leaning back by `lean`.
  const double back_y = d / 2 - 0.02;
  if (style == 2) {
    Mirrored(&m, [&] {
      AddBox(&m, Vector3d(w / 2 - 0.02, back_y + lean / 2, h + back_h / 2),
             Vector3d(0.035, 0.03, back_h), frame);
    });
    const int slats = rng->Int(2, 4);
    for (int k = 0; k < slats; ++k) {
      const double z = h + back_h * (0.35 + 0.6 * k / std::max(1, slats - 1));
      AddBox(&m, Vector3d(0, back_y + lean * (z - h) / back_h, z),
             Vector3d(w - 0.04, 0.02, 0.05), frame);
    }
  } else {
    std::vector<Ring> back;
    for (int k = 0; k <= 1; ++k) {
      const double z = h + (k == 0 ? 0.0 : back_h);
      const double y = back_y + lean * k;
      const double hw = w / 2 * (k == 0 ? 1.0 : rng->Uniform(0.85, 1.05));
      back.push_back(RoundedRectRingXY(z, hw, 0.02, 0.015, 3, y));
    }
    AddLoft(&m, back, seat_part, true, true);
  }
  return m;
}

// -------------------------------------------------------------- diningtable
Mesh MakeDiningTable(util::Random* rng, int instance) {
  Mesh m;
  const int top_part = m.AddPart("top", Material::kWood);
  const int leg_part = m.AddPart("legs", Material::kTrim);
  const int style = instance % 4;  // 0 four legs, 1 round pedestal,
                                   // 2 trestle, 3 legs with apron
  const double length =
      style == 1 ? rng->Uniform(1.0, 1.3) : rng->Uniform(1.3, 1.9);
  const double depth =
      style == 1 ? length * rng->Uniform(0.6, 1.0) : rng->Uniform(0.75, 1.0);
  const double height = rng->Uniform(0.72, 0.78);
  const double th = rng->Uniform(0.03, 0.06);
  if (style == 1) {
    Ring top0, top1;
    const int n = 28;
    for (int k = 0; k < n; ++k) {
      const double a = 2 * kPi * k / n;
      top0.emplace_back(length / 2 * std::sin(a), depth / 2 * std::cos(a),
                        height - th);
      top1.emplace_back(length / 2 * std::sin(a), depth / 2 * std::cos(a),
                        height);
    }
    AddLoft(&m, {top0, top1}, top_part, true, true);
    AddCylinder(&m, Vector3d(0, 0, 0.05), Vector3d(0, 0, height - th), 0.05,
                0.07, 12, leg_part);
    AddCylinder(&m, Vector3d(0, 0, 0), Vector3d(0, 0, 0.05), 0.3, 0.25, 16,
                leg_part);
    return m;
  }
  const double corner = rng->Uniform(0.0, 0.1);
  AddLoft(&m,
          {RoundedRectRingXY(height - th, length / 2, depth / 2, corner, 4),
           RoundedRectRingXY(height, length / 2, depth / 2, corner, 4)},
          top_part, true, true);
  const double leg = rng->Uniform(0.05, 0.08);
  const double inset = rng->Uniform(0.04, 0.12);
  if (style == 2) {
    Mirrored(&m, [&] {
      const double x = length / 2 - inset - 0.1;
      AddBox(&m, Vector3d(x, 0, (height - th) / 2),
             Vector3d(leg, leg * 1.5, height - th), leg_part);
      AddBox(&m, Vector3d(x, 0, 0.03), Vector3d(leg * 1.4, depth * 0.8, 0.06),
             leg_part);
      AddBox(&m, Vector3d(x, 0, height - th - 0.03),
             Vector3d(leg * 1.2, depth * 0.8, 0.05), leg_part);
    });
    AddBox(&m, Vector3d(0, 0, 0.25),
           Vector3d(length - 2 * inset - 0.2, 0.04, 0.05), leg_part);
    return m;
  }
  const bool tapered = rng->Bernoulli(0.5);
  Mirrored(&m, [&] {
    for (double y : {-depth / 2 + inset, depth / 2 - inset}) {
      const double x = length / 2 - inset;
      if (tapered) {
        AddCylinder(&m, Vector3d(x, y, 0), Vector3d(x, y, height - th),
                    leg * 0.35, leg * 0.55, 8, leg_part);
      } else {
        AddBox(&m, Vector3d(x, y, (height - th) / 2),
               Vector3d(leg, leg, height - th), leg_part);
      }
    }
    if (style == 3) {
      AddBox(&m, Vector3d(length / 2 - inset, 0, height - th - 0.05),
             Vector3d(0.025, depth - 2 * inset, 0.1), leg_part);
    }
  });
  if (style == 3) {
    for (double y : {-depth / 2 + inset, depth / 2 - inset}) {
      AddBox(&m, Vector3d(0, y, height - th - 0.05),
             Vector3d(length - 2 * inset, 0.025, 0.1), leg_part);
    }
  }
  return m;
}

// ---------------------------------------------------------------- motorbike
Mesh MakeMotorbike(util::Random* rng, int instance) {
  Mesh m;
  const int body = m.AddPart("body", Material::kPaint);
  const int tyre = m.AddPart("tyre", Material::kRubber);
  const int metal = m.AddPart("metal", Material::kMetal);
  const int seat = m.AddPart("seat", Material::kRubber);
  const int light = m.AddPart("headlight", Material::kLight);
  const int style = instance % 3;  // 0 street, 1 sport (fairing), 2 cruiser
  const double rw = rng->Uniform(0.13, 0.2);
  const double tw = rng->Uniform(0.05, 0.1);
  const double wb = rng->Uniform(0.55, 0.78);
  const Vector3d front(0, -wb / 2, rw), rear(0, wb / 2, rw);
  for (const Vector3d& c : {front, rear}) {
    AddTorus(&m, c, Vector3d::UnitX(), rw - tw / 2, tw / 2, 24, 8, tyre);
    AddCylinder(&m, c - Vector3d(tw * 0.3, 0, 0), c + Vector3d(tw * 0.3, 0, 0),
                rw - tw, rw - tw, 16, metal);
  }
  const double tank_z = rw * 2 + rng->Uniform(0.05, 0.1);
  // Engine block between the wheels.
  AddBox(&m, Vector3d(0, 0.0, rw * 1.1),
         Vector3d(rng->Uniform(0.12, 0.18), 0.22, rw * 1.1), metal);
  // Tank and seat.
  AddEllipsoid(&m, Vector3d(0, -0.06, tank_z),
               Vector3d(0.1, rng->Uniform(0.13, 0.17), 0.07), 14, body);
  AddBox(&m, Vector3d(0, 0.16, tank_z - (style == 2 ? 0.05 : 0.0)),
         Vector3d(0.14, rng->Uniform(0.2, 0.26), 0.05), seat);
  // Rear frame to the rear axle, and the rear fender.
  AddBox(&m, Vector3d(0, wb / 2 - 0.04, rw + 0.1), Vector3d(0.08, 0.2, 0.06),
         body);
  // Front fork and handle bar.
  const Vector3d head(0, -wb / 2 + rng->Uniform(0.1, 0.16), tank_z + 0.08);
  Mirrored(&m, [&] {
    AddCylinder(&m, front + Vector3d(tw / 2 + 0.01, 0, 0),
                head + Vector3d(0.05, 0, 0), 0.015, 0.018, 8, metal);
    // Exhaust on both sides (real bikes vary; symmetric here).
    AddCylinder(&m, Vector3d(0.09, -0.02, rw * 0.7),
                Vector3d(0.1, wb / 2 + 0.05, rw * 0.95), 0.025, 0.03, 10,
                metal);
  });
  const double bar = rng->Uniform(0.42, 0.78);
  AddCylinder(&m, head - Vector3d(bar / 2, 0, 0) + Vector3d(0, 0.03, 0.04),
              head + Vector3d(bar / 2, 0, 0) + Vector3d(0, 0.03, 0.04), 0.012,
              0.012, 8, metal);
  AddEllipsoid(&m, head + Vector3d(0, -0.05, -0.03), Vector3d(0.05, 0.03, 0.05),
               10, light);
  // Front fender.
  AddBox(&m, front + Vector3d(0, 0, rw + 0.01), Vector3d(tw + 0.02, 0.2, 0.02),
         body);
  if (style == 1) {
    AddEllipsoid(&m, head + Vector3d(0, 0.02, -0.05),
                 Vector3d(0.13, 0.12, 0.13), 14, body);
    AddBox(&m, Vector3d(0, 0.0, rw * 1.1), Vector3d(0.2, 0.3, rw * 0.9),
           body);  // lower fairing
  }
  return m;
}

// --------------------------------------------------------------------- sofa
Mesh MakeSofa(util::Random* rng, int instance) {
  Mesh m;
  const int fabric = m.AddPart("upholstery", Material::kPaint);
  const int cushion = m.AddPart("cushions", Material::kFabric);
  const int legs = m.AddPart("legs", Material::kWood);
  const double width = rng->Uniform(1.4, 2.3);
  const double depth = rng->Uniform(0.8, 1.0);
  const double leg_h = rng->Uniform(0.03, 0.12);
  const double seat_h = rng->Uniform(0.38, 0.46);
  const double back_h = rng->Uniform(0.75, 0.95);
  const double arm_w = rng->Uniform(0.1, 0.22);
  const double arm_h = seat_h + rng->Uniform(0.1, 0.25);
  const double back_d = rng->Uniform(0.15, 0.25);
  const bool arms = rng->Bernoulli(0.85);
  const double inner = arms ? width / 2 - arm_w : width / 2;
  // Base and back.
  AddBox(&m, Vector3d(0, 0, (leg_h + seat_h - 0.1) / 2 + leg_h / 2),
         Vector3d(2 * inner, depth, seat_h - 0.1 - leg_h), fabric);
  AddLoft(&m,
          {RoundedRectRingXY(leg_h, width / 2, back_d / 2, 0.03, 3,
                             depth / 2 - back_d / 2),
           RoundedRectRingXY(back_h, width / 2, back_d / 2, 0.06, 3,
                             depth / 2 - back_d / 2)},
          fabric, true, true);
  if (arms) {
    Mirrored(&m, [&] {
      const int v0 = VertexCount(m);
      AddLoft(&m,
              {RoundedRectRingXY(leg_h, arm_w / 2, depth / 2, 0.03, 3, 0),
               RoundedRectRingXY(arm_h, arm_w / 2, depth / 2, 0.05, 3, 0)},
              fabric, true, true);
      for (int v = v0; v < VertexCount(m); ++v) {
        m.vertices[v].x() += width / 2 - arm_w / 2;
      }
    });
  }
  // Seat cushions.
  const int n = rng->Int(1, 3);
  const double cw = 2 * inner / n;
  for (int k = 0; k < n; ++k) {
    AddBox(&m, Vector3d(-inner + cw * (k + 0.5), -back_d / 2, seat_h - 0.05),
           Vector3d(cw - 0.015, depth - back_d, 0.1), cushion);
  }
  Mirrored(&m, [&] {
    for (double y : {-depth / 2 + 0.05, depth / 2 - 0.05}) {
      AddBox(&m, Vector3d(width / 2 - 0.06, y, leg_h / 2),
             Vector3d(0.04, 0.04, leg_h), legs);
    }
  });
  return m;
}

// -------------------------------------------------------------------- train
Mesh MakeTrain(util::Random* rng, int instance) {
  Mesh m;
  const int body = m.AddPart("body", Material::kPaint);
  const int glass = m.AddPart("windows", Material::kGlass);
  const int stripe = m.AddPart("stripe", Material::kTrim);
  const int bogie = m.AddPart("bogies", Material::kMetal);
  const int light = m.AddPart("lights", Material::kLight);
  const int style =
      instance % 3;  // 0 high speed nose, 1 flat front, 2 steam-ish
  const int cars = 1 + (instance / 3) % 2;
  const double width = rng->Uniform(0.1, 0.13);
  const double height = rng->Uniform(0.13, 0.17);
  const double clearance = 0.025;
  const double gap = 0.015;
  const double car_len = (1.0 - gap * (cars - 1)) / cars;
  for (int c = 0; c < cars; ++c) {
    const double y0 = -0.5 + c * (car_len + gap);
    const double y1 = y0 + car_len;
    const double roof_r = rng->Uniform(0.02, 0.04);
    std::vector<Ring> rings;
    if (c == 0 && style == 0) {
      // Streamlined nose: sections shrink towards the front.
      const double nose = rng->Uniform(0.12, 0.22);
      for (int k = 0; k <= 4; ++k) {
        const double s = k / 4.0;
        const double f = std::sqrt(std::max(0.05, s));
        rings.push_back(RoundedRectRingXZ(
            y0 + nose * s, width / 2 * (0.3 + 0.7 * f), clearance,
            clearance + (height - clearance) * (0.35 + 0.65 * f), roof_r, 4));
      }
    } else {
      rings.push_back(RoundedRectRingXZ(y0, width / 2 - 0.005, clearance,
                                        height - 0.01, roof_r, 4));
      rings.push_back(RoundedRectRingXZ(y0 + 0.01, width / 2, clearance, height,
                                        roof_r, 4));
    }
    rings.push_back(
        RoundedRectRingXZ(y1 - 0.01, width / 2, clearance, height, roof_r, 4));
    rings.push_back(RoundedRectRingXZ(y1, width / 2 - 0.005, clearance,
                                      height - 0.01, roof_r, 4));
    AddLoft(&m, rings, body, true, true);
    const double win_start = y0 + (c == 0 ? 0.2 : 0.05);
    const int n = std::max(2, static_cast<int>((y1 - 0.05 - win_start) / 0.06));
    const double pitch = (y1 - 0.05 - win_start) / n;
    Mirrored(&m, [&] {
      for (int k = 0; k < n; ++k) {
        AddBox(&m,
               Vector3d(width / 2 + 0.001, win_start + pitch * (k + 0.5),
                        height * 0.68),
               Vector3d(0.003, pitch * 0.7, height * 0.22), glass);
      }
      AddBox(&m, Vector3d(width / 2 + 0.0015, (y0 + y1) / 2, height * 0.4),
             Vector3d(0.003, car_len * 0.97, height * 0.08), stripe);
      for (double y : {y0 + 0.08, y1 - 0.08}) {
        AddBox(&m, Vector3d(width / 2 - 0.01, y, clearance * 0.8),
               Vector3d(0.015, 0.08, clearance * 1.4), bogie);
      }
    });
    if (style == 1 && c == cars - 1) {
      AddCylinder(&m, Vector3d(0, (y0 + y1) / 2 - 0.04, height),
                  Vector3d(0, (y0 + y1) / 2 + 0.02, height + 0.05), 0.003,
                  0.003, 4, bogie);  // pantograph arm
      AddBox(&m, Vector3d(0, (y0 + y1) / 2 + 0.02, height + 0.05),
             Vector3d(width * 0.6, 0.01, 0.004), bogie);
    }
  }
  // Front: windscreen and lights at -y.
  const double front_y = -0.5;
  if (style == 0) {
    AddEllipsoid(&m, Vector3d(0, front_y + 0.12, height * 0.78),
                 Vector3d(width * 0.32, 0.06, height * 0.12), 12, glass);
  } else {
    AddBox(&m, Vector3d(0, front_y - 0.001, height * 0.7),
           Vector3d(width * 0.8, 0.004, height * 0.25), glass);
  }
  Mirrored(&m, [&] {
    AddBox(&m,
           Vector3d(width * 0.3, front_y + (style == 0 ? 0.04 : 0.0) - 0.002,
                    height * 0.32),
           Vector3d(width * 0.15, 0.004, height * 0.07), light);
  });
  if (style == 2) {
    AddCylinder(&m, Vector3d(0, front_y + 0.08, height),
                Vector3d(0, front_y + 0.08, height + 0.05), 0.018, 0.022, 10,
                bogie);  // chimney
  }
  return m;
}

// ---------------------------------------------------------------- tvmonitor
Mesh MakeTvMonitor(util::Random* rng, int instance) {
  Mesh m;
  const int frame = m.AddPart("bezel", Material::kPaint);
  const int screen = m.AddPart("screen", Material::kGlass);
  const int stand = m.AddPart("stand", Material::kTrim);
  const int style = instance % 3;  // 0 flat with neck, 1 flat on feet, 2 CRT
  const double w = rng->Uniform(0.45, 0.95);
  const double aspect =
      style == 2 ? rng->Uniform(0.68, 0.82) : rng->Uniform(0.5, 0.8);
  const double h = w * aspect;
  const double bezel = rng->Uniform(0.01, 0.04);
  const double base_h =
      style == 1 ? rng->Uniform(0.03, 0.06) : rng->Uniform(0.08, 0.2);
  const double depth =
      style == 2 ? w * rng->Uniform(0.7, 0.9) : rng->Uniform(0.02, 0.05);
  const double z0 = style == 2 ? 0.0 : base_h;
  // Panel at y in [-depth/2, depth/2] for flat ones; CRT tapers backwards.
  if (style == 2) {
    const double front_d = w * 0.15;
    AddBox(&m, Vector3d(0, -depth / 2 + front_d / 2, h / 2),
           Vector3d(w, front_d, h), frame);
    AddLoft(&m,
            {RoundedRectRingXZ(-depth / 2 + front_d, w / 2 * 0.95, 0.02,
                               h * 0.97, 0.02, 3),
             RoundedRectRingXZ(depth / 2, w / 2 * 0.5, h * 0.15, h * 0.75, 0.03,
                               3)},
            frame, true, true);
  } else {
    AddBox(&m, Vector3d(0, 0, z0 + h / 2), Vector3d(w, depth, h), frame);
  }
  AddBox(&m, Vector3d(0, -depth / 2 - 0.002, z0 + h / 2),
         Vector3d(w - 2 * bezel, 0.004, h - 2 * bezel), screen);
  if (style == 0) {
    AddBox(&m, Vector3d(0, depth / 2 + 0.015, (base_h + 0.01) / 2 + h * 0.15),
           Vector3d(w * 0.08, 0.025, base_h + h * 0.3), stand);
    const double bw = rng->Uniform(0.2, 0.45);
    AddBox(&m, Vector3d(0, depth / 2, 0.006),
           Vector3d(bw, rng->Uniform(0.15, 0.25), 0.012), stand);
  } else if (style == 1) {
    Mirrored(&m, [&] {
      AddBox(&m, Vector3d(w * 0.35, 0, base_h / 2),
             Vector3d(0.03, 0.18, base_h), stand);
    });
  }
  return m;
}

}  // namespace

void NormalizeMesh(Mesh* mesh) {
  if (mesh->vertices.empty()) return;
  const Vector3d lo = mesh->Min(), hi = mesh->Max();
  Vector3d centre = (lo + hi) / 2;
  centre.x() = 0;
  const double extent = (hi - lo).maxCoeff();
  const double s = extent > 0 ? 1.0 / extent : 1.0;
  for (auto& v : mesh->vertices) v = (v - centre) * s;
}

Mesh MakeProceduralCad(int class_id, int instance, uint64_t seed) {
  // Body styles cycle with the instance index (instances 0..k-1 cover all
  // k styles); proportions come from the generator.
  util::Random rng(
      util::DeriveSeed({seed, 0xCAD, static_cast<uint64_t>(class_id),
                        static_cast<uint64_t>(instance)}));
  Mesh mesh;
  switch (class_id) {
    case 0:
      mesh = MakeAeroplane(&rng, instance);
      break;
    case 1:
      mesh = MakeBicycle(&rng, instance);
      break;
    case 2:
      mesh = MakeBoat(&rng, instance);
      break;
    case 3:
      mesh = MakeBottle(&rng, instance);
      break;
    case 4:
      mesh = MakeBus(&rng, instance);
      break;
    case 5:
      mesh = MakeCar(&rng, instance);
      break;
    case 6:
      mesh = MakeChair(&rng, instance);
      break;
    case 7:
      mesh = MakeDiningTable(&rng, instance);
      break;
    case 8:
      mesh = MakeMotorbike(&rng, instance);
      break;
    case 9:
      mesh = MakeSofa(&rng, instance);
      break;
    case 10:
      mesh = MakeTrain(&rng, instance);
      break;
    case 11:
      mesh = MakeTvMonitor(&rng, instance);
      break;
    default:
      return mesh;
  }
  NormalizeMesh(&mesh);
  return mesh;
}

std::vector<Mesh> MakeCadSet(int class_id, int count, uint64_t seed) {
  std::vector<Mesh> meshes;
  meshes.reserve(count);
  for (int k = 0; k < count; ++k) {
    meshes.push_back(MakeProceduralCad(class_id, k, seed));
  }
  return meshes;
}

}  // namespace posereg::render
