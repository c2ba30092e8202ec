// The ray caster of `airalign synth`: the scene's acceleration grid, closest-hit and any-hit traversal, and the
// camera rays of the model written to synth.json (synth.h).
#pragma once

#include <cmath>
#include <limits>

#include "airalign/data/synth.h"
#include "airalign/data/synth_scene.h"

namespace airalign::data::synth_detail {

inline constexpr double kInf = std::numeric_limits<double>::infinity();
inline constexpr double kEps = 1e-7;  // hits nearer than this along a ray are the surface it starts on

// Builds s.grid over s.convexes and s.spheres (make_scene calls it).
void build_accel(Scene& s);

struct Hit {
  bool hit = false;
  double t = 0;
  Vec3 p, n;
  int ref = 0;  // what was hit: -1 ground, >= 0 convex index, <= -2 sphere -(ref + 2)
  int face = -1;
};

// Closest intersection of the ray origin + t dir (t > 0) with the scene (ground included).
Hit trace(const Scene& s, const Vec3& origin, const Vec3& dir);

// The ray through image point (u, v) (pixel units, see synth.h) of a camera: origin and unit direction in world.
void camera_ray(const SynthCamera& cam, double u, double v, Vec3& origin, Vec3& dir);

// A ray with its componentwise inverse direction, for the slab tests.
struct Ray {
  Vec3 o, d, inv;
};

inline Ray make_ray(Vec3 o, Vec3 d) {
  auto inv = [](double v) { return std::abs(v) > 1e-300 ? 1.0 / v : (v >= 0 ? 1e300 : -1e300); };
  return {o, d, {inv(d.x), inv(d.y), inv(d.z)}};
}

// Walks the grid cells the ray crosses (2D DDA) between where it enters and leaves the primitives' height band,
// nearest first, keeping the closest hit nearer than `tbest` (updated, with ref and face as in Hit; spheres
// -(index + 2)). With any_hit it returns at the first occluder (shadow rays). True when something was hit.
bool traverse(const Scene& s, const Ray& r, double& tbest, int& ref, int& face, bool any_hit);

}  // namespace airalign::data::synth_detail
