// make_scene: the building, the ground, outbuildings and trees of one scene, each choice drawn from the scene's own
// random stream.
#include "airalign/data/synth_scene.h"

#include <algorithm>
#include <cmath>

#include "airalign/data/synth_noise.h"
#include "airalign/data/synth_raycast.h"

namespace airalign::data::synth_detail {
namespace {

// The scene's random choices (no std:: distributions: their output differs between standard libraries).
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
// Scene-independent orientation cue (synth_scene.h): the same colour in every scene.
const Vec3 kCanopyColor{0.78, 0.12, 0.10};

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

// The building's look: storey height, windows, and the materials its blocks share.
struct BuildingStyle {
  double floor_h = 0, win_spacing = 0, win_frac = 0;
  Vec3 glass;
  int main_wall = 0, gable_end_mat = 0, flat_roof_mat = 0, tile_mat = 0;

  int wall_material(Builder& b, Vec3 color) const {
    Material m;
    m.kind = MaterialKind::Wall;
    m.color = color;
    m.color2 = glass;
    m.floor_h = floor_h;
    m.win_spacing = win_spacing;
    m.win_frac = win_frac;
    return b.material(m);
  }
};

BuildingStyle pick_style(Rng& rng, Builder& b) {
  BuildingStyle st;
  st.floor_h = rng.range(3.2, 4.0);
  const Vec3 main_color = rng.jitter(pick(rng, kWallPalette), 0.04);
  st.glass = rng.jitter(pick(rng, kGlassPalette), 0.03);
  st.win_spacing = rng.range(2.6, 4.2);
  st.win_frac = rng.range(0.4, 0.7);
  st.main_wall = st.wall_material(b, main_color);
  Material gable_end;
  gable_end.kind = MaterialKind::Wall;
  gable_end.color = main_color;
  gable_end.windows = false;
  st.gable_end_mat = b.material(gable_end);
  Material flat_roof;
  flat_roof.kind = MaterialKind::FlatRoof;
  double g = rng.range(0.42, 0.62);
  flat_roof.color = rng.jitter({g, g, g * 0.97}, 0.02);
  flat_roof.color2 = clamp01(flat_roof.color * 1.25);
  st.flat_roof_mat = b.material(flat_roof);
  Material tile;
  tile.kind = MaterialKind::TileRoof;
  tile.color = rng.jitter(pick(rng, kTilePalette), 0.04);
  tile.color2 = tile.color * 0.7;
  st.tile_mat = b.material(tile);
  return st;
}

// A main block, 1-3 wings attached to it, maybe a tower (block sizes in metres).
std::vector<Block> lay_out_blocks(Rng& rng, Builder& b, const BuildingStyle& st) {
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
    m.h = m.floors * st.floor_h + 0.6;
    m.wall_mat = st.main_wall;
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
    wgt.h = wgt.floors * st.floor_h + 0.6;
    wgt.wall_mat = rng.chance(0.6) ? st.main_wall : st.wall_material(b, rng.jitter(pick(rng, kWallPalette), 0.04));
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
    t.h = t.floors * st.floor_h + 0.6;
    t.wall_mat = rng.chance(0.5) ? st.main_wall : st.wall_material(b, rng.jitter(pick(rng, kWallPalette), 0.04));
    t.role = "tower";
    t.roof = rng.chance(0.5) ? "pyramid" : "flat";
    t.rise = rng.range(0.5, 1.0) * side;
    blocks.push_back(t);
  }

