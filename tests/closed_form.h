// The PairUAV closed form as docs/pairuav.md §3.2 states it, written out for the tests independently of
// src/airalign/data/labels.cpp: the step of frame f along the trajectory and the labels of the pair fa -> fb.
#pragma once

#include <cstdint>

namespace airalign::test {

inline int64_t spec_step(int f) {
  return f == 1 ? 0 : 4 + 5 * (f - 2);
}
// heading = wrap180(4 D) into [-180, 180), written out from the spec's definition; D = step(fb) - step(fa).
inline double spec_heading(int fa, int fb) {
  double h = 4.0 * static_cast<double>(spec_step(fb) - spec_step(fa));
  while (h >= 180.0) h -= 360.0;
  while (h < -180.0) h += 360.0;
  return h;
}
// range = -0.5 D.
inline double spec_range(int fa, int fb) {
  return -0.5 * static_cast<double>(spec_step(fb) - spec_step(fa));
}

}  // namespace airalign::test
