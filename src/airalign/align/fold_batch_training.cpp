#include "airalign/align/fold_batch_training.h"

#include <spdlog/spdlog.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "airalign/align/crash_hook.h"
#include "airalign/common/error.h"
#include "airalign/common/runtime.h"

namespace airalign::align {

namespace {

// The shape that broadcasts one value per fold over a stacked tensor of `dim` dimensions: [K, 1, ...].
std::vector<int64_t> per_fold_shape(int64_t k, int64_t dim) {
  std::vector<int64_t> s(static_cast<size_t>(dim), 1);
  s[0] = k;
  return s;
}

at::Tensor stack_folds(const std::vector<at::Tensor>& ts) {
  return at::stack(ts).contiguous();
}

}  // namespace

StackedHeads::StackedHeads(const HeadsSpec& spec, const TrainConfig& cfg, const std::vector<AirAlignHeads>& models,
                           const std::vector<AdamStates>& adam)
    : spec_(spec),
      beta1_(cfg.adam_beta1),
      beta2_(cfg.adam_beta2),
      eps_(cfg.adam_eps),
      weight_decay_(cfg.weight_decay),
      steps_(models.size(), 0) {
  if (models.empty() || adam.size() != models.size())
    fail("fold batch: {} models, {} AdamW states", models.size(), adam.size());
  at::NoGradGuard ng;
  for (const auto& p : models[0]->named_parameters(true)) names_.push_back(p.key());
  for (size_t k = 0; k < adam.size(); ++k)
    if (!adam[k].empty() && adam[k].size() != names_.size())
      fail("fold batch: fold {}: AdamW state for {} parameters, the model has {}", k, adam[k].size(), names_.size());
  for (size_t j = 0; j < names_.size(); ++j) {
    std::vector<at::Tensor> p, m, v;
    for (size_t k = 0; k < models.size(); ++k) {
      const auto& t = *models[k]->named_parameters(true).find(names_[j]);
      p.push_back(t.detach());
      if (adam[k].empty()) {
        m.push_back(at::zeros_like(t));
        v.push_back(at::zeros_like(t));
      } else {
        const auto& [name, s] = adam[k][j];
        if (name != names_[j]) fail("fold batch: AdamW state of {} where {} was expected", name, names_[j]);
        m.push_back(s.exp_avg);
        v.push_back(s.exp_avg_sq);
      }
    }
    params_.push_back(stack_folds(p).requires_grad_(true));
    exp_avg_.push_back(stack_folds(m));
    exp_avg_sq_.push_back(stack_folds(v));
  }
  for (size_t k = 0; k < models.size(); ++k) {
    // One step count per fold: every parameter of a round takes every step.
    for (const auto& [name, s] : adam[k])
      if (s.step != adam[k][0].second.step)
        fail("fold batch: fold {}: the AdamW step counts of its parameters differ ({} has {}, {} has {})", k, name,
             s.step, adam[k][0].first, adam[k][0].second.step);
    if (!adam[k].empty()) steps_[k] = adam[k][0].second.step;
  }
  for (const auto& b : models[0]->named_buffers(true)) {
    std::vector<at::Tensor> per_fold;
    for (const auto& m : models) per_fold.push_back(m->named_buffers(true).find(b.key())->detach());
    buffers_.push_back(stack_folds(per_fold));
  }
}

at::Tensor StackedHeads::step(const at::Tensor& f_cam, const at::Tensor& f_pts, const LossTargets& targets,
                              const at::Tensor& rows, const std::vector<char>& active, const std::vector<double>& lr,
                              const LossConfig& loss) {
  const int64_t K = folds();
  if (static_cast<int64_t>(active.size()) != K || static_cast<int64_t>(lr.size()) != K)
    fail("fold batch: a step needs one active flag and one learning rate per fold ({})", K);
  std::vector<at::Tensor> state = params_;
  state.insert(state.end(), buffers_.begin(), buffers_.end());
  auto out = heads_forward(spec_, HeadsTensors::from_state(spec_, state), f_cam, f_pts);
  auto L = airalign_loss_folds(out.heading_unit, out.trans_norm, targets, rows, loss);
  // The folds' losses are independent: the gradient of their sum is each fold's own gradient.
  auto grads = torch::autograd::grad({L.total.sum()}, params_);

  at::NoGradGuard ng;
  // AdamW as torch::optim::AdamW steps one parameter, with one learning rate, bias correction and decay per fold:
  //   p ← p (1 − lr·wd);  m ← β₁ m + (1 − β₁) g;  v ← β₂ v + (1 − β₂) g²;
  //   p ← p − lr / (1 − β₁ᵗ) · m / (√v / √(1 − β₂ᵗ) + ε),  t: the fold's step count after this step.
  std::vector<double> decay(static_cast<size_t>(K), 1.0), step_size(static_cast<size_t>(K), 0.0),
      sqrt_bc2(static_cast<size_t>(K), 1.0);
  bool all_active = true;
  for (size_t k = 0; k < static_cast<size_t>(K); ++k) {
    if (!active[k]) {
      all_active = false;
      continue;
    }
    const auto t = static_cast<double>(steps_[k] + 1);
    decay[k] = 1 - lr[k] * weight_decay_;
    step_size[k] = lr[k] / (1 - std::pow(beta1_, t));
    sqrt_bc2[k] = std::sqrt(1 - std::pow(beta2_, t));
  }
  const auto opts = params_[0].options();
  auto on_device = [&](const std::vector<double>& v) { return at::tensor(v, at::kDouble).to(opts); };
  auto decay_t = on_device(decay), step_size_t = on_device(step_size), sqrt_bc2_t = on_device(sqrt_bc2);
  at::Tensor keep;
  if (!all_active) {
    std::vector<int64_t> a(active.begin(), active.end());
    keep = at::tensor(a, at::kLong).to(opts.device()) > 0;
  }
  for (size_t j = 0; j < params_.size(); ++j) {
    const auto shape = per_fold_shape(K, params_[j].dim());
    const auto& g = grads[j];
    auto m = exp_avg_[j].mul(beta1_).add_(g, 1 - beta1_);
    auto v = exp_avg_sq_[j].mul(beta2_).addcmul_(g, g, 1 - beta2_);
    auto denom = (v.sqrt() / sqrt_bc2_t.view(shape)).add_(eps_);
    auto p = params_[j].mul(decay_t.view(shape)).sub_(m / denom * step_size_t.view(shape));
    if (!all_active) {  // the folds without a batch keep everything as it was
      auto k = keep.view(shape);
      p = at::where(k, p, params_[j]);
      m = at::where(k, m, exp_avg_[j]);
      v = at::where(k, v, exp_avg_sq_[j]);
    }
    params_[j].copy_(p);
    exp_avg_[j] = m;
    exp_avg_sq_[j] = v;
  }
  for (size_t k = 0; k < static_cast<size_t>(K); ++k)
    if (active[k]) ++steps_[k];
  return at::stack({L.total, L.head, L.rel_ang, L.trans, L.rel_dist}, 1).detach();
}

void StackedHeads::copy_to(int64_t k, AirAlignHeads& model) const {
  at::NoGradGuard ng;
  auto params = model->named_parameters(true);
  for (size_t j = 0; j < names_.size(); ++j) params.find(names_[j])->copy_(params_[j][k]);
}

AdamStates StackedHeads::adam_state(int64_t k) const {
  AdamStates s;
  for (size_t j = 0; j < names_.size(); ++j)
    s.emplace_back(names_[j], AdamState{exp_avg_[j][k], exp_avg_sq_[j][k], steps_[static_cast<size_t>(k)]});
  return s;
}

void FoldBatchTrainer::train(const std::vector<FoldCheckpoint>& ckpts, std::vector<FoldState>& states,
                             Progress& progress,
                             const std::function<void(int fold, int64_t epoch)>& after_epoch) const {
  const TrainConfig& cfg = r_.config();
  const RunData& d = r_.data();
  const int K = static_cast<int>(cfg.folds);
  if (std::all_of(states.begin(), states.end(), [&](const FoldState& st) { return st.epochs_done >= cfg.epochs; }))
    return;
  // Every fold has its slot, a finished one too (it never steps): the batch shapes, and with them every fold's
  // arithmetic, are those of the uninterrupted run whichever rounds a resumed run still has to train.
  struct Round {
    std::vector<int64_t> val_rows;
    at::Tensor train_idx;
    int64_t n_train = 0, pad_row = 0;
  };
  std::vector<Round> rounds(static_cast<size_t>(K));
  std::vector<AirAlignHeads> models;
  std::vector<AdamStates> adam(static_cast<size_t>(K));
  int64_t width = 1;  // B: the rows of every fold's batch, padding included
  for (int k = 0; k < K; ++k) {
    auto& r = rounds[static_cast<size_t>(k)];
    auto& st = states[static_cast<size_t>(k)];
    const auto train_rows = d.folds.rows_not_in(k);
    r.val_rows = d.folds.rows_in(k);
    r.n_train = static_cast<int64_t>(train_rows.size());
    r.pad_row = train_rows.front();
    r.train_idx = at::tensor(train_rows, at::kLong).to(d.device);
    width = std::max(width, std::min(cfg.batch, r.n_train));
    models.push_back(r_.make_model(k, r.train_idx));
    if (st.epochs_done >= cfg.epochs) continue;
    if (ckpts[static_cast<size_t>(k)].resume(st, models.back(), adam[static_cast<size_t>(k)], d.device))
      spdlog::info("train: fold {}/{}: resuming after epoch {} (best so far: epoch {}, score {:.6f})", k + 1, cfg.folds,
                   st.epochs_done, st.best_epoch, st.best_score);
    r_.log_round(k, r.train_idx, r.val_rows.size());
  }
  StackedHeads heads(r_.heads(), cfg, models, adam);
  spdlog::info(
      "train: fold-batched: the {} folds' heads stacked, every step one batch of {} rows per fold (shorter "
      "batches padded, the padding masked out)",
      K, width);
  const auto long_opts = at::TensorOptions().dtype(at::kLong).device(d.device);
  const auto float_opts = at::TensorOptions().dtype(at::kFloat).device(d.device);
  const int64_t cam = r_.heads().cam_dim, pts = r_.heads().pts_dim;

  for (;;) {
    if (d.device.is_cpu()) adapt_threads();  // fit the threads to the cores other processes leave free
    // One pass: every unfinished round runs its next epoch (after a resume they may stand at different epochs).
    std::vector<char> todo(static_cast<size_t>(K), 0);
    std::vector<int64_t> epoch(static_cast<size_t>(K), 0), batches(static_cast<size_t>(K), 0);
    std::vector<double> lr(static_cast<size_t>(K), 0.0);
    int64_t steps = 0;
    for (size_t k = 0; k < static_cast<size_t>(K); ++k) {
      if (states[k].epochs_done >= cfg.epochs) continue;
      todo[k] = 1;
      epoch[k] = states[k].epochs_done;
      lr[k] = r_.learning_rate(epoch[k]);
      batches[k] = (rounds[k].n_train + cfg.batch - 1) / cfg.batch;
      steps = std::max(steps, batches[k]);
    }
    if (steps == 0) break;
    const auto t0 = std::chrono::steady_clock::now();
    // Every fold's rows of this epoch in its batch order, padded to `steps` batches of `width` rows with the fold's
    // first training row; `real` marks the rows that count. Batch b of a fold is rows [b·batch, min(n, (b+1)·batch))
    // of its order, as FoldTrainer cuts them; they lie at [b·width, ...) here, the same place: width is the batch,
    // or, when every fold has fewer rows than one batch, at least every fold's rows (one batch each).
    auto order = at::empty({K, steps * width}, long_opts);
    auto real = at::zeros({K, steps * width}, float_opts);
    std::vector<int64_t> real_rows(static_cast<size_t>(K) * static_cast<size_t>(steps), 0);  // [K, steps]
    for (int k = 0; k < K; ++k) {
      const auto& r = rounds[static_cast<size_t>(k)];
      auto row = order[k];
      row.fill_(r.pad_row);
      if (!todo[static_cast<size_t>(k)]) continue;
      auto perm = r_.epoch_order(k, epoch[static_cast<size_t>(k)], r.n_train);
      row.narrow(0, 0, r.n_train).copy_(r.train_idx.index_select(0, perm));
      real[k].narrow(0, 0, r.n_train).fill_(1.0);
      for (int64_t b = 0; b < batches[static_cast<size_t>(k)]; ++b)
        real_rows[static_cast<size_t>(k * steps + b)] = std::min(cfg.batch, r.n_train - b * cfg.batch);
    }
    auto real_rows_t =
        at::tensor(real_rows, at::kLong).to(at::TensorOptions().dtype(at::kDouble).device(d.device)).view({K, steps});
    auto sums = at::zeros({K, 5}, at::TensorOptions().dtype(at::kDouble).device(d.device));
    for (int64_t s = 0; s < steps; ++s) {
      auto idx = order.narrow(1, s * width, width).reshape({-1});
      auto [flat_cam, flat_pts] = gather_features(d, idx, at::kFloat);
      auto f_cam = flat_cam.view({K, width, cam}), f_pts = flat_pts.view({K, width, pts});
      LossTargets targets{d.targets.table.index_select(0, idx).view({K, width, -1})};
      std::vector<char> active(static_cast<size_t>(K), 0);
      int64_t n = 0;
      for (size_t k = 0; k < static_cast<size_t>(K); ++k) {
        active[k] = s < batches[k] ? 1 : 0;
        n += real_rows[k * static_cast<size_t>(steps) + static_cast<size_t>(s)];
      }
      auto terms = heads.step(f_cam, f_pts, targets, real.narrow(1, s * width, width), active, lr, r_.loss());
      sums += terms.to(at::kDouble) * real_rows_t.narrow(1, s, 1);  // each fold's terms weighted by its rows
      progress.advance(n);
      if (s == 0)
        for (int k = 0; k < K; ++k)
          if (todo[static_cast<size_t>(k)]) crash_point("batch", k, epoch[static_cast<size_t>(k)] + 1);
    }
    auto sums_cpu = sums.to(at::kCPU).contiguous();
    for (int k = 0; k < K; ++k) {
      if (!todo[static_cast<size_t>(k)]) continue;
      auto& r = rounds[static_cast<size_t>(k)];
      auto& model = models[static_cast<size_t>(k)];
      auto& st = states[static_cast<size_t>(k)];
      const int64_t ep1 = epoch[static_cast<size_t>(k)] + 1;
      heads.copy_to(k, model);
      r_.end_epoch(
          k, ep1, lr[static_cast<size_t>(k)], sums_cpu.data_ptr<double>() + 5 * k, r.n_train, r.val_rows, t0, model, st,
          [&] { ckpts[static_cast<size_t>(k)].save(k, model, heads.adam_state(k), st); }, progress);
      after_epoch(k, ep1);
    }
  }
}

}  // namespace airalign::align
