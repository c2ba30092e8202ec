// `airalign ablate`: the AirAlign paper's ablation table (docs/ablation.md) in one command. Every row is an ordinary
// training run (pipeline/train.h) of the base training config with the row's switches applied; the rows are scored
// on a labelled test split through `predict` (pipeline/predict.h), or by their cross-validated held-out predictions
// when no test split is given, and the table sets each row against the main row and against the paper's values
// (docs/method.md §7).
//
// DIR layout:
//   ablate.json                what this ablation is (base training config, store fingerprint); a rerun must agree
//   <row>/seed_<S>/            the run folder of one row and seed (usable by `predict`, `align`)
//   predict/<row>/seed_<S>/    that run's `predict` output on the test split (only with a test split)
//   ablation.json              the table as data: per row its runs, mean ± sd over seeds, delta against main
//   ablation.md, ablation.html, ablation.svg   the table for people; the bar chart of score per row with its spread
// A killed ablation rerun with the same arguments resumes: finished runs are read back (not retrained), an
// unfinished one resumes after its last finished epoch; the table equals that of an uninterrupted run. The table
// files are rewritten after every finished row, so a long ablation shows the rows done so far.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "airalign/align/config.h"

namespace airalign::pipeline {

// One row of the paper's Table 2 (docs/method.md §7).
struct AblationRow {
  std::string name;                             // what --rows takes: main, folds3, ...
  std::string what;                             // the paper's wording
  std::vector<std::string> sets;                // TrainConfig::set overrides applied to the base config
  std::string switch_text;                      // the same as a `train` user types it ("--folds 3")
  double paper_score = 0;                       // PairUAV test score in the paper
  std::optional<double> paper_dist, paper_ang;  // given by the paper for the main row only
};

// The paper's eight rows, main first (the table's order).
const std::vector<AblationRow>& ablation_rows();
// The config keys the rows vary; the base config must leave them at their defaults (the main row's values).
const std::vector<std::string>& ablation_varied_keys();
std::string ablation_row_names();  // "main, folds3, ..." (for messages and help)

struct AblationOptions {
  std::string features;  // labelled training store
  std::string out;       // DIR
  std::string test;      // test store ("" : score by the cross-validated held-out predictions)
  std::string truth;     // labels of the test split when its store has none (result.txt, predictions.csv, a store)
  std::vector<std::string> rows;  // names; empty: all. The main row always runs (the deltas need it)
  int64_t seeds = 1;              // seeds base.seed, base.seed + 1, ... per row
  align::TrainConfig base;        // every training option but the rows' switches

  // Fails (UsageError) naming the option: an unknown row (listing the known ones), --truth without --test, seeds
  // out of 1..1000, a base config that sets a key the rows vary, a config value out of range.
  void validate() const;
};

struct AblationRun {
  uint64_t seed = 0;
  std::string dir;  // relative to DIR
  double dist = 0, ang = 0, score = 0;
};

struct Spread {
  double mean = 0;
  std::optional<double> sd;  // sample standard deviation (n − 1); none with one seed
};

struct AblationRowResult {
  AblationRow row;
  std::vector<AblationRun> runs;  // one per seed
  Spread dist, ang, score;
  double delta_score = 0;           // mean score − the main row's mean score
  std::optional<double> delta_se;   // standard error of that difference (Welch), with two or more seeds
  std::optional<bool> above_noise;  // |delta| > 2 delta_se
};

struct AblationResult {
  std::vector<AblationRowResult> rows;  // table order, main first
  nlohmann::json json;                  // what ablation.json holds
  std::string markdown;                 // what ablation.md holds
};

// Validates the options and the inputs (the store's labels and scenes, the test split and its truth) before DIR
// is created or touched, trains what is not done yet with one progress bar (rate, ETA) over all rows, scores,
// and writes the table files.
AblationResult run_ablation(const AblationOptions& options);

inline constexpr const char* kAblationIdentityFile = "ablate.json";
inline constexpr const char* kAblationFormat = "airalign-ablation";

}  // namespace airalign::pipeline
