// The fold ensemble of a training run applied to a feature store (`airalign predict`, docs/train-predict.md):
// OUT/predictions.csv, predict.json, and for a test store result.txt + submission.zip. Nothing is written on an
// error. Needs airalign::airalign.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>

#include "airalign/types.h"

namespace airalign {

struct PredictOptions {
  std::filesystem::path features;  // STORE
  std::filesystem::path model;     // RUN
  std::filesystem::path out;
  enum class Snap { Off, PairUAV };  // PairUAV: snap to the dataset's label lattice (docs/train-predict.md)
  Snap snap = Snap::Off;
  // With Snap::PairUAV: the σ of the snap cost's heading (degrees) and range (metres) terms, as --snap-sigma-heading
  // / --snap-sigma-range; 0 takes the run's held-out RMS error of that quantity.
  double snap_sigma_heading_deg = 0, snap_sigma_range_m = 0;
  Device device;
  int64_t batch = 16384;  // rows per forward pass
};

struct PredictSummary {
  size_t rows = 0, self_pairs = 0;
  bool wrote_result_txt = false;
  std::optional<double> score;  // a labelled store: the score under the run's selection rule
};

PredictSummary predict(const PredictOptions& options);

}  // namespace airalign
