// A round's checkpoint, RUN/fold_k/last.safetensors, rewritten atomically after every epoch: the model, its AdamW
// state, the best model so far (clones, CPU) and the round's history (EpochRecord JSON) with the best epoch and its
// metrics in the metadata. The batch order and initialisation derive from (seed, fold, epoch), so no RNG state is
// saved. The metadata carries the run's identity: a checkpoint of another run is refused, not resumed.
#pragma once

#include <ATen/ATen.h>
#include <c10/core/Device.h>
#include <torch/optim/adamw.h>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "airalign/align/epoch_record.h"
#include "airalign/align/heads.h"

namespace airalign::align {

// A round's progress: what its checkpoint holds besides the current model and the optimiser.
struct FoldState {
  int64_t epochs_done = 0;
  int64_t best_epoch = 0;
  double best_score = std::numeric_limits<double>::infinity();
  nlohmann::json best_metrics;
  std::vector<EpochRecord> history;
  std::vector<std::pair<std::string, at::Tensor>> best;  // clones of the selected model's state (CPU)
};

// One parameter's AdamW state, as a checkpoint stores it ("adam.<name>.exp_avg", ..., and its step count).
struct AdamState {
  at::Tensor exp_avg, exp_avg_sq;
  int64_t step = 0;
};
using AdamStates = std::vector<std::pair<std::string, AdamState>>;  // by parameter name, named_parameters() order

class FoldCheckpoint {
 public:
  // `identity`: the run's (RunFolder::identity); `heads`: the spec the saved models must fit; `epochs`: the run's
  // schedule, which a checkpoint's progress may not exceed.
  FoldCheckpoint(std::filesystem::path path, std::string identity, HeadsSpec heads, int64_t epochs);

  const std::filesystem::path& path() const { return path_; }
  void save(int fold, const AirAlignHeads& model, const torch::optim::AdamW& opt, const FoldState& st) const;
  // The same file from the AdamW state held elsewhere (the fold-batched trainer's stacked moments).
  void save(int fold, const AirAlignHeads& model, const AdamStates& adam, const FoldState& st) const;
  // The header and the best model into `st` (names and shapes checked): what a resumed run needs to know before
  // training. False when there is no checkpoint yet.
  bool read(FoldState& st) const;
  // read(st), then the current model's parameters and the AdamW state (moments onto `device`).
  bool resume(FoldState& st, AirAlignHeads& model, torch::optim::AdamW& opt, c10::Device device) const;
  // The same, the AdamW state returned for every parameter (float32, on `device`).
  bool resume(FoldState& st, AirAlignHeads& model, AdamStates& adam, c10::Device device) const;

 private:
  bool load(FoldState& st, AirAlignHeads* model, AdamStates* adam, c10::Device device) const;

  std::filesystem::path path_;
  std::string identity_;
  HeadsSpec heads_;
  int64_t epochs_;
};

}  // namespace airalign::align
