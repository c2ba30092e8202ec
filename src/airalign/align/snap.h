// `predict --snap pairuav`: PairUAV-specific post-processing, off by default. PairUAV's labels depend only on
// the frame offset D = step(f_b) − step(f_a) (pairuav.md §3.2): heading = wrap180(4 D) degrees, range = −0.5 D
// metres, with D one of the 211 values two frames of 1..54 can give. Snapping replaces a continuous prediction
// (ĥ, r̂) by the labels of the legal D that minimises
//     cost(D) = (circular_distance(ĥ, 4 D) / σ_h)² + ((r̂ − (−0.5 D)) / σ_r)²,
// σ_h = 4° and σ_r = 0.5 m by default: one step of D in either quantity costs 1, so both count alike. Ties go to
// the smaller D. This uses no other pair and no hidden label: a per-row function of the prediction.
#pragma once

#include <cstdint>
#include <vector>

namespace airalign::align {

struct SnapOptions {
  double sigma_heading_deg = 4.0;
  double sigma_range_m = 0.5;
};

struct Snapped {
  int64_t offset = 0;  // D
  double heading = 0;  // wrap180(4 D), degrees
  double range = 0;    // −0.5 D, metres
  double cost = 0;
};

// The legal offsets of PairUAV (54 frames), ascending.
const std::vector<int64_t>& pairuav_offsets();

Snapped snap_pairuav(double heading_deg, double range_m, const SnapOptions& options = {});

}  // namespace airalign::align
