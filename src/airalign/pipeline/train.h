// `airalign train`: the training controller (docs/method.md §5, docs/train-predict.md). RUN's layout and the result
// records: align/run_layout.h.
//
// Code map: pipeline/train.cpp is the controller that drives the parts, each of which does one job:
//   align/run_folder.h     RUN itself: identity, run.json resume check, lock, stale temp files, folds/config.json
//   align/checkpoint.h     fold_k/last.safetensors: model, AdamW state, best model, history
//   align/fold_training.h  one round: the data on the device, the epoch loop, held-out scoring, best epoch
//   align/fold_batch_training.h  all rounds as one batched model (fold_batched): same per-fold results
//   align/run_summary.h    log.csv, the curves, each fold's exported model, heldout_predictions.csv, summary.json
//   align/epoch_record.h   one row of log.csv and of a checkpoint's history, from one field table
//   align/crash_hook.h     the test-only AIRALIGN_TRAIN_CRASH hook of the resume tests
#pragma once

#include <string>
#include <vector>

#include "airalign/align/config.h"
#include "airalign/align/run_layout.h"
#include "airalign/features/store.h"

namespace airalign {
class Progress;
}

namespace airalign::pipeline {

using align::FoldResult;
using align::TrainSummary;

// The training config as the controller takes it (align/config.h): its keys, their checks, and the field table that
// the named flags of `train` and `ablate` bind to.
using align::copy_train_field;
using align::named_train_flags;
using align::train_field;
using align::TrainConfig;

// The paper's config (docs/method.md §3-§5), then the JSON file `config_path` (none when empty), then each
// "key=value" of `sets` in order, each with the config's own checks and messages (`--config`, `--set`, the Python
// module's train()). Not yet validated as a whole: a caller adds its named options first, then validates.
TrainConfig resolve_train_config(const std::string& config_path, const std::vector<std::string>& sets);

// Trains (or resumes) RUN from a loaded labelled table, with progress (rate, ETA) on stderr. `store_dir` is
// recorded in run.json. Inputs are checked before RUN is created or touched (labels present, enough scenes, the
// device exists); a RUN started with another config or store is refused.
// With `progress` (a job that trains several runs, such as `airalign ablate`), the run reports into that bar instead
// of its own: the work its checkpoints show done is skipped (Progress::skip), the rest advanced, in "pairs" (epochs
// times training rows, (K − 1) × rows per epoch over the K rounds); the caller finishes the bar.
TrainSummary train(const features::FeatureTable& table, const std::string& store_dir, const std::string& run_dir,
                   const align::TrainConfig& config, Progress* progress = nullptr);

// load_store(store_dir) (fully validated: missing shards, mismatched dims, NaN features are errors) + train(...).
TrainSummary train_from_store(const std::string& store_dir, const std::string& run_dir,
                              const align::TrainConfig& config);

}  // namespace airalign::pipeline
