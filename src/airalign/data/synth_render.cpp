#include "airalign/data/synth_render.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string_view>

namespace airalign::data::synth_detail {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kEps = 1e-7;

Vec3 operator+(Vec3 a, Vec3 b) {
  return {a.x + b.x, a.y + b.y, a.z + b.z};
}
Vec3 operator-(Vec3 a, Vec3 b) {
  return {a.x - b.x, a.y - b.y, a.z - b.z};
}
Vec3 operator*(Vec3 a, double s) {
  return {a.x * s, a.y * s, a.z * s};
}
double dot(Vec3 a, Vec3 b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
Vec3 normalize(Vec3 a) {
  return a * (1.0 / std::sqrt(dot(a, a)));
}
Vec3 mix(Vec3 a, Vec3 b, double t) {
  return a * (1 - t) + b * t;
}
Vec3 clamp01(Vec3 a) {
  return {std::clamp(a.x, 0.0, 1.0), std::clamp(a.y, 0.0, 1.0), std::clamp(a.z, 0.0, 1.0)};
}

// ---- deterministic randomness (no std:: distributions: their output differs between standard libraries) ----------

uint64_t splitmix(uint64_t& s) {
  uint64_t z = (s += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

struct Rng {
  uint64_t s;
  explicit Rng(uint64_t seed) : s(seed) {}
  double uniform() { return static_cast<double>(splitmix(s) >> 11) * 0x1.0p-53; }
  double range(double a, double b) { return a + (b - a) * uniform(); }
  int int_range(int a, int b) { return a + static_cast<int>(splitmix(s) % static_cast<uint64_t>(b - a + 1)); }
  bool chance(double p) { return uniform() < p; }
  Vec3 jitter(Vec3 c, double amount) {
    return clamp01({c.x + range(-amount, amount), c.y + range(-amount, amount), c.z + range(-amount, amount)});
  }
};

uint64_t hash_u64(uint64_t x) {
  uint64_t s = x;
  return splitmix(s);
}

// One multiply-xorshift mix per lattice point: the noise is evaluated ~20 times per sample, so it must be cheap.
double hash01(int64_t x, int64_t y, int64_t z, uint64_t seed) {
  uint64_t h = seed ^ (static_cast<uint64_t>(x) * 0x9E3779B97F4A7C15ull) ^
               (static_cast<uint64_t>(y) * 0xC2B2AE3D27D4EB4Full) ^ (static_cast<uint64_t>(z) * 0x165667B19E3779F9ull);
  h ^= h >> 31;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 29;
  h *= 0x94D049BB133111EBull;
  h ^= h >> 32;
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

double smooth(double t) {
  return t * t * (3 - 2 * t);
}

double value_noise2(double x, double y, uint64_t seed) {
  double fx = std::floor(x), fy = std::floor(y);
  auto ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
  double tx = smooth(x - fx), ty = smooth(y - fy);
  double a = hash01(ix, iy, 0, seed), b = hash01(ix + 1, iy, 0, seed);
  double c = hash01(ix, iy + 1, 0, seed), d = hash01(ix + 1, iy + 1, 0, seed);
  return (a + (b - a) * tx) * (1 - ty) + (c + (d - c) * tx) * ty;
}

double value_noise3(double x, double y, double z, uint64_t seed) {
  double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
  auto ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy), iz = static_cast<int64_t>(fz);
  double tx = smooth(x - fx), ty = smooth(y - fy), tz = smooth(z - fz);
  double v[2];
  for (int k = 0; k < 2; ++k) {
    double a = hash01(ix, iy, iz + k, seed), b = hash01(ix + 1, iy, iz + k, seed);
    double c = hash01(ix, iy + 1, iz + k, seed), d = hash01(ix + 1, iy + 1, iz + k, seed);
    v[k] = (a + (b - a) * tx) * (1 - ty) + (c + (d - c) * tx) * ty;
  }
  return v[0] + (v[1] - v[0]) * tz;
}

double fbm2(double x, double y, uint64_t seed, int octaves) {
  double sum = 0, amp = 0.5, norm = 0;
  for (int o = 0; o < octaves; ++o) {
    sum += amp * value_noise2(x, y, seed + static_cast<uint64_t>(o) * 1013);
    norm += amp;
    x *= 2.03;
    y *= 2.03;
    amp *= 0.5;
  }
  return sum / norm;
}

uint64_t scene_seed(uint64_t seed, const std::string& split, int index) {
  uint64_t h = 0xcbf29ce484222325ull;  // FNV-1a over the split name, then mixed with the run seed and the index
  for (unsigned char c : split) h = (h ^ c) * 0x100000001b3ull;
  return hash_u64(hash_u64(seed) ^ h ^ hash_u64(static_cast<uint64_t>(index) + 0x51ed2701ull));
}

// ---- scene building ------------------------------------------------------------------------------------------------

struct Block {
  double x0, x1, y0, y1, h;  // footprint and wall height
  int floors;
  std::string roof;  // "flat" | "gable" | "pyramid"
  double rise = 0;
  bool ridge_along_x = true;
  int wall_mat = 0;
  std::string role;  // "main" | "wing" | "tower" | "outbuilding"
};

struct Builder {
  Scene& s;

  int material(Material m) {
    s.materials.push_back(m);
    return static_cast<int>(s.materials.size()) - 1;
  }

  void add_face(Convex& c, Vec3 n, Vec3 through, int mat) {
    n = normalize(n);
    c.n[c.faces] = n;
    c.d[c.faces] = dot(n, through);
    c.mat[c.faces] = mat;
    ++c.faces;
  }

  Convex& box(double x0, double x1, double y0, double y1, double z0, double z1, int wall, int top, int group) {
    Convex c;
    add_face(c, {1, 0, 0}, {x1, 0, 0}, wall);
    add_face(c, {-1, 0, 0}, {x0, 0, 0}, wall);
    add_face(c, {0, 1, 0}, {0, y1, 0}, wall);
    add_face(c, {0, -1, 0}, {0, y0, 0}, wall);
    add_face(c, {0, 0, 1}, {0, 0, z1}, top);
    add_face(c, {0, 0, -1}, {0, 0, z0}, wall);
    c.box = {{x0, y0, z0}, {x1, y1, z1}};
    c.is_box = true;
    c.group = group;
    s.convexes.push_back(c);
    return s.convexes.back();
  }

  // Gable roof over [x0,x1]x[y0,y1] from z0, ridge `rise` above, along x or y; the triangular ends use `end_mat`.
  void gable(double x0, double x1, double y0, double y1, double z0, double rise, bool along_x, int roof_mat,
             int end_mat, int group) {
    Convex c;
    if (along_x) {
      double half = (y1 - y0) / 2;
      add_face(c, {1, 0, 0}, {x1, 0, 0}, end_mat);
      add_face(c, {-1, 0, 0}, {x0, 0, 0}, end_mat);
      add_face(c, {0, -rise, half}, {0, y0, z0}, roof_mat);
      add_face(c, {0, rise, half}, {0, y1, z0}, roof_mat);
    } else {
      double half = (x1 - x0) / 2;
      add_face(c, {0, 1, 0}, {0, y1, 0}, end_mat);
      add_face(c, {0, -1, 0}, {0, y0, 0}, end_mat);
      add_face(c, {-rise, 0, half}, {x0, 0, z0}, roof_mat);
      add_face(c, {rise, 0, half}, {x1, 0, z0}, roof_mat);
    }
    add_face(c, {0, 0, -1}, {0, 0, z0}, roof_mat);
    c.box = {{x0, y0, z0}, {x1, y1, z0 + rise}};
    c.group = group;
    s.convexes.push_back(c);
  }

  void pyramid(double x0, double x1, double y0, double y1, double z0, double rise, int roof_mat, int group) {
    Convex c;
    double hx = (x1 - x0) / 2, hy = (y1 - y0) / 2;
    add_face(c, {rise, 0, hx}, {x1, 0, z0}, roof_mat);
    add_face(c, {-rise, 0, hx}, {x0, 0, z0}, roof_mat);
    add_face(c, {0, rise, hy}, {0, y1, z0}, roof_mat);
    add_face(c, {0, -rise, hy}, {0, y0, z0}, roof_mat);
    add_face(c, {0, 0, -1}, {0, 0, z0}, roof_mat);
    c.box = {{x0, y0, z0}, {x1, y1, z0 + rise}};  // every slope reaches z0 + rise at the centre
    c.group = group;
    s.convexes.push_back(c);
  }
};

const Vec3 kWallPalette[] = {
    {0.86, 0.81, 0.69}, {0.87, 0.87, 0.85}, {0.70, 0.70, 0.70}, {0.80, 0.70, 0.52},
    {0.62, 0.34, 0.26}, {0.88, 0.80, 0.56}, {0.62, 0.68, 0.74}, {0.82, 0.61, 0.50},
    {0.52, 0.52, 0.54}, {0.76, 0.68, 0.58}, {0.70, 0.76, 0.66}, {0.55, 0.42, 0.34},
};
const Vec3 kGlassPalette[] = {{0.13, 0.17, 0.24}, {0.18, 0.21, 0.22}, {0.10, 0.13, 0.17}, {0.20, 0.25, 0.32}};
const Vec3 kTilePalette[] = {{0.56, 0.25, 0.18}, {0.31, 0.31, 0.34}, {0.36, 0.50, 0.45}, {0.46, 0.31, 0.21}};
// Scene-independent orientation cues (synth_render.h): the same colours in every scene.
const Vec3 kCanopyColor{0.78, 0.12, 0.10};
const Vec3 kSouthBandColor{0.74, 0.30, 0.19};
const Vec3 kDoorColor{0.09, 0.09, 0.11};

template <size_t N>
Vec3 pick(Rng& r, const Vec3 (&palette)[N]) {
  return palette[static_cast<size_t>(r.int_range(0, static_cast<int>(N) - 1))];
}

nlohmann::ordered_json vec_json(Vec3 v) {
  return {v.x, v.y, v.z};
}

bool overlaps(const Aabb& a, const Aabb& b, double margin) {
  return a.lo.x - margin < b.hi.x && b.lo.x - margin < a.hi.x && a.lo.y - margin < b.hi.y && b.lo.y - margin < a.hi.y;
}

}  // namespace

Scene make_scene(uint64_t seed, const std::string& split, int index, const std::string& id) {
  Scene s;
  s.split = split;
  s.id = id;
  s.index = index;
  Rng rng(scene_seed(seed, split, index));
  Builder b{s};

  // -- building: a main block, 1-3 wings attached to it, maybe a tower (block sizes in metres) --
  const double floor_h = rng.range(3.2, 4.0);
  const Vec3 main_color = rng.jitter(pick(rng, kWallPalette), 0.04);
  const Vec3 glass = rng.jitter(pick(rng, kGlassPalette), 0.03);
  const double win_spacing = rng.range(2.6, 4.2);
  const double win_frac = rng.range(0.4, 0.7);
  auto wall_material = [&](Vec3 color) {
    Material m;
    m.kind = MaterialKind::Wall;
    m.color = color;
    m.color2 = glass;
    m.floor_h = floor_h;
    m.win_spacing = win_spacing;
    m.win_frac = win_frac;
    return b.material(m);
  };
  const int main_wall = wall_material(main_color);
  Material gable_end;
  gable_end.kind = MaterialKind::Wall;
  gable_end.color = main_color;
  gable_end.windows = false;
  const int gable_end_mat = b.material(gable_end);
  Material flat_roof;
  flat_roof.kind = MaterialKind::FlatRoof;
  double g = rng.range(0.42, 0.62);
  flat_roof.color = rng.jitter({g, g, g * 0.97}, 0.02);
  flat_roof.color2 = clamp01(flat_roof.color * 1.25);
  const int flat_roof_mat = b.material(flat_roof);
  Material tile;
  tile.kind = MaterialKind::TileRoof;
  tile.color = rng.jitter(pick(rng, kTilePalette), 0.04);
  tile.color2 = tile.color * 0.7;
  const int tile_mat = b.material(tile);

  std::vector<Block> blocks;
  auto roof_for = [&](Block& bl) {
    double r = rng.uniform();
    bl.roof = r < 0.55 ? "flat" : "gable";
    bl.ridge_along_x = (bl.x1 - bl.x0) >= (bl.y1 - bl.y0);
    double short_side = std::min(bl.x1 - bl.x0, bl.y1 - bl.y0);
    bl.rise = rng.range(0.22, 0.42) * short_side;
  };
  {
    Block m;
    double w = rng.range(18, 38), d = rng.range(14, 26);
    m.x0 = -w / 2, m.x1 = w / 2, m.y0 = -d / 2, m.y1 = d / 2;
    m.floors = rng.int_range(3, 8);
    m.h = m.floors * floor_h + 0.6;
    m.wall_mat = main_wall;
    m.role = "main";
    roof_for(m);
    blocks.push_back(m);
  }
  const int wings = rng.int_range(1, 3);
  for (int k = 0; k < wings; ++k) {
    const Block& parent = blocks[static_cast<size_t>(rng.int_range(0, static_cast<int>(blocks.size()) - 1))];
    Block wgt;
    int side = rng.int_range(0, 2);  // 0 east, 1 west, 2 north: the south side stays free for the entrance
    double depth = rng.range(8, 18);
    if (side == 2) {
      double len = rng.range(0.4, 0.9) * (parent.x1 - parent.x0);
      double c = rng.range(parent.x0 + len / 2, parent.x1 - len / 2);
      wgt.x0 = c - len / 2, wgt.x1 = c + len / 2, wgt.y0 = parent.y1 - 0.01, wgt.y1 = parent.y1 + depth;
    } else {
      double len = rng.range(0.4, 0.9) * (parent.y1 - parent.y0);
      double c = rng.range(parent.y0 + len / 2, parent.y1 - len / 2);
      wgt.y0 = c - len / 2, wgt.y1 = c + len / 2;
      if (side == 0)
        wgt.x0 = parent.x1 - 0.01, wgt.x1 = parent.x1 + depth;
      else
        wgt.x0 = parent.x0 - depth, wgt.x1 = parent.x0 + 0.01;
    }
    wgt.floors = rng.int_range(2, blocks[0].floors + 1);
    wgt.h = wgt.floors * floor_h + 0.6;
    wgt.wall_mat = rng.chance(0.6) ? main_wall : wall_material(rng.jitter(pick(rng, kWallPalette), 0.04));
    wgt.role = "wing";
    roof_for(wgt);
    blocks.push_back(wgt);
  }
  if (rng.chance(0.45)) {
    const Block& m = blocks[0];
    Block t;
    double side = rng.range(7, 11);
    bool east = rng.chance(0.5), north = rng.chance(0.5);
    t.x0 = east ? m.x1 - side - 1 : m.x0 + 1, t.x1 = t.x0 + side;
    t.y0 = north ? m.y1 - side - 1 : m.y0 + 1, t.y1 = t.y0 + side;
    int max_floors = 0;
    for (const auto& bl : blocks) max_floors = std::max(max_floors, bl.floors);
    t.floors = max_floors + rng.int_range(3, 7);
    t.h = t.floors * floor_h + 0.6;
    t.wall_mat = rng.chance(0.5) ? main_wall : wall_material(rng.jitter(pick(rng, kWallPalette), 0.04));
    t.role = "tower";
    t.roof = rng.chance(0.5) ? "pyramid" : "flat";
    t.rise = rng.range(0.5, 1.0) * side;
    blocks.push_back(t);
  }

  // Centre the footprint on the origin: the camera looks at the building centre (synth.h).
  Aabb foot;
  for (const auto& bl : blocks) {
    foot.lo.x = std::min(foot.lo.x, bl.x0), foot.hi.x = std::max(foot.hi.x, bl.x1);
    foot.lo.y = std::min(foot.lo.y, bl.y0), foot.hi.y = std::max(foot.hi.y, bl.y1);
  }
  const double cx = (foot.lo.x + foot.hi.x) / 2, cy = (foot.lo.y + foot.hi.y) / 2;
  double top = 0;
  for (auto& bl : blocks) {
    bl.x0 -= cx, bl.x1 -= cx, bl.y0 -= cy, bl.y1 -= cy;
    top = std::max(top, bl.h + (bl.roof == "flat" ? 0.0 : bl.roof == "pyramid" ? bl.rise : bl.rise));
  }
  foot.lo.x -= cx, foot.hi.x -= cx, foot.lo.y -= cy, foot.hi.y -= cy;

  nlohmann::ordered_json blocks_json = nlohmann::ordered_json::array();
  const double overhang = 0.5;
  for (size_t k = 0; k < blocks.size(); ++k) {
    const auto& bl = blocks[k];
    const int group = static_cast<int>(k);
    b.box(bl.x0, bl.x1, bl.y0, bl.y1, 0, bl.h, bl.wall_mat, flat_roof_mat, group);
    if (k == 0) {
      s.convexes.back().entrance = true;
    }
    if (bl.roof == "gable") {
      b.gable(bl.x0 - overhang, bl.x1 + overhang, bl.y0 - overhang, bl.y1 + overhang, bl.h - 0.15, bl.rise,
              bl.ridge_along_x, tile_mat, gable_end_mat, group);
    } else if (bl.roof == "pyramid") {
      b.pyramid(bl.x0 - overhang, bl.x1 + overhang, bl.y0 - overhang, bl.y1 + overhang, bl.h - 0.15, bl.rise, tile_mat,
                group);
    } else if (bl.role == "main" || rng.chance(0.5)) {
      // Rooftop plant on flat roofs: small grey boxes.
      int units = rng.int_range(0, 3);
      for (int u = 0; u < units; ++u) {
        double w = rng.range(1.5, 4), d = rng.range(1.5, 4);
        if (bl.x1 - bl.x0 < w + 3 || bl.y1 - bl.y0 < d + 3) break;
        double x = rng.range(bl.x0 + 1.5, bl.x1 - 1.5 - w), y = rng.range(bl.y0 + 1.5, bl.y1 - 1.5 - d);
        Material plant;
        plant.kind = MaterialKind::Wall;
        plant.windows = false;
        plant.color = rng.jitter({0.66, 0.66, 0.64}, 0.05);
        int pm = b.material(plant);
        b.box(x, x + w, y, y + d, bl.h - 0.1, bl.h + rng.range(1.0, 2.2), pm, pm, group);
      }
    }
    blocks_json.push_back({{"role", bl.role},
                           {"min", {bl.x0, bl.y0, 0.0}},
                           {"max", {bl.x1, bl.y1, bl.h}},
                           {"floors", bl.floors},
                           {"roof", bl.roof},
                           {"roof_rise", bl.roof == "flat" ? 0.0 : bl.rise},
                           {"ridge", bl.roof == "gable" ? (bl.ridge_along_x ? "east-west" : "north-south") : "none"},
                           {"wall_color", vec_json(s.materials[static_cast<size_t>(bl.wall_mat)].color)}});
  }

  // Entrance: door in the middle of the main block's south wall under a red canopy (orientation cue).
  const Block& mb = blocks[0];
  const double ex = (mb.x0 + mb.x1) / 2;
  Material canopy;
  canopy.kind = MaterialKind::Canopy;
  canopy.color = kCanopyColor;
  const int canopy_mat = b.material(canopy);
  b.box(ex - 3.5, ex + 3.5, mb.y0 - 4.0, mb.y0 + 0.01, 3.0, 3.45, canopy_mat, canopy_mat, 0);
  foot.lo.y = std::min(foot.lo.y, mb.y0 - 4.0);
  s.target = {0, 0, top / 2};

  // -- ground: grass, plaza around the building, the two roads, a path from the entrance, maybe a parking lot --
  Ground& gr = s.ground;
  gr.seed = hash_u64(scene_seed(seed, split, index) ^ 0x6a09e667f3bcc909ull);
  gr.grass = rng.jitter({0.30, 0.44, 0.19}, 0.04);
  gr.grass2 = rng.jitter({0.46, 0.50, 0.26}, 0.04);
  double margin = rng.range(3, 6);
  gr.plaza = {{foot.lo.x - margin, foot.lo.y - margin, 0}, {foot.hi.x + margin, foot.hi.y + margin, 0}};
  gr.road_half_width = 4.5;
  gr.road_ns_x = foot.hi.x + rng.range(14, 24);
  gr.road_ew_y = foot.lo.y - rng.range(16, 26);
  gr.path_x0 = ex - 2.0;
  gr.path_x1 = ex + 2.0;
  gr.parking = rng.chance(0.6);
  if (gr.parking) {
    double x1 = gr.plaza.lo.x - rng.range(4, 10), x0 = x1 - rng.range(20, 34);
    double y0 = rng.range(foot.lo.y - 5, foot.hi.y - 10), y1 = y0 + rng.range(16, 26);
    gr.parking_box = {{x0, y0, 0}, {x1, y1, 0}};
  }

  // Keep-out areas for trees and outbuildings.
  auto on_road = [&](double x, double y, double m) {
    double ns = gr.road_half_width + gr.sidewalk + m;
    double ew = 3.5 + gr.sidewalk + m;
    if (std::abs(x - gr.road_ns_x) < ns) return true;
    if (std::abs(y - gr.road_ew_y) < ew && x < gr.road_ns_x + ns) return true;
    if (x > gr.path_x0 - m && x < gr.path_x1 + m && y > gr.road_ew_y && y < gr.plaza.hi.y) return true;
    return false;
  };
  std::vector<Aabb> taken{gr.plaza};
  if (gr.parking) taken.push_back(gr.parking_box);

  // -- outbuildings: low flat-roofed boxes 55-150 m away (context and parallax) --
  nlohmann::ordered_json out_json = nlohmann::ordered_json::array();
  const int outbuildings = rng.int_range(2, 7);
  for (int k = 0, tries = 0; k < outbuildings && tries < 200; ++tries) {
    double r = rng.range(55, 150), a = rng.range(0, 2 * M_PI);
    double w = rng.range(8, 18), d = rng.range(8, 18);
    double x = r * std::cos(a), y = r * std::sin(a);
    Aabb bb{{x - w / 2, y - d / 2, 0}, {x + w / 2, y + d / 2, 0}};
    bool bad = on_road(x - w / 2, y, 2) || on_road(x + w / 2, y, 2) || on_road(x, y - d / 2, 2) ||
               on_road(x, y + d / 2, 2) || on_road(x, y, w / 2 + d / 2);
    for (const auto& t : taken) bad = bad || overlaps(bb, t, 4);
    if (bad) continue;
    taken.push_back(bb);
    Material m;
    m.kind = MaterialKind::Wall;
    m.color = rng.jitter(pick(rng, kWallPalette), 0.05);
    m.color2 = rng.jitter(pick(rng, kGlassPalette), 0.03);
    m.floor_h = 3.2;
    m.win_spacing = rng.range(2.5, 4);
    int wm = b.material(m);
    int floors = rng.int_range(1, 3);
    double h = floors * 3.2 + 0.4;
    b.box(bb.lo.x, bb.hi.x, bb.lo.y, bb.hi.y, 0, h, wm, flat_roof_mat, -1);
    out_json.push_back({{"min", {bb.lo.x, bb.lo.y, 0.0}}, {"max", {bb.hi.x, bb.hi.y, h}}});
    ++k;
  }

  // -- trees: a sphere crown on a box trunk; scattered, plus maybe an avenue along the north-south road --
  std::vector<int> foliage;
  for (int k = 0; k < 3; ++k) {
    Material m;
    m.kind = MaterialKind::Foliage;
    m.color = rng.jitter({0.18, 0.33, 0.12}, 0.05);
    foliage.push_back(b.material(m));
  }
  Material trunk;
  trunk.kind = MaterialKind::Trunk;
  trunk.color = {0.33, 0.24, 0.15};
  const int trunk_mat = b.material(trunk);
  int tree_count = 0;
  auto add_tree = [&](double x, double y) {
    double r = rng.range(2.2, 4.5), th = rng.range(1.5, 3.5);
    b.box(x - 0.3, x + 0.3, y - 0.3, y + 0.3, 0, th + r * 0.5, trunk_mat, trunk_mat, -1);
    s.spheres.push_back({{x, y, th + r * 0.85}, r, foliage[static_cast<size_t>(rng.int_range(0, 2))]});
    ++tree_count;
  };
  const bool avenue = rng.chance(0.5);
  if (avenue) {
    double off = gr.road_half_width + gr.sidewalk + 2.5;
    for (double y = -160; y <= 160; y += 12) {
      if (std::abs(y - gr.road_ew_y) < 10) continue;
      add_tree(gr.road_ns_x - off, y);
      add_tree(gr.road_ns_x + off, y);
    }
  }
  const int scattered = rng.int_range(25, 70);
  for (int k = 0, tries = 0; k < scattered && tries < 2000; ++tries) {
    double r = rng.range(12, 170), a = rng.range(0, 2 * M_PI);
    double x = r * std::cos(a), y = r * std::sin(a);
    if (on_road(x, y, 3)) continue;
    Aabb pt{{x, y, 0}, {x, y, 0}};
    bool bad = false;
    for (const auto& t : taken) bad = bad || overlaps(pt, t, 4);
    if (bad) continue;
    add_tree(x, y);
    ++k;
  }

  s.params = {{"floor_height", floor_h},
              {"window_pitch", win_spacing},
              {"blocks", blocks_json},
              {"entrance_x", ex},
              {"building_top", top},
              {"footprint_min", {foot.lo.x, foot.lo.y}},
              {"footprint_max", {foot.hi.x, foot.hi.y}},
              {"road_north_south_x", gr.road_ns_x},
              {"road_east_west_y", gr.road_ew_y},
              {"parking", gr.parking ? nlohmann::ordered_json{{"min", {gr.parking_box.lo.x, gr.parking_box.lo.y}},
                                                              {"max", {gr.parking_box.hi.x, gr.parking_box.hi.y}}}
                                     : nlohmann::ordered_json(nullptr)},
              {"outbuildings", out_json},
              {"trees", tree_count},
              {"avenue", avenue},
              {"grass", vec_json(gr.grass)},
              {"primitives", s.convexes.size() + s.spheres.size()}};
  build_accel(s);
  return s;
}

// ---- acceleration grid --------------------------------------------------------------------------------------------

namespace {

Aabb ref_box(const Scene& s, int ref) {
  if (ref >= 0) return s.convexes[static_cast<size_t>(ref)].box;
  const Sphere& sp = s.spheres[static_cast<size_t>(-ref - 1)];
  return {{sp.c.x - sp.r, sp.c.y - sp.r, sp.c.z - sp.r}, {sp.c.x + sp.r, sp.c.y + sp.r, sp.c.z + sp.r}};
}

}  // namespace

void build_accel(Scene& s) {
  auto& g = s.grid;
  g = Scene::Grid();
  std::vector<int> refs;
  for (size_t i = 0; i < s.convexes.size(); ++i) refs.push_back(static_cast<int>(i));
  for (size_t i = 0; i < s.spheres.size(); ++i) refs.push_back(-static_cast<int>(i) - 1);
  if (refs.empty()) return;
  Aabb all;
  std::vector<Aabb> boxes;
  for (int r : refs) {
    boxes.push_back(ref_box(s, r));
    const Aabb& b = boxes.back();
    all.lo = {std::min(all.lo.x, b.lo.x), std::min(all.lo.y, b.lo.y), std::min(all.lo.z, b.lo.z)};
    all.hi = {std::max(all.hi.x, b.hi.x), std::max(all.hi.y, b.hi.y), std::max(all.hi.z, b.hi.z)};
  }
  const double ext = std::max(all.hi.x - all.lo.x, all.hi.y - all.lo.y);
  g.cell = std::max(6.0, ext / 256.0);  // ~ a tree crown across, at most 256 x 256 cells
  g.x0 = all.lo.x - 1e-6, g.y0 = all.lo.y - 1e-6;
  g.zmin = all.lo.z, g.zmax = all.hi.z;
  g.nx = std::max(1, static_cast<int>(std::ceil((all.hi.x - g.x0) / g.cell + 1e-9)));
  g.ny = std::max(1, static_cast<int>(std::ceil((all.hi.y - g.y0) / g.cell + 1e-9)));
  const size_t cells = static_cast<size_t>(g.nx) * static_cast<size_t>(g.ny);
  std::vector<std::vector<int>> lists(cells);
  g.top.assign(cells, -1e300);
  auto cell_of = [&](double v, double origin, int n) {
    return std::clamp(static_cast<int>(std::floor((v - origin) / g.cell)), 0, n - 1);
  };
  for (size_t k = 0; k < refs.size(); ++k) {
    const Aabb& b = boxes[k];
    for (int iy = cell_of(b.lo.y, g.y0, g.ny); iy <= cell_of(b.hi.y, g.y0, g.ny); ++iy)
      for (int ix = cell_of(b.lo.x, g.x0, g.nx); ix <= cell_of(b.hi.x, g.x0, g.nx); ++ix) {
        size_t c = static_cast<size_t>(iy) * static_cast<size_t>(g.nx) + static_cast<size_t>(ix);
        lists[c].push_back(refs[k]);
        g.top[c] = std::max(g.top[c], b.hi.z);
      }
  }
  g.start.assign(cells + 1, 0);
  for (size_t c = 0; c < cells; ++c) {
    g.start[c + 1] = g.start[c] + static_cast<int>(lists[c].size());
    g.items.insert(g.items.end(), lists[c].begin(), lists[c].end());
  }
}

// ---- ray casting -------------------------------------------------------------------------------------------------

namespace {

struct Ray {
  Vec3 o, d, inv;
};

Ray make_ray(Vec3 o, Vec3 d) {
  auto inv = [](double v) { return std::abs(v) > 1e-300 ? 1.0 / v : (v >= 0 ? 1e300 : -1e300); };
  return {o, d, {inv(d.x), inv(d.y), inv(d.z)}};
}

// Ray against the intersection of half-spaces n.x <= d: the entry point is the last plane entered.
bool hit_convex(const Convex& c, const Ray& r, double tmax, double& t, int& face) {
  if (c.is_box) {
    // Slab test; the entry face is the near slab of the axis entered last (faces +x, -x, +y, -y, +z, -z).
    double tn = -kInf, tf = tmax;
    int fn = -1;
    auto slab = [&](double o, double inv, double lo, double hi, int face_pos) {
      double ta = (lo - o) * inv, tb = (hi - o) * inv;
      int f = face_pos + 1;  // entering through the low side (-axis face) when the ray goes up the axis
      if (ta > tb) std::swap(ta, tb), f = face_pos;
      if (ta > tn) tn = ta, fn = f;
      tf = std::min(tf, tb);
    };
    slab(r.o.x, r.inv.x, c.box.lo.x, c.box.hi.x, 0);
    slab(r.o.y, r.inv.y, c.box.lo.y, c.box.hi.y, 2);
    slab(r.o.z, r.inv.z, c.box.lo.z, c.box.hi.z, 4);
    if (tn > tf || tn <= kEps) return false;
    t = tn;
    face = fn;
    return true;
  }
  double tn = -kInf, tf = tmax;
  int fn = -1;
  for (int i = 0; i < c.faces; ++i) {
    double denom = dot(c.n[i], r.d);
    double dist = c.d[i] - dot(c.n[i], r.o);
    if (std::abs(denom) < 1e-15) {
      if (dist < 0) return false;
      continue;
    }
    double ti = dist / denom;
    if (denom < 0) {
      if (ti > tn) tn = ti, fn = i;
    } else if (ti < tf) {
      tf = ti;
    }
    if (tn > tf) return false;
  }
  if (fn < 0 || tn <= kEps) return false;
  t = tn;
  face = fn;
  return true;
}

bool hit_sphere(const Sphere& sp, const Ray& r, double tmax, double& t) {
  Vec3 oc = r.o - sp.c;
  double bq = dot(oc, r.d), cq = dot(oc, oc) - sp.r * sp.r;
  double disc = bq * bq - cq;
  if (disc < 0) return false;
  double sq = std::sqrt(disc);
  double t0 = -bq - sq;
  if (t0 <= kEps) t0 = -bq + sq;
  if (t0 <= kEps || t0 >= tmax) return false;
  t = t0;
  return true;
}

bool hit_ref(const Scene& s, int rf, const Ray& r, double tmax, double& t, int& f) {
  return rf >= 0 ? hit_convex(s.convexes[static_cast<size_t>(rf)], r, tmax, t, f)
                 : hit_sphere(s.spheres[static_cast<size_t>(-rf - 1)], r, tmax, t);
}

// Walks the grid cells the ray crosses (2D DDA) between where it enters and leaves the primitives' height band,
// nearest first; with any_hit it returns at the first occluder (shadow rays). A closest hit inside the current cell
// ends the walk: anything nearer would lie in a cell already visited.
bool traverse(const Scene& s, const Ray& r, double& tbest, int& ref, int& face, bool any_hit) {
  const auto& g = s.grid;
  if (g.items.empty()) return false;
  const Aabb box{{g.x0, g.y0, g.zmin}, {g.x0 + g.nx * g.cell, g.y0 + g.ny * g.cell, g.zmax}};
  double t0 = kEps, t1 = tbest;
  for (int a = 0; a < 3; ++a) {
    const double o = a == 0 ? r.o.x : a == 1 ? r.o.y : r.o.z, inv = a == 0 ? r.inv.x : a == 1 ? r.inv.y : r.inv.z;
    const double lo = a == 0   ? box.lo.x
                      : a == 1 ? box.lo.y
                               : box.lo.z,
                 hi = a == 0   ? box.hi.x
                      : a == 1 ? box.hi.y
                               : box.hi.z;
    double ta = (lo - o) * inv, tb = (hi - o) * inv;
    t0 = std::max(t0, std::min(ta, tb)), t1 = std::min(t1, std::max(ta, tb));
  }
  if (t0 > t1) return false;
  const double px = r.o.x + r.d.x * t0, py = r.o.y + r.d.y * t0;
  int ix = std::clamp(static_cast<int>(std::floor((px - g.x0) / g.cell)), 0, g.nx - 1);
  int iy = std::clamp(static_cast<int>(std::floor((py - g.y0) / g.cell)), 0, g.ny - 1);
  const int sx = r.d.x > 0 ? 1 : -1, sy = r.d.y > 0 ? 1 : -1;
  double tnx = r.d.x > 0   ? (g.x0 + (ix + 1) * g.cell - r.o.x) * r.inv.x
               : r.d.x < 0 ? (g.x0 + ix * g.cell - r.o.x) * r.inv.x
                           : kInf;
  double tny = r.d.y > 0   ? (g.y0 + (iy + 1) * g.cell - r.o.y) * r.inv.y
               : r.d.y < 0 ? (g.y0 + iy * g.cell - r.o.y) * r.inv.y
                           : kInf;
  const double dtx = r.d.x != 0 ? g.cell * std::abs(r.inv.x) : kInf,
               dty = r.d.y != 0 ? g.cell * std::abs(r.inv.y) : kInf;
  double tc0 = t0;
  bool found = false;
  for (;;) {
    const double tc1 = std::min({tnx, tny, t1});
    const size_t c = static_cast<size_t>(iy) * static_cast<size_t>(g.nx) + static_cast<size_t>(ix);
    if (g.start[c] != g.start[c + 1] && std::min(r.o.z + r.d.z * tc0, r.o.z + r.d.z * tc1) <= g.top[c]) {
      for (int i = g.start[c]; i < g.start[c + 1]; ++i) {
        const int rf = g.items[static_cast<size_t>(i)];
        double t;
        int f = -1;
        if (hit_ref(s, rf, r, tbest, t, f) && t < tbest) {
          tbest = t;
          ref = rf >= 0 ? rf : rf - 1;  // spheres: -(index + 2), see Hit
          face = f;
          found = true;
          if (any_hit) return true;
        }
      }
    }
    if (tbest <= tc1 || tc1 >= t1) break;
    if (tnx <= tny) {
      ix += sx;
      if (ix < 0 || ix >= g.nx) break;
      tc0 = tnx;
      tnx += dtx;
    } else {
      iy += sy;
      if (iy < 0 || iy >= g.ny) break;
      tc0 = tny;
      tny += dty;
    }
  }
  return found;
}

}  // namespace

Hit trace(const Scene& s, const Vec3& origin, const Vec3& dir) {
  Ray r = make_ray(origin, dir);
  Hit h;
  double tbest = kInf;
  if (dir.z < -1e-12) {
    double t = -origin.z / dir.z;
    if (t > kEps) {
      tbest = t;
      h.hit = true;
      h.ref = -1;
    }
  }
  int ref = 0, face = -1;
  if (traverse(s, r, tbest, ref, face, false)) {
    h.hit = true;
    h.ref = ref;
    h.face = face;
  }
  if (!h.hit) return h;
  h.t = tbest;
  h.p = origin + dir * tbest;
  if (h.ref == -1) {
    h.n = {0, 0, 1};
  } else if (h.ref >= 0) {
    h.n = s.convexes[static_cast<size_t>(h.ref)].n[h.face];
  } else {
    const Sphere& sp = s.spheres[static_cast<size_t>(-h.ref - 2)];
    h.n = normalize(h.p - sp.c);
  }
  return h;
}

void camera_ray(const SynthCamera& cam, double u, double v, Vec3& origin, Vec3& dir) {
  const auto& K = cam.K;
  const auto& M = cam.cam_to_world;
  double xc = (u - K[2]) / K[0], yc = (v - K[5]) / K[4];
  // World direction = R (xc, yc, 1), R = the 3x3 block of cam_to_world.
  dir = normalize({M[0] * xc + M[1] * yc + M[2], M[4] * xc + M[5] * yc + M[6], M[8] * xc + M[9] * yc + M[10]});
  origin = {M[3], M[7], M[11]};
}

// ---- shading -----------------------------------------------------------------------------------------------------

namespace {

// The sun: compass bearing 135 deg (south-east), 55 deg above the horizon, in every scene (synth_render.h).
const Vec3 kSun = normalize({std::sin(135 * M_PI / 180) * std::cos(55 * M_PI / 180),
                             std::cos(135 * M_PI / 180) * std::cos(55 * M_PI / 180), std::sin(55 * M_PI / 180)});
const Vec3 kSky{0.62, 0.74, 0.90};
const Vec3 kHaze{0.72, 0.78, 0.86};
constexpr double kAmbient = 0.38, kSunPower = 0.85;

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

}  // namespace

// Adaptive anti-aliasing: one sample at every pixel corner (shared by 4 pixels); where the 4 corners of a pixel
// differ by more than kRefine in some channel (an edge, a window, a road marking), S x S more samples inside it.
// About 1.5 rays per pixel instead of S^2 on these scenes, for the same edges as plain S x S supersampling.
std::vector<uint8_t> render(const Scene& s, const SynthCamera& cam, int supersample) {
  const int W = cam.width, H = cam.height, S = std::max(1, supersample);
  constexpr double kRefine = 0.04;
  std::vector<uint8_t> out(static_cast<size_t>(W) * static_cast<size_t>(H) * 3);
  auto sample = [&](double u, double v) {
    Vec3 o, d;
    camera_ray(cam, u, v, o, d);
    Hit h = trace(s, o, d);
    return clamp01(h.hit ? shade(s, h, d) : kSky);
  };
  auto put = [&](int i, int j, Vec3 c) {
    uint8_t* px = &out[(static_cast<size_t>(i) * static_cast<size_t>(W) + static_cast<size_t>(j)) * 3];
    px[0] = static_cast<uint8_t>(std::lround(c.x * 255.0));
    px[1] = static_cast<uint8_t>(std::lround(c.y * 255.0));
    px[2] = static_cast<uint8_t>(std::lround(c.z * 255.0));
  };
  if (S == 1) {
    for (int i = 0; i < H; ++i)
      for (int j = 0; j < W; ++j) put(i, j, sample(j + 0.5, i + 0.5));
    return out;
  }
  std::vector<Vec3> top(static_cast<size_t>(W) + 1), bottom(static_cast<size_t>(W) + 1);
  for (int j = 0; j <= W; ++j) top[static_cast<size_t>(j)] = sample(j, 0);
  for (int i = 0; i < H; ++i) {
    for (int j = 0; j <= W; ++j) bottom[static_cast<size_t>(j)] = sample(j, i + 1);
    for (int j = 0; j < W; ++j) {
      const Vec3 c[4] = {top[static_cast<size_t>(j)], top[static_cast<size_t>(j) + 1], bottom[static_cast<size_t>(j)],
                         bottom[static_cast<size_t>(j) + 1]};
      Vec3 lo = c[0], hi = c[0], sum;
      for (const Vec3& v : c) {
        lo = {std::min(lo.x, v.x), std::min(lo.y, v.y), std::min(lo.z, v.z)};
        hi = {std::max(hi.x, v.x), std::max(hi.y, v.y), std::max(hi.z, v.z)};
        sum = sum + v;
      }
      if (std::max({hi.x - lo.x, hi.y - lo.y, hi.z - lo.z}) <= kRefine) {
        put(i, j, sum * 0.25);
        continue;
      }
      Vec3 acc = sum * 0.25;  // the corners count as one sample
      for (int sy = 0; sy < S; ++sy)
        for (int sx = 0; sx < S; ++sx) acc = acc + sample(j + (sx + 0.5) / S, i + (sy + 0.5) / S);
      put(i, j, acc * (1.0 / (S * S + 1)));
    }
    std::swap(top, bottom);
  }
  return out;
}

}  // namespace airalign::data::synth_detail
