// The procedural scene behind `airalign synth` (pure C++, no OpenCV, no torch): its types and the generator.
//
// A scene is a set of convex polyhedra (blocks, gable and pyramid roofs, canopies, tree trunks, outbuildings) and
// spheres (tree crowns) over an analytic ground plane z = 0 whose texture (grass, roads, paving, parking) is a
// procedural function (synth_shade.h). Everything is a deterministic function of (seed, split, index).
//
// Scene-independent orientation cues (the same in every scene, so a model can learn the viewpoint):
//   - the sun stands in the south-east (compass bearing 135 deg, 55 deg up): sunlit south/east walls, shadows NW;
//   - a north-south road always runs east of the building; an east-west road south of it ends at that road (T);
//   - the main block's entrance, with a red canopy and a paved path, faces south;
//   - south-facing walls carry terracotta bands at every floor slab.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace airalign::data::synth_detail {

struct Vec3 {
  double x = 0, y = 0, z = 0;
};

struct Aabb {
  Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
};

// Vector arithmetic, inline: shading calls these several times per sample.
inline Vec3 operator+(Vec3 a, Vec3 b) {
  return {a.x + b.x, a.y + b.y, a.z + b.z};
}
inline Vec3 operator-(Vec3 a, Vec3 b) {
  return {a.x - b.x, a.y - b.y, a.z - b.z};
}
inline Vec3 operator*(Vec3 a, double s) {
  return {a.x * s, a.y * s, a.z * s};
}
inline double dot(Vec3 a, Vec3 b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
inline Vec3 normalize(Vec3 a) {
  return a * (1.0 / std::sqrt(dot(a, a)));
}
inline Vec3 mix(Vec3 a, Vec3 b, double t) {
  return a * (1 - t) + b * t;
}
inline Vec3 clamp01(Vec3 a) {
  return {std::clamp(a.x, 0.0, 1.0), std::clamp(a.y, 0.0, 1.0), std::clamp(a.z, 0.0, 1.0)};
}

enum class MaterialKind { Wall, FlatRoof, TileRoof, Canopy, Trunk, Foliage, Door };

struct Material {
  MaterialKind kind = MaterialKind::Wall;
  Vec3 color;                // base albedo
  Vec3 color2;               // secondary (window glass, roof edge, tile joints)
  double floor_h = 3.5;      // walls: floor height (m)
  double win_spacing = 3.0;  // walls: window pitch along the wall (m); 0 = no windows
  double win_frac = 0.55;    // walls: window width as a fraction of the pitch
  bool windows = true;
};

// A convex polyhedron: the points x with n_i . x <= d_i for every face i.
struct Convex {
  int faces = 0;
  std::array<Vec3, 8> n{};
  std::array<double, 8> d{};
  std::array<int, 8> mat{};
  Aabb box;
  bool is_box = false;    // axis-aligned box with faces +x, -x, +y, -y, +z, -z: traced by the cheaper slab test
  int group = -1;         // block this piece belongs to (for the record), -1 none
  bool entrance = false;  // main block: its south wall has the door
};

struct Sphere {
  Vec3 c;
  double r = 1;
  int mat = 0;
};

struct Ground {
  uint64_t seed = 0;
  Vec3 grass, grass2;               // grass albedo and its variation
  double road_ns_x = 40;            // centre line of the north-south road (east of the building)
  double road_ew_y = -40;           // centre line of the east-west road (south), for x <= road_ns_x
  double road_half_width = 4.0;     // m
  double sidewalk = 2.0;            // m of pavement each side of a road
  Aabb plaza;                       // paved area around the building
  double path_x0 = 0, path_x1 = 0;  // paved path from the entrance south to the east-west road
  bool parking = false;
  Aabb parking_box;
};

struct Scene {
  std::string split, id;
  int index = 0;
  Vec3 target;
  std::vector<Material> materials;
  std::vector<Convex> convexes;
  std::vector<Sphere> spheres;
  Ground ground;
  nlohmann::ordered_json params;  // the generator's choices, recorded in synth.json

  // Acceleration structure over convexes + spheres (built by build_accel, synth_raycast.h): a uniform grid over the
  // ground plane; each cell lists the primitives whose box overlaps it and their highest point. Rays from an aerial
  // camera cross only the few cells where they are below the roof line, so this beats a BVH over hundreds of trees.
  struct Grid {
    double x0 = 0, y0 = 0, cell = 1, zmin = 0, zmax = 0;
    int nx = 0, ny = 0;
    std::vector<int> start;   // nx * ny + 1 offsets into items
    std::vector<int> items;   // >= 0: convex index; < 0: sphere index -(r + 1)
    std::vector<double> top;  // per cell: highest point of its primitives
  } grid;
};

// The scene of one split/index, from the run's seed, with its acceleration grid built.
Scene make_scene(uint64_t seed, const std::string& split, int index, const std::string& id);

}  // namespace airalign::data::synth_detail
