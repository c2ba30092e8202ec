// AirAlign's training loss (docs/method.md §4), per batch of N rows:
//   L_head     = smoothL1(ĥ − h), h = (cos θ, sin θ), mean over the 2N elements, β = smooth_l1_beta
//   L_rel-ang  = mean over valid rows of d_i / (θ_mod,i + ε), d_i = circular_distance(θ̂_mod,i, θ_mod,i) (degrees),
//                θ̂ = atan2(ĥ₂, ĥ₁), so the term back-propagates through atan2
//   L_trans    = smoothL1(t̂ − t̄), t̄ = (t − t_min) / (t_max − t_min)
//   L_rel-dist = mean over valid rows of |t̃ − t| / (|t| + ε), t̃ = t̂ (t_max − t_min) + t_min
//   L = L_head + λ_ang L_rel-ang + L_trans + λ_dist L_rel-dist (each relative term can be switched off).
// Validity (the metric's default rule, docs/method.md §6): a row counts in L_rel-ang when θ_mod = floor_mod360(θ) >
// 1e-9 (computed in double from the label) and in L_rel-dist when |t| > 1e-9; a batch without valid rows gives 0 for
// that term. The circular difference is angles::circular_distance, the metric's own helper.
#pragma once

#include "airalign/metric.h"

#include <ATen/ATen.h>

#include <cstdint>

#include "airalign/align/config.h"

namespace airalign::align {

// The metric's default validity threshold (docs/method.md §6), used by the relative loss terms.
inline constexpr double kValidityThreshold = eval::kDefaultZero;

// The loss's settings are the training config's `loss` group (TrainConfig::Loss, which holds their defaults).
struct LossConfig : TrainConfig::Loss {
  LossConfig() = default;
  explicit LossConfig(const TrainConfig::Loss& l) : TrainConfig::Loss(l) {}
  static LossConfig from(const TrainConfig& c) { return LossConfig(c.loss); }
};

// Per-row targets, precomputed once from the labels (float64) and kept on the training device. One [N, 7]
// tensor, so a batch needs a single index_select: columns cos θ, sin θ, θ_mod, ang_valid, t̄, t, dist_valid.
// The fold-batched trainer holds K folds' batches in one [K, B, 7] table (the columns are the last dimension).
struct LossTargets {
  at::Tensor table;  // [N, 7] (or [K, B, 7])
  at::Tensor h() const { return table.narrow(-1, 0, 2); }
  at::Tensor theta_mod() const { return table.select(-1, 2); }
  at::Tensor ang_valid() const { return table.select(-1, 3); }  // 1 / 0
  at::Tensor t_bar() const { return table.select(-1, 4); }
  at::Tensor t() const { return table.select(-1, 5); }
  at::Tensor dist_valid() const { return table.select(-1, 6); }  // 1 / 0
  LossTargets index(const at::Tensor& rows) const { return {table.index_select(0, rows)}; }
  int64_t rows() const { return table.size(0); }
};

// heading (degrees) and range (metres) as float64 CPU tensors [N]; the result has `dtype` (float32 for training,
// float64 in tests). θ_mod and the validity flags are computed in double with angles::floor_mod360.
LossTargets make_loss_targets(const at::Tensor& heading, const at::Tensor& range, double t_min, double t_max,
                              at::ScalarType dtype = at::kFloat);

struct ValidityCounts {
  int64_t rows = 0, left_out_ang = 0, left_out_dist = 0;
};
ValidityCounts count_left_out(const LossTargets& t);

struct LossTerms {
  at::Tensor total, head, rel_ang, trans, rel_dist;  // scalars (rel_* are 0 when switched off)
};

// heading_unit [N, 2] (ĥ, already normalised), trans_norm [N] (t̂ ∈ (0, 1)), targets for the same rows.
LossTerms airalign_loss(const at::Tensor& heading_unit, const at::Tensor& trans_norm, const LossTargets& targets,
                        const LossConfig& config);

// The loss of K folds' batches at once (the fold-batched trainer, align/fold_batch_training.h): heading_unit
// [K, B, 2], trans_norm [K, B], targets [K, B, 7], `rows` [K, B] (1 for a fold's real rows, 0 for the padding of a
// shorter batch). Every term is [K]: fold k's term over its real rows alone, airalign_loss of those rows (the same
// formulas; equal within float rounding, the sums being ordered differently). A fold without real rows gets 0 and
// no gradient; padding rows get neither value nor gradient.
LossTerms airalign_loss_folds(const at::Tensor& heading_unit, const at::Tensor& trans_norm, const LossTargets& targets,
                              const at::Tensor& rows, const LossConfig& config);

}  // namespace airalign::align
