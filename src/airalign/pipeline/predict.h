// `airalign predict`: the ensemble of a training run applied to a feature store.
//   DIR/predictions.csv   pair_index, heading, range, heading_spread_deg, range_std (eval/predictions_csv.h), rows
//                         sorted by pair_index; self-pairs exactly heading 0, range 0, spreads 0
//   DIR/result.txt        only for a store without labels (a test store): one "%.6f %.6f" line per pair in the
//                         official row order (docs/pairuav.md §5, §7). The store must hold rows 0..n−1 of its split
//                         with no gap (no skipped pair, no scene or pair subset), else no result.txt can be made and
//                         predict refuses, saying why
//   DIR/submission.zip    holding only result.txt (docs/pairuav.md §7)
//   DIR/predict.json      provenance: model run and its identity, store, snap, device, batch, row counts (and, for
//                         a labelled store, the metric under the run's selection rule)
// Nothing is written on any error: outputs are staged in a temp folder beside DIR and moved in at the end.
#pragma once

#include <optional>
#include <string>

#include "airalign/align/snap.h"

#include "airalign/types.h"

namespace airalign::pipeline {

struct PredictOptions {
  std::string features;              // STORE
  std::string model;                 // RUN (the --out of `airalign train`)
  std::string out;                   // DIR
  enum class Snap { Off, PairUAV };  // PairUAV: snap to the dataset's label lattice (align/snap.h)
  Snap snap = Snap::Off;
  align::SnapOptions snap_options;
  Device device;
  int64_t batch = 16384;  // rows per forward pass

  // Fails (UsageError) naming the option and the value; run_predict calls it before anything is read.
  void validate() const;
};

struct PredictResult {
  size_t rows = 0, self_pairs = 0;
  bool wrote_result_txt = false;
  std::optional<double> score;  // labelled store: the score of the predictions under the run's selection rule
};

// --snap: "pairuav" | "off" (also ""); else a UsageError naming the value.
PredictOptions::Snap parse_snap(const std::string& text);
std::string snap_name(PredictOptions::Snap s);

PredictResult run_predict(const PredictOptions& options);

}  // namespace airalign::pipeline
