// `airalign demo`, the demo controller: AirAlign end to end on data it makes itself. Synthesises PairUAV-style orbit
// scenes, uses the official checkpoint if given (else a small π³ of the real architecture with seeded random weights:
// the same code path), extracts features, trains the K folds on a short schedule, predicts the test split, scores the
// written result.txt against the written truth with the function `airalign eval` uses, compares with a trivial
// baseline (the training mean), prints a table, and writes a report and OUT/summary.json.
#pragma once

#include <cstdint>
#include <string>

#include "airalign/types.h"

namespace airalign::pipeline {

struct DemoOptions {
  std::string out = "airalign-demo";
  std::string weights, config;
  Device device;
  ComputeDtype dtype = ComputeDtype::Auto;
  bool quick = false;
  bool ablate = false;  // also run the paper's ablation rows on the demo's stores (pipeline/ablation.h)
  int64_t ablate_seeds = 1;
  uint64_t seed = 1;
  // sizes (0: from the preset)
  int train_scenes = 0, test_scenes = 0, frames = 0, synth_size = 0;
  int64_t image_size = 0, epochs = 0;

  // Fails (UsageError) naming the option and the value, before the demo makes anything.
  void validate() const;
};

// Makes the scenes, extracts, trains, predicts, scores, follows the approach flight (and with `ablate` runs the
// ablation), writes OUT/report/index.html and OUT/summary.json, and prints the score table on stdout.
void run_demo(const DemoOptions& o);

}  // namespace airalign::pipeline
