#include "airalign/data/synth_shade.h"

#include <algorithm>
#include <cmath>

#include "airalign/data/synth_noise.h"

namespace airalign::data::synth_detail {

namespace {

// The sun: compass bearing 135 deg (south-east), 55 deg above the horizon, in every scene (synth_scene.h).
const Vec3 kSun = normalize({std::sin(135 * M_PI / 180) * std::cos(55 * M_PI / 180),
                             std::cos(135 * M_PI / 180) * std::cos(55 * M_PI / 180), std::sin(55 * M_PI / 180)});
const Vec3 kHaze{0.72, 0.78, 0.86};
constexpr double kAmbient = 0.38, kSunPower = 0.85;
// Scene-independent orientation cues (synth_scene.h): the same colours in every scene.
const Vec3 kSouthBandColor{0.74, 0.30, 0.19};
const Vec3 kDoorColor{0.09, 0.09, 0.11};

Vec3 asphalt(double x, double y, uint64_t seed) {
  double n = value_noise2(x * 1.7, y * 1.7, seed + 7) * 0.6 + value_noise2(x / 9, y / 9, seed + 8) * 0.4;
  double g = 0.27 + 0.07 * n;
  return {g, g, g * 1.04};
}

Vec3 paving(double x, double y, uint64_t seed) {
  double fx = x / 1.5 - std::floor(x / 1.5), fy = y / 1.5 - std::floor(y / 1.5);
  double n = value_noise2(x / 4, y / 4, seed + 9);
  Vec3 c{0.66 + 0.06 * n, 0.64 + 0.06 * n, 0.60 + 0.06 * n};
  if (fx < 0.05 || fy < 0.05) c = c * 0.86;
  return c;
}

Vec3 ground_albedo(const Ground& g, double x, double y) {
  const double rw = g.road_half_width, ew_half = 3.5;
  double dx = std::abs(x - g.road_ns_x);
  // North-south road (wider) over the east-west road that ends at it (a T junction): orientation cues.
  if (dx <= rw) {
    if (dx < 0.12 && y - 9 * std::floor(y / 9) < 4.5 && std::abs(y - g.road_ew_y) > ew_half + 0.5)
      return {0.90, 0.90, 0.86};
    if (dx > rw - 0.38 && dx < rw - 0.22) return {0.88, 0.88, 0.84};
    return asphalt(x, y, g.seed);
  }
  double dy = std::abs(y - g.road_ew_y);
  if (dy <= ew_half && x < g.road_ns_x) {
    if (dy < 0.12 && x - 7 * std::floor(x / 7) < 3.5 && x < g.road_ns_x - rw - 0.5) return {0.90, 0.88, 0.60};
    return asphalt(x, y, g.seed);
  }
  if (dx <= rw + g.sidewalk || (dy <= ew_half + g.sidewalk && x < g.road_ns_x)) {
    double n = value_noise2(x / 2, y / 2, g.seed + 3);
    double v = 0.60 + 0.05 * n;
    return {v, v, v * 0.97};
  }
  if (x >= g.path_x0 && x <= g.path_x1 && y >= g.road_ew_y && y <= g.plaza.lo.y) return paving(x, y, g.seed);
  if (x >= g.plaza.lo.x && x <= g.plaza.hi.x && y >= g.plaza.lo.y && y <= g.plaza.hi.y) return paving(x, y, g.seed);
  if (g.parking && x >= g.parking_box.lo.x && x <= g.parking_box.hi.x && y >= g.parking_box.lo.y &&
      y <= g.parking_box.hi.y) {
    double lx = x - g.parking_box.lo.x, ly = y - g.parking_box.lo.y;
    double h = g.parking_box.hi.y - g.parking_box.lo.y;
    bool row = ly < 5.5 || ly > h - 5.5;
    double fx = lx / 2.7 - std::floor(lx / 2.7);
    if (row && fx < 0.06) return {0.85, 0.85, 0.82};
    return asphalt(x, y, g.seed) * 1.08;
  }
  double n1 = fbm2(x / 7, y / 7, g.seed + 11, 3), n2 = value_noise2(x / 45, y / 45, g.seed + 12);
  double fine = value_noise2(x * 1.3, y * 1.3, g.seed + 13);
  Vec3 c = mix(g.grass, g.grass2, std::clamp(n2 * 1.2 - 0.1, 0.0, 1.0));
  return c * (0.78 + 0.35 * n1 + 0.08 * fine);
}

Vec3 wall_albedo(const Material& m, const Convex& c, int face, Vec3 p) {
  Vec3 n = c.n[face];
  Vec3 t{-n.y, n.x, 0};
  // Extent of the wall along its tangent, from the block's footprint.
  double u0 = kInf, u1 = -kInf;
  for (double x : {c.box.lo.x, c.box.hi.x})
    for (double y : {c.box.lo.y, c.box.hi.y}) {
      double u = t.x * x + t.y * y;
      u0 = std::min(u0, u), u1 = std::max(u1, u);
    }
  double u = t.x * p.x + t.y * p.y - u0, len = u1 - u0;
  double z = p.z - c.box.lo.z, top = c.box.hi.z - c.box.lo.z;
  Vec3 col = m.color * (0.93 + 0.12 * value_noise2(u / 3, z / 3, 5));
  if (!m.windows || m.kind != MaterialKind::Wall) return col;
  const bool south = n.y < -0.9;
  if (c.entrance && south && std::abs(p.x - 0.5 * (c.box.lo.x + c.box.hi.x)) < 2.0 && z < 2.9) return kDoorColor;
  double fh = m.floor_h;
  double k = std::floor(z / fh), zin = z - k * fh;
  if (south && zin > fh - 0.35 && z < top - 0.4) return kSouthBandColor;
  if (m.win_spacing <= 0) return col;
  int nwin = static_cast<int>(std::floor((len - 1.0) / m.win_spacing));
  if (nwin < 1 || zin < 0.9 || zin > fh - 0.75 || z > top - 0.6) return col;
  double off = (len - nwin * m.win_spacing) / 2;
  double q = (u - off) / m.win_spacing;
  double idx = std::floor(q);
  if (idx < 0 || idx >= nwin) return col;
  double fu = q - idx;
  if (std::abs(fu - 0.5) > m.win_frac / 2) return col;
  if (std::abs(fu - 0.5) > m.win_frac / 2 - 0.05 || zin < 1.0 || zin > fh - 0.85) return col * 1.08;  // frame
  double var = hash01(static_cast<int64_t>(idx), static_cast<int64_t>(k), face, 17);
  return m.color2 * (0.8 + 0.5 * var);
}

}  // namespace

Vec3 shade(const Scene& s, const Hit& h, const Vec3& dir) {
  Vec3 albedo;
  double gloss = 0;
  if (h.ref == -1) {
    albedo = ground_albedo(s.ground, h.p.x, h.p.y);
  } else if (h.ref >= 0) {
    const Convex& c = s.convexes[static_cast<size_t>(h.ref)];
    const Material& m = s.materials[static_cast<size_t>(c.mat[h.face])];
    switch (m.kind) {
      case MaterialKind::Wall:
        albedo = wall_albedo(m, c, h.face, h.p);
        gloss = albedo.x < 0.35 && albedo.z > albedo.x ? 0.06 : 0.0;  // glass
        break;
      case MaterialKind::FlatRoof: {
        double e = std::min({h.p.x - c.box.lo.x, c.box.hi.x - h.p.x, h.p.y - c.box.lo.y, c.box.hi.y - h.p.y});
        albedo = e < 0.5 ? m.color2 : m.color * (0.85 + 0.25 * fbm2(h.p.x / 2, h.p.y / 2, 21, 2));
        break;
      }
      case MaterialKind::TileRoof: {
        double z = h.p.z / 0.4;
        albedo = m.color * (0.85 + 0.2 * value_noise2(h.p.x + h.p.y, z, 23));
        if (z - std::floor(z) < 0.15) albedo = m.color2;
        break;
      }
      case MaterialKind::Foliage:
      case MaterialKind::Trunk:
      case MaterialKind::Canopy:
      case MaterialKind::Door:
        albedo = m.color;
        break;
    }
  } else {
    const Sphere& sp = s.spheres[static_cast<size_t>(-h.ref - 2)];
    const Material& m = s.materials[static_cast<size_t>(sp.mat)];
    double n = value_noise3(h.p.x / 0.9, h.p.y / 0.9, h.p.z / 0.9, 31);
    albedo = m.color * (0.65 + 0.6 * n);
  }
  Vec3 n = h.n;
  double ndl = dot(n, kSun);
  double lit = 0;
  if (ndl > 0) {
    Ray sr = make_ray(h.p + n * 1e-4 + kSun * 1e-4, kSun);
    double tb = kInf;
    int ref = 0, face = 0;
    lit = traverse(s, sr, tb, ref, face, true) ? 0.0 : ndl;
  }
  double amb = kAmbient * (0.72 + 0.28 * n.z);
  Vec3 col = albedo * (amb + kSunPower * lit) + kSky * gloss;
  double f = 1 - std::exp(-h.t / 2600.0);
  (void)dir;
  return mix(col, kHaze, f);
}

}  // namespace airalign::data::synth_detail
