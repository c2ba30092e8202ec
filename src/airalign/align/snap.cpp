#include "airalign/align/snap.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

#include "airalign/common/error.h"
#include "airalign/eval/circular.h"

namespace airalign::align {

const std::vector<int64_t>& pairuav_offsets() {
  // pairuav.md §3.2: step(1) = 0, step(f) = 4 + 5 (f − 2) for f >= 2; D = step(f_b) − step(f_a), frames 1..54.
  static const std::vector<int64_t> d = [] {
    auto step = [](int64_t f) -> int64_t { return f == 1 ? 0 : 4 + 5 * (f - 2); };
    std::set<int64_t> s;
    for (int64_t a = 1; a <= 54; ++a)
      for (int64_t b = 1; b <= 54; ++b) s.insert(step(b) - step(a));
    return std::vector<int64_t>(s.begin(), s.end());
  }();
  return d;
}

Snapped snap_pairuav(double heading_deg, double range_m, const SnapOptions& o) {
  if (!std::isfinite(heading_deg) || !std::isfinite(range_m)) fail("snap: the prediction is not finite");
  if (!(o.sigma_heading_deg > 0) || !(o.sigma_range_m > 0)) fail("snap: σ_h and σ_r must be positive");
  const double h_mod = eval::floor_mod360(heading_deg);
  Snapped best;
  best.cost = std::numeric_limits<double>::infinity();
  for (int64_t d : pairuav_offsets()) {
    const double hd = eval::wrap180(4.0 * static_cast<double>(d));
    const double rd = -0.5 * static_cast<double>(d);
    const double eh = eval::circular_distance(h_mod, eval::floor_mod360(hd)) / o.sigma_heading_deg;
    const double er = (range_m - rd) / o.sigma_range_m;
    const double cost = eh * eh + er * er;
    if (cost < best.cost) best = {d, hd, rd == 0.0 ? 0.0 : rd, cost};  // ascending D: ties keep the smaller
  }
  return best;
}

}  // namespace airalign::align
