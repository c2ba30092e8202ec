// Fold-batched training (docs/method.md §5, "Fold-batched training"; `fold_batched = true`): the rounds of a run
// trained as one batched model. The K heads' parameters are stacked ([K, ...]), every layer is one batched matmul,
// and each step feeds every fold its own next batch ([K, B, ·], gathered with one index_select on the device), so
// the folds share kernels instead of taking turns. Per fold everything is what FoldTrainer does for that round (the
// parts are FoldTrainer's own: initialisation, standardisation, batch order, learning rate, end of epoch): the same
// batches (a shorter fold's batches are padded to B rows and the padding is masked out of the loss), the same loss
// (align/losses.h, airalign_loss_folds), AdamW with the same hyper-parameters and a step count per fold, the same
// held-out scoring and selection after every epoch, and the same checkpoint file per fold. A fold without a batch
// left in a step takes no optimiser step (no weight decay, no moment update). The results equal those of the rounds
// run one after another within float rounding (other kernels and summation orders), not bit for bit.
#pragma once

#include <ATen/ATen.h>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "airalign/align/checkpoint.h"
#include "airalign/align/config.h"
#include "airalign/align/fold_training.h"
#include "airalign/align/heads.h"
#include "airalign/align/losses.h"
#include "airalign/common/progress.h"

namespace airalign::align {

// K heads stacked along a leading fold dimension: every parameter (named_parameters() order) with its AdamW
// moments, a step count per fold, and the standardisation buffers. bench/bench_train times its step().
class StackedHeads {
 public:
  // From K models (their current parameters and buffers, all on one device) and their AdamW states (an empty
  // AdamStates: a fresh optimiser, step 0); the AdamW settings are the config's.
  StackedHeads(const HeadsSpec& spec, const TrainConfig& cfg, const std::vector<AirAlignHeads>& models,
               const std::vector<AdamStates>& adam);

  int64_t folds() const { return static_cast<int64_t>(steps_.size()); }
  // One AdamW step of every fold k with active[k] (at learning rate lr[k]) on its batch: f_cam [K, B, cam_dim] and
  // f_pts [K, B, pts_dim] in float32, targets [K, B, 7], rows [K, B] (1: a real row of fold k, 0: padding). The
  // other folds' parameters, moments and step counts stay exactly as they are. Returns the loss and its four terms
  // per fold, [K, 5] (detached).
  at::Tensor step(const at::Tensor& f_cam, const at::Tensor& f_pts, const LossTargets& targets, const at::Tensor& rows,
                  const std::vector<char>& active, const std::vector<double>& lr, const LossConfig& loss);
  // Fold k's parameters into `model` (one of the K models it was built from, or one of the same spec).
  void copy_to(int64_t k, AirAlignHeads& model) const;
  // Fold k's AdamW state, as its checkpoint stores it.
  AdamStates adam_state(int64_t k) const;

 private:
  HeadsSpec spec_;
  double beta1_, beta2_, eps_, weight_decay_;
  std::vector<std::string> names_;                         // parameter names
  std::vector<at::Tensor> params_, exp_avg_, exp_avg_sq_;  // [K, ...] each; params_ require grad
  std::vector<at::Tensor> buffers_;  // [K, dim]: the standardisation buffers (named_buffers order)
  std::vector<int64_t> steps_;       // AdamW steps taken, per fold
};

class FoldBatchTrainer {
 public:
  explicit FoldBatchTrainer(const FoldTrainer& rounds) : r_(rounds) {}

  // Trains every round whose state is unfinished (states[k].epochs_done < epochs, resuming each from ckpts[k]
  // when it exists) to the last epoch, all at once: in each pass every unfinished round runs its next epoch. After
  // a round's epoch: ckpts[k] saved, then after_epoch(k, epoch).
  void train(const std::vector<FoldCheckpoint>& ckpts, std::vector<FoldState>& states, Progress& progress,
             const std::function<void(int fold, int64_t epoch)>& after_epoch) const;

 private:
  const FoldTrainer& r_;
};

}  // namespace airalign::align
