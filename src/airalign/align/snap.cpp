#include "airalign/align/snap.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "airalign/common/circular.h"
#include "airalign/common/error.h"
#include "airalign/data/labels.h"

namespace airalign::align {

const std::vector<int64_t>& pairuav_offsets() {
  static const std::vector<int64_t> d = data::legal_offsets(data::kDefaultFrames);  // docs/pairuav.md §3.2
  return d;
}

Snapped snap_pairuav(double heading_deg, double range_m, const SnapOptions& o) {
  if (!std::isfinite(heading_deg) || !std::isfinite(range_m)) fail("snap: the prediction is not finite");
  if (!(o.sigma_heading_deg > 0) || !(o.sigma_range_m > 0)) fail("snap: σ_h and σ_r must be positive");
  const double h_mod = angles::floor_mod360(heading_deg);
  Snapped best;
  best.cost = std::numeric_limits<double>::infinity();
  for (int64_t d : pairuav_offsets()) {
    const double hd = data::closed_form_heading(d);
    const double rd = data::closed_form_range(d);
    const double eh = angles::circular_distance(h_mod, angles::floor_mod360(hd)) / o.sigma_heading_deg;
    const double er = (range_m - rd) / o.sigma_range_m;
    const double cost = eh * eh + er * er;
    if (cost < best.cost) best = {d, hd, rd == 0.0 ? 0.0 : rd, cost};  // ascending D: ties keep the smaller
  }
  return best;
}

}  // namespace airalign::align