  return blocks;
}

// Centres the footprint on the origin (the camera looks at the building centre, synth.h); returns the footprint
// and sets `top` to the highest point.
Aabb centre_blocks(std::vector<Block>& blocks, double& top) {
  Aabb foot;
  for (const auto& bl : blocks) {
    foot.lo.x = std::min(foot.lo.x, bl.x0), foot.hi.x = std::max(foot.hi.x, bl.x1);
    foot.lo.y = std::min(foot.lo.y, bl.y0), foot.hi.y = std::max(foot.hi.y, bl.y1);
  }
  const double cx = (foot.lo.x + foot.hi.x) / 2, cy = (foot.lo.y + foot.hi.y) / 2;
  top = 0;
  for (auto& bl : blocks) {
    bl.x0 -= cx, bl.x1 -= cx, bl.y0 -= cy, bl.y1 -= cy;
    top = std::max(top, bl.h + (bl.roof == "flat" ? 0.0 : bl.roof == "pyramid" ? bl.rise : bl.rise));
  }
  foot.lo.x -= cx, foot.hi.x -= cx, foot.lo.y -= cy, foot.hi.y -= cy;
  return foot;
}

// The blocks as primitives, with their roofs and rooftop plant; returns their description for synth.json.
nlohmann::ordered_json build_blocks(Rng& rng, Builder& b, Scene& s, const std::vector<Block>& blocks,
                                    const BuildingStyle& st) {
  nlohmann::ordered_json blocks_json = nlohmann::ordered_json::array();
  const double overhang = 0.5;
  for (size_t k = 0; k < blocks.size(); ++k) {
    const auto& bl = blocks[k];
    const int group = static_cast<int>(k);
    b.box(bl.x0, bl.x1, bl.y0, bl.y1, 0, bl.h, bl.wall_mat, st.flat_roof_mat, group);
    if (k == 0) {
      s.convexes.back().entrance = true;
    }
    if (bl.roof == "gable") {
      b.gable(bl.x0 - overhang, bl.x1 + overhang, bl.y0 - overhang, bl.y1 + overhang, bl.h - 0.15, bl.rise,
              bl.ridge_along_x, st.tile_mat, st.gable_end_mat, group);
    } else if (bl.roof == "pyramid") {
      b.pyramid(bl.x0 - overhang, bl.x1 + overhang, bl.y0 - overhang, bl.y1 + overhang, bl.h - 0.15, bl.rise,
                st.tile_mat, group);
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
  return blocks_json;
}

// Grass, the plaza around the building, the two roads, a path from the entrance, maybe a parking lot.
void lay_ground(Rng& rng, Ground& gr, uint64_t ground_seed, const Aabb& foot, double ex) {
  gr.seed = ground_seed;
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
}

// Keep-out areas for trees and outbuildings: the roads (with sidewalks) and the path, widened by m.
bool on_road(const Ground& gr, double x, double y, double m) {
  double ns = gr.road_half_width + gr.sidewalk + m;
  double ew = 3.5 + gr.sidewalk + m;
  if (std::abs(x - gr.road_ns_x) < ns) return true;
  if (std::abs(y - gr.road_ew_y) < ew && x < gr.road_ns_x + ns) return true;
  if (x > gr.path_x0 - m && x < gr.path_x1 + m && y > gr.road_ew_y && y < gr.plaza.hi.y) return true;
  return false;
}

// Outbuildings: low flat-roofed boxes 55-150 m away (context and parallax), clear of `taken` (which they join).
nlohmann::ordered_json add_outbuildings(Rng& rng, Builder& b, const Ground& gr, std::vector<Aabb>& taken,
                                        int flat_roof_mat) {
  auto on_road = [&gr](double x, double y, double m) { return synth_detail::on_road(gr, x, y, m); };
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
  return out_json;
}

// Trees: a sphere crown on a box trunk; scattered, plus maybe an avenue along the north-south road. Returns the
// count and whether there is an avenue.
std::pair<int, bool> add_trees(Rng& rng, Builder& b, Scene& s, const Ground& gr, const std::vector<Aabb>& taken) {
  auto on_road = [&gr](double x, double y, double m) { return synth_detail::on_road(gr, x, y, m); };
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
  return {tree_count, avenue};
}

}  // namespace

Scene make_scene(uint64_t seed, const std::string& split, int index, const std::string& id) {
  Scene s;
  s.split = split;
  s.id = id;
  s.index = index;
  Rng rng(scene_seed(seed, split, index));
  Builder b{s};

  const BuildingStyle st = pick_style(rng, b);
  std::vector<Block> blocks = lay_out_blocks(rng, b, st);
  double top = 0;
  Aabb foot = centre_blocks(blocks, top);
  const nlohmann::ordered_json blocks_json = build_blocks(rng, b, s, blocks, st);
  const double floor_h = st.floor_h, win_spacing = st.win_spacing;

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

  Ground& gr = s.ground;
  lay_ground(rng, gr, hash_u64(scene_seed(seed, split, index) ^ 0x6a09e667f3bcc909ull), foot, ex);
  std::vector<Aabb> taken{gr.plaza};
  if (gr.parking) taken.push_back(gr.parking_box);
  const nlohmann::ordered_json out_json = add_outbuildings(rng, b, gr, taken, st.flat_roof_mat);
  const auto [tree_count, avenue] = add_trees(rng, b, s, gr, taken);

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

}  // namespace airalign::data::synth_detail
