// RUN, the folder a training run writes (`airalign train --out RUN`, pipeline/train.h drives it): what it holds
// and the result records the run's parts share.
//
// Training is K rounds of scene-disjoint cross-validation (docs/method.md §5). Round k trains fresh heads
// on the other K−1 folds with AdamW, scores fold k after every epoch with eval::evaluate (the function `airalign
// eval` uses) under the configured rule, and keeps the epoch with the lowest held-out score.
//
// RUN/ layout:
//   run.json                 what the run is (training config, store fingerprint and dims); a rerun must agree
//   config.json              the full training config (reusable as --config)
//   folds.json               the scene → fold assignment (SceneFolds::to_json)
//   log.csv                  one row per fold and epoch: lr, training loss terms, held-out dist/ang/score, ...
//   curves.svg               held-out score of every fold per epoch; fold_k/curves.svg: that fold's terms
//   summary.json             per fold: best epoch and its held-out metrics; pooled out-of-fold metrics (the
//                            cross-validated score) and the mean of the fold scores. Written last: its presence
//                            marks a finished run.
//   heldout_predictions.csv  out-of-fold predictions of every row (each by its round's best model)
//   fold_k/last.safetensors  checkpoint after the last finished epoch: model, AdamW state, best model so far,
//                            history (written atomically every epoch; the batch order and initialisation are
//                            derived from (seed, fold, epoch), so no RNG state needs saving)
//   fold_k/best.safetensors  the selected model (parameters and standardisation buffers)
//   fold_k/config.json       what Ensemble::load needs: heads spec, t_min/t_max, selected epoch and its metrics
//   fold_k/heldout_predictions.csv
// A killed run (kill -9 at any moment) rerun with the same arguments resumes after the last finished epoch;
// finished folds are not retrained; the result equals that of an uninterrupted run on the same machine.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "airalign/align/config.h"

namespace airalign::align {

struct FoldResult {
  int fold = 0;
  int64_t best_epoch = 0;  // 1-based
  double score = 0, dist = 0, ang = 0;
  int64_t train_rows = 0, val_rows = 0, scenes = 0;
  nlohmann::json metrics;  // eval::metrics_json of the selected epoch
};

struct TrainSummary {
  std::vector<FoldResult> folds;
  double cv_score = 0, cv_dist = 0, cv_ang = 0;  // pooled out-of-fold predictions, one eval::evaluate call
  double mean_fold_score = 0;
  nlohmann::json json;  // what summary.json holds
};

// The work train() counts for a run of `rows` labelled pairs: epochs × (folds − 1) × rows.
inline int64_t train_work(const TrainConfig& config, int64_t rows) {
  return config.epochs * (config.folds - 1) * rows;
}

// File names inside RUN (shared with the ensemble).
inline constexpr const char* kRunFile = "run.json";
inline constexpr const char* kSummaryFile = "summary.json";
inline constexpr const char* kModelFormat = "airalign-heads";
inline constexpr int kModelFormatVersion = 1;
std::string fold_dir_name(int fold);  // "fold_0", ...

}  // namespace airalign::align
