// Training AirAlign's heads (`airalign train`, docs/train-predict.md): K scene-disjoint folds on a feature store,
// the best epoch of each kept. Resumable: a rerun continues after the last finished epoch. Needs airalign::airalign.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "airalign/types.h"

namespace airalign {

// The training config is the paper's (docs/method.md §3-§5) unless changed: first `config` (a JSON file of
// config keys), then each `set` ("key=value", the keys of a config file, as `--set`), then each option given here.
// Every value is checked; an unknown key or a value out of range is a UsageError naming it.
struct TrainOptions {
  std::filesystem::path features;  // the labelled store
  std::filesystem::path out;       // RUN
  std::filesystem::path config;
  std::vector<std::string> set;
  std::optional<int64_t> folds, epochs, batch, hidden;
  std::optional<double> lr;
  std::optional<uint64_t> seed;
  std::optional<Device> device;
  std::optional<bool> fold_batched;
};

struct FoldSummary {
  int fold = 0;
  int64_t best_epoch = 0;               // 1-based
  double score = 0, dist = 0, ang = 0;  // held-out metrics of that epoch
  int64_t train_rows = 0, val_rows = 0, scenes = 0;
};

struct TrainSummary {
  std::vector<FoldSummary> folds;
  double cv_score = 0, cv_dist = 0, cv_ang = 0;  // the pooled out-of-fold predictions
  double mean_fold_score = 0;
};

TrainSummary train(const TrainOptions& options);

}  // namespace airalign
