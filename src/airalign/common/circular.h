// Angles on the circle, shared by the challenge metric (doubles), the labels and the training loss (tensors): one
// implementation of the circular difference, so that the loss optimises the error the metric measures.
#pragma once

#include <algorithm>
#include <cmath>

namespace airalign::angles {

// θ mod 360 as Python's % and numpy's mod compute it on doubles (docs/method.md §6): fmod, then + 360 when
// negative, no folding afterwards. So -2.842170943040401e-14 gives exactly 360.0 and +2.842e-14 stays 2.842e-14.
inline double floor_mod360(double theta) {
  double r = std::fmod(theta, 360.0);
  if (r < 0) r += 360.0;
  return r;
}

inline double minimum(double a, double b) {
  return std::min(a, b);
}

// min(|a - b|, 360 - |a - b|) for angles already taken mod 360 (degrees, in [0, 360]). Works for double and for
// at::Tensor (abs/minimum found by argument-dependent lookup in namespace at).
template <typename T>
T circular_distance(const T& a_mod, const T& b_mod) {
  using std::abs;
  auto d = abs(a_mod - b_mod);
  return minimum(d, 360.0 - d);
}

// Wraps degrees to [-180, 180).
inline double wrap180(double theta) {
  return floor_mod360(theta + 180.0) - 180.0;
}

// Wraps degrees to (-180, 180]: the convention of PairUAV-style labels written by airalign (the real data holds
// both +180 and -180; they are the same heading).
inline double wrap_heading(double theta) {
  return 180.0 - floor_mod360(180.0 - theta);
}

}  // namespace airalign::angles
