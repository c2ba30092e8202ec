// Deterministic randomness for `airalign synth`: the splitmix64 stream, per-scene seeds, and the value noise the
// ground and wall textures are made of. No std:: distributions: their output differs between standard libraries.
#pragma once

#include <cmath>
#include <cstdint>
#include <string>

namespace airalign::data::synth_detail {

// One step of the splitmix64 stream `s`.
uint64_t splitmix(uint64_t& s);
uint64_t hash_u64(uint64_t x);

// The seed of one scene: the run seed mixed with the split name and the scene index.
uint64_t scene_seed(uint64_t seed, const std::string& split, int index);

// Value noise in [0, 1] on the integer lattice. Inline, as before the split into files: a sample evaluates the
// noise ~20 times from the shading functions. One multiply-xorshift mix per lattice point, so it must be cheap.
inline double hash01(int64_t x, int64_t y, int64_t z, uint64_t seed) {
  uint64_t h = seed ^ (static_cast<uint64_t>(x) * 0x9E3779B97F4A7C15ull) ^
               (static_cast<uint64_t>(y) * 0xC2B2AE3D27D4EB4Full) ^ (static_cast<uint64_t>(z) * 0x165667B19E3779F9ull);
  h ^= h >> 31;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 29;
  h *= 0x94D049BB133111EBull;
  h ^= h >> 32;
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

inline double smooth(double t) {
  return t * t * (3 - 2 * t);
}

inline double value_noise2(double x, double y, uint64_t seed) {
  double fx = std::floor(x), fy = std::floor(y);
  auto ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
  double tx = smooth(x - fx), ty = smooth(y - fy);
  double a = hash01(ix, iy, 0, seed), b = hash01(ix + 1, iy, 0, seed);
  double c = hash01(ix, iy + 1, 0, seed), d = hash01(ix + 1, iy + 1, 0, seed);
  return (a + (b - a) * tx) * (1 - ty) + (c + (d - c) * tx) * ty;
}

inline double value_noise3(double x, double y, double z, uint64_t seed) {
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

inline double fbm2(double x, double y, uint64_t seed, int octaves) {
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

}  // namespace airalign::data::synth_detail
