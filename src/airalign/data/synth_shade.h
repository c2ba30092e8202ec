// Shading for `airalign synth`: the procedural albedo of the ground (grass, roads, paving, parking) and of walls
// (windows, floor bands, the door) and roofs, lit by Lambert under one fixed sun plus a hemispherical ambient term,
// with hard shadows from one shadow ray per sample and a faint distance haze.
#pragma once

#include "airalign/data/synth_raycast.h"
#include "airalign/data/synth_scene.h"

namespace airalign::data::synth_detail {

// What a ray that hits nothing sees; also what glass reflects.
inline constexpr Vec3 kSky{0.62, 0.74, 0.90};

// The colour seen at hit `h` of the ray along `dir` (not clamped to [0, 1]: render() does that).
Vec3 shade(const Scene& s, const Hit& h, const Vec3& dir);

}  // namespace airalign::data::synth_detail
