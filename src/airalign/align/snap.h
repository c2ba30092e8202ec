// `predict --snap pairuav`: PairUAV-specific post-processing, off by default. PairUAV's labels depend only on
// the frame offset D = step(f_b) − step(f_a) (docs/pairuav.md §3.2): heading = wrap180(4 D) degrees (data/labels.h
// writes it in (−180, 180]), range = −0.5 D metres, with D one of the 211 values two frames of 1..54 can give. Snapping
// replaces a continuous prediction (ĥ, r̂) by the labels of the legal D that minimises
//     cost(D) = (circular_distance(ĥ, 4 D) / σ_h)² + ((r̂ − (−0.5 D)) / σ_r)²,
// the negative log-likelihood of independent Gaussian errors. `predict` takes σ_h and σ_r from the training run's
// held-out RMS errors (RUN/summary.json "heldout_rms"), so the more precise of the two predictions decides; LaMP
// fits the same two weights on validation (docs/pairuav.md §9.1). Ties go to the smaller D. A per-row function of the
// prediction: no other pair, no hidden label.
#pragma once

#include <cstdint>
#include <vector>

namespace airalign::align {

struct SnapOptions {
  double sigma_heading_deg = 0;  // <= 0 in PredictOptions: from the run's held-out RMS errors
  double sigma_range_m = 0;
};

struct Snapped {
  int64_t offset = 0;  // D
  double heading = 0;  // wrap180(4 D), degrees
  double range = 0;    // −0.5 D, metres
  double cost = 0;
};

// The legal offsets of PairUAV (54 frames), ascending.
const std::vector<int64_t>& pairuav_offsets();

// σ_h and σ_r must be positive.
Snapped snap_pairuav(double heading_deg, double range_m, const SnapOptions& options);

}  // namespace airalign::align
