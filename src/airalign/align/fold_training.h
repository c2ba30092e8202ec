// One round of the K-fold training (docs/method.md §5): fresh heads trained on the other K−1 folds with AdamW, the
// held-out fold scored after every epoch with eval::evaluate (the function `airalign eval` uses) under the
// configured rule, and the epoch with the lowest held-out score kept (ties keep the earlier epoch). Every epoch
// ends with the round's checkpoint (align/checkpoint.h); a resumed round continues after its last saved epoch.
// The controller (pipeline/train.cpp) drives the rounds; this file knows one round.
#pragma once

#include <ATen/ATen.h>
#include <c10/core/Device.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <utility>
#include <vector>

#include "airalign/align/checkpoint.h"
#include "airalign/align/config.h"
#include "airalign/align/folds.h"
#include "airalign/align/heads.h"
#include "airalign/align/losses.h"
#include "airalign/common/progress.h"
#include "airalign/features/store.h"
#include "airalign/metric.h"

namespace airalign::align {

// Everything the rounds share: device copies of the features, loss targets, truths, folds.
struct RunData {
  c10::Device device{c10::kCPU};
  at::Tensor f_cam, f_pts;  // the store dtype, on the device (resident) or in host memory
  bool resident = true;     // false: the features did not fit the GPU; batches are gathered on the host and copied
  LossTargets targets;      // float32, on the device
  std::vector<double> heading, range;
  std::vector<char> is_self;
  std::vector<int64_t> pair_index;
  SceneFolds folds;
};

// Moves the table's features and loss targets to `device` once (in the store's dtype: batches are cast there), or,
// where the features do not fit the GPU (features_fit), keeps the features in host memory and copies each batch.
// Either way the batches hold the same numbers.
RunData load_run_data(const features::FeatureTable& table, const TrainConfig& cfg, SceneFolds folds,
                      c10::Device device);

// Whether features of `bytes` stay resident on a GPU with `free` bytes free: at most 70 % of it, the rest left to the
// heads, their batches, the targets and the allocator's slack.
bool features_fit(int64_t bytes, int64_t free);
// The features of `rows` (row numbers, int64 on d.device) as `dtype` on d.device: [n, cam], [n, pts].
std::pair<at::Tensor, at::Tensor> gather_features(const RunData& d, const at::Tensor& rows, c10::ScalarType dtype);

// Heading (degrees) and range (metres) of one model for `rows` (row numbers), self-pairs forced to 0 0 as `airalign
// predict` does, so the held-out score is the score of what predict would write. Fails on a non-finite prediction.
std::pair<std::vector<double>, std::vector<double>> predict_rows(const AirAlignHeads& model, const RunData& d,
                                                                 const std::vector<int64_t>& rows, int64_t chunk,
                                                                 double t_min, double t_max);
// eval::evaluate of predictions for `rows` against their truths.
eval::Metrics score_rows(const RunData& d, const std::vector<int64_t>& rows, const std::vector<double>& ph,
                         const std::vector<double>& pr, eval::Rule rule);

class FoldTrainer {
 public:
  FoldTrainer(const TrainConfig& cfg, HeadsSpec heads, const RunData& data);

  // Trains round `fold` from where `st` stands (resuming from `ckpt` when it exists) to the last epoch, saving
  // `ckpt` after every epoch and then calling after_epoch(epoch).
  void train(int fold, const FoldCheckpoint& ckpt, FoldState& st, Progress& progress,
             const std::function<void(int64_t epoch)>& after_epoch) const;

  // The parts of a round, shared with the fold-batched trainer (align/fold_batch_training.h), so that both run
  // every round the same way.
  // Fresh heads of round `fold` (seeded from the run seed and the fold), with the standardisation buffers of its
  // training rows when the config asks for them, on the device.
  AirAlignHeads make_model(int fold, const at::Tensor& train_idx) const;
  double learning_rate(int64_t epoch) const;  // epoch: 0-based
  // The order in which round `fold` visits its n_train training rows in (0-based) `epoch`, on the device: a pure
  // function of (seed, fold, epoch), so nothing to checkpoint and identical on resume.
  at::Tensor epoch_order(int fold, int64_t epoch, int64_t n_train) const;
  // Logs the round's sizes and what the relative loss terms leave out of its training rows.
  void log_round(int fold, const at::Tensor& train_idx, size_t val_rows) const;
  // The end of epoch `ep1` (1-based) of round `fold`: `sums` (5 doubles: the training loss and its 4 terms, each
  // summed over the rows of every batch weighted by the batch's rows) divided by n_train, the held-out rows
  // scored, the best epoch kept (ties keep the earlier), the epoch appended to st.history, save() writing the
  // checkpoint, and the crash points of align/crash_hook.h. Fails when training diverged.
  void end_epoch(int fold, int64_t ep1, double lr, const double* sums, int64_t n_train,
                 const std::vector<int64_t>& val_rows, std::chrono::steady_clock::time_point t0, AirAlignHeads& model,
                 FoldState& st, const std::function<void()>& save, Progress& progress) const;
  const TrainConfig& config() const { return cfg_; }
  const HeadsSpec& heads() const { return heads_; }
  const LossConfig& loss() const { return loss_; }
  const RunData& data() const { return d_; }

 private:
  // The standardisation buffers from the round's training rows.
  void standardize(AirAlignHeads& model, const at::Tensor& train_idx) const;

  const TrainConfig& cfg_;
  HeadsSpec heads_;
  LossConfig loss_;
  eval::Rule rule_;
  const RunData& d_;
};

}  // namespace airalign::align
