#include "airalign/align/fold_training.h"

#include <ATen/CPUGeneratorImpl.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>

#include "airalign/align/crash_hook.h"
#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/runtime.h"
#include "airalign/eval/report.h"

namespace airalign::align {

RunData load_run_data(const features::FeatureTable& table, const TrainConfig& cfg, SceneFolds folds,
                      c10::Device device) {
  auto t0 = std::chrono::steady_clock::now();
  RunData d;
  d.device = device;
  d.folds = std::move(folds);
  // Loaded once to the device in the store's dtype (f16: 2M × 3072 is 12.5 GB) where it fits; batches are cast there.
  const int64_t bytes = static_cast<int64_t>(table.f_cam.nbytes() + table.f_pts.nbytes());
  if (device.is_cuda()) {
    const int64_t free = device_free_memory_bytes(device);
    d.resident = features_fit(bytes, free);
    if (d.resident)
      spdlog::info("train: the features ({:.2f} GB) stay on {} ({:.2f} GB free)", bytes / 1e9, device.str(),
                   free / 1e9);
    else
      spdlog::warn(
          "train: the features ({:.2f} GB) do not fit {} ({:.2f} GB free, 70 % usable): they stay in host memory and "
          "each batch is gathered there and copied (same results, slower); a store in f16 halves them",
          bytes / 1e9, device.str(), free / 1e9);
  }
  d.f_cam = d.resident ? table.f_cam.to(d.device) : table.f_cam;
  d.f_pts = d.resident ? table.f_pts.to(d.device) : table.f_pts;
  d.targets = LossTargets{
      make_loss_targets(table.heading, table.range, cfg.loss.t_min, cfg.loss.t_max, at::kFloat).table.to(d.device)};
  auto h = table.heading.contiguous(), r = table.range.contiguous();
  d.heading.assign(h.data_ptr<double>(), h.data_ptr<double>() + h.numel());
  d.range.assign(r.data_ptr<double>(), r.data_ptr<double>() + r.numel());
  for (const auto& row : table.rows) {
    d.is_self.push_back(row.is_self() ? 1 : 0);
    d.pair_index.push_back(row.pair_index);
  }
  size_t scenes = 0;
  for (const auto& s : d.folds.scenes) scenes += s.size();
  spdlog::info("train: {} pairs ({} scenes), f_cam {} + f_pts {} ({}), on {} in {:.1f}s", table.size(), scenes,
               table.spec.cam_dim, table.spec.pts_dim, table.spec.store_dtype, d.device.str(),
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return d;
}

bool features_fit(int64_t bytes, int64_t free) {
  return static_cast<double>(bytes) <= 0.7 * static_cast<double>(free);
}

std::pair<at::Tensor, at::Tensor> gather_features(const RunData& d, const at::Tensor& rows, c10::ScalarType dtype) {
  if (d.resident) return {d.f_cam.index_select(0, rows).to(dtype), d.f_pts.index_select(0, rows).to(dtype)};
  const auto host_rows = rows.to(at::kCPU);
  auto c = d.f_cam.index_select(0, host_rows), p = d.f_pts.index_select(0, host_rows);
  if (d.device.is_cuda()) {  // from page-locked memory, without waiting for the kernels queued before the copy
    c = c.pin_memory().to(d.device, true);
    p = p.pin_memory().to(d.device, true);
  }
  return {c.to(d.device).to(dtype), p.to(d.device).to(dtype)};
}

std::pair<std::vector<double>, std::vector<double>> predict_rows(const AirAlignHeads& model, const RunData& d,
                                                                 const std::vector<int64_t>& rows, int64_t chunk,
                                                                 double t_min, double t_max) {
  at::NoGradGuard ng;
  std::vector<double> h(rows.size()), r(rows.size());
  auto idx_all = at::tensor(rows, at::kLong).to(d.device);
  const int64_t n = static_cast<int64_t>(rows.size());
  for (int64_t b = 0; b < n; b += chunk) {
    const int64_t e = std::min(n, b + chunk);
    auto idx = idx_all.slice(0, b, e);
    auto [f_cam, f_pts] = gather_features(d, idx, at::kFloat);
    auto out = model->forward(f_cam, f_pts);
    auto hd = heading_degrees(out.heading_unit).to(at::kCPU, at::kDouble).contiguous();
    auto rd = denormalize_translation(out.trans_norm, t_min, t_max).to(at::kCPU, at::kDouble).contiguous();
    std::copy(hd.data_ptr<double>(), hd.data_ptr<double>() + (e - b), h.begin() + b);
    std::copy(rd.data_ptr<double>(), rd.data_ptr<double>() + (e - b), r.begin() + b);
  }
  for (size_t i = 0; i < rows.size(); ++i) {
    if (!std::isfinite(h[i]) || !std::isfinite(r[i]))
      fail("training diverged: the model predicts a non-finite value for pair {} (try a lower --lr)",
           d.pair_index[static_cast<size_t>(rows[i])]);
    if (d.is_self[static_cast<size_t>(rows[i])]) h[i] = r[i] = 0.0;
  }
  return {h, r};
}

eval::Metrics score_rows(const RunData& d, const std::vector<int64_t>& rows, const std::vector<double>& ph,
                         const std::vector<double>& pr, eval::Rule rule) {
  std::vector<double> th, tr;
  th.reserve(rows.size());
  tr.reserve(rows.size());
  for (int64_t i : rows) {
    th.push_back(d.heading[static_cast<size_t>(i)]);
    tr.push_back(d.range[static_cast<size_t>(i)]);
  }
  return eval::evaluate(ph, pr, th, tr, rule);
}

FoldTrainer::FoldTrainer(const TrainConfig& cfg, HeadsSpec heads, const RunData& data)
    : cfg_(cfg),
      heads_(std::move(heads)),
      loss_(LossConfig::from(cfg)),
      rule_(eval::parse_rule(cfg.selection_rule)),
      d_(data) {}

AirAlignHeads FoldTrainer::make_model(int fold, const at::Tensor& train_idx) const {
  AirAlignHeads m(heads_);
  m->reset_parameters(mix_seed(cfg_.seed, 0x696e6974ULL, static_cast<uint64_t>(fold)));  // "init"
  m->to(d_.device);
  if (heads_.standardize) standardize(m, train_idx);
  return m;
}

void FoldTrainer::standardize(AirAlignHeads& model, const at::Tensor& train_idx) const {
  // Mean / std over this round's training rows, in double, in chunks (no float copy of the whole table).
  at::NoGradGuard ng;
  const int64_t n_train = train_idx.size(0);
  auto sum_c = at::zeros({heads_.cam_dim}, at::kDouble).to(d_.device), sq_c = sum_c.clone();
  auto sum_p = at::zeros({heads_.pts_dim}, at::kDouble).to(d_.device), sq_p = sum_p.clone();
  for (int64_t b = 0; b < n_train; b += 65536) {
    auto idx = train_idx.slice(0, b, std::min(n_train, b + 65536));
    auto [c, p] = gather_features(d_, idx, at::kDouble);
    sum_c += c.sum(0);
    sq_c += (c * c).sum(0);
    sum_p += p.sum(0);
    sq_p += (p * p).sum(0);
  }
  const double n = static_cast<double>(n_train);
  auto mc = sum_c / n, mp = sum_p / n;
  auto sc = (sq_c / n - mc * mc).clamp_min(0).sqrt(), sp = (sq_p / n - mp * mp).clamp_min(0).sqrt();
  model->set_standardization(mc.to(at::kFloat), sc.to(at::kFloat), mp.to(at::kFloat), sp.to(at::kFloat));
}

double FoldTrainer::learning_rate(int64_t epoch) const {
  if (cfg_.schedule != "cosine") return cfg_.lr;
  return cfg_.lr_min + 0.5 * (cfg_.lr - cfg_.lr_min) *
                           (1.0 + std::cos(M_PI * static_cast<double>(epoch) / static_cast<double>(cfg_.epochs)));
}

at::Tensor FoldTrainer::epoch_order(int fold, int64_t epoch, int64_t n_train) const {
  at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(
      mix_seed(cfg_.seed, static_cast<uint64_t>(fold) + 1, static_cast<uint64_t>(epoch)));
  return at::randperm(n_train, gen, at::kLong).to(d_.device);
}

void FoldTrainer::log_round(int fold, const at::Tensor& train_idx, size_t val_rows) const {
  auto counts = count_left_out(d_.targets.index(train_idx));
  spdlog::info(
      "train: fold {}/{}: {} training pairs, {} held-out pairs ({} scenes); the rel-ang term leaves out {} "
      "training rows (true θ mod 360 <= {}), the rel-dist term {} (|t| <= {})",
      fold + 1, cfg_.folds, train_idx.size(0), val_rows, d_.folds.scenes[static_cast<size_t>(fold)].size(),
      counts.left_out_ang, kValidityThreshold, counts.left_out_dist, kValidityThreshold);
}

void FoldTrainer::train(int fold, const FoldCheckpoint& ckpt, FoldState& st, Progress& progress,
                        const std::function<void(int64_t epoch)>& after_epoch) const {
  const auto train_rows = d_.folds.rows_not_in(fold);
  const auto val_rows = d_.folds.rows_in(fold);
  const int64_t n_train = static_cast<int64_t>(train_rows.size());

  auto train_idx = at::tensor(train_rows, at::kLong).to(d_.device);
  AirAlignHeads model = make_model(fold, train_idx);
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(cfg_.lr)
                                                   .betas(std::make_tuple(cfg_.adam_beta1, cfg_.adam_beta2))
                                                   .eps(cfg_.adam_eps)
                                                   .weight_decay(cfg_.weight_decay));
  if (ckpt.resume(st, model, opt, d_.device))
    spdlog::info("train: fold {}/{}: resuming after epoch {} (best so far: epoch {}, score {:.6f})", fold + 1,
                 cfg_.folds, st.epochs_done, st.best_epoch, st.best_score);
  log_round(fold, train_idx, val_rows.size());

  for (int64_t epoch = st.epochs_done; epoch < cfg_.epochs; ++epoch) {
    if (d_.device.is_cpu()) adapt_threads();  // fit the threads to the cores other processes leave free
    const auto t0 = std::chrono::steady_clock::now();
    const int64_t ep1 = epoch + 1;
    const double lr = learning_rate(epoch);
    for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);

    auto perm = epoch_order(fold, epoch, n_train);
    auto sums = at::zeros({5}, at::TensorOptions().dtype(at::kDouble).device(d_.device));
    model->train();
    for (int64_t b = 0; b < n_train; b += cfg_.batch) {
      const int64_t e = std::min(n_train, b + cfg_.batch);
      auto rows = train_idx.index_select(0, perm.slice(0, b, e));  // one gather per tensor, no per-sample copies
      auto [f_cam, f_pts] = gather_features(d_, rows, at::kFloat);
      auto out = model->forward(f_cam, f_pts);
      auto L = airalign_loss(out.heading_unit, out.trans_norm, d_.targets.index(rows), loss_);
      opt.zero_grad();
      L.total.backward();
      opt.step();
      {
        at::NoGradGuard ng;
        sums += at::stack({L.total, L.head, L.rel_ang, L.trans, L.rel_dist}).detach().to(at::kDouble) *
                static_cast<double>(e - b);
      }
      progress.advance(e - b);
      if (b == 0) crash_point("batch", fold, ep1);
    }
    auto s = sums.to(at::kCPU).contiguous();
    end_epoch(
        fold, ep1, lr, s.data_ptr<double>(), n_train, val_rows, t0, model, st, [&] { ckpt.save(fold, model, opt, st); },
        progress);
    after_epoch(ep1);
  }
}

void FoldTrainer::end_epoch(int fold, int64_t ep1, double lr, const double* sums, int64_t n_train,
                            const std::vector<int64_t>& val_rows, std::chrono::steady_clock::time_point t0,
                            AirAlignHeads& model, FoldState& st, const std::function<void()>& save,
                            Progress& progress) const {
  double sv[5];
  for (int i = 0; i < 5; ++i) sv[i] = sums[i] / static_cast<double>(n_train);
  if (!std::isfinite(sv[0]))
    fail("training diverged in fold {} epoch {}: the loss is not finite (try a lower --lr)", fold, ep1);

  model->eval();
  auto [ph, pr] = predict_rows(model, d_, val_rows, cfg_.eval_batch, cfg_.loss.t_min, cfg_.loss.t_max);
  auto m = score_rows(d_, val_rows, ph, pr, rule_);
  crash_point("eval", fold, ep1);

  if (m.score < st.best_score) {  // strictly lower: ties keep the earlier epoch
    st.best_score = m.score;
    st.best_epoch = ep1;
    st.best_metrics = eval::metrics_json(m);
    st.best.clear();
    for (const auto& [n, t] : named_state(model)) st.best.emplace_back(n, t.detach().to(at::kCPU).clone());
  }
  EpochRecord rec;
  rec.fold = fold;
  rec.epoch = ep1;
  rec.lr = lr;
  rec.loss = sv[0];
  rec.head = sv[1];
  rec.rel_ang = sv[2];
  rec.trans = sv[3];
  rec.rel_dist = sv[4];
  rec.val_dist = m.dist;
  rec.val_ang = m.ang;
  rec.val_score = m.score;
  rec.val_skipped_dist = static_cast<int64_t>(m.skipped_dist);
  rec.val_skipped_ang = static_cast<int64_t>(m.skipped_ang);
  rec.val_mae_deg = m.mae_deg;
  rec.val_mae_m = m.mae_m;
  rec.best_epoch = st.best_epoch;
  rec.best_score = st.best_score;
  rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  st.history.push_back(rec);
  st.epochs_done = ep1;
  save();
  crash_point("checkpoint", fold, ep1);
  progress.set_note(fmt::format("fold {}/{} epoch {}/{} loss {:.4g} held-out {:.5f} (best {:.5f} @ {})", fold + 1,
                                cfg_.folds, ep1, cfg_.epochs, rec.loss, m.score, st.best_score, st.best_epoch));
  spdlog::debug(
      "train: fold {} epoch {}: loss {:.6g} (head {:.4g}, rel-ang {:.4g}, trans {:.4g}, rel-dist {:.4g}); "
      "held-out dist {:.6f} ang {:.6f} score {:.6f}; {:.2f}s",
      fold, ep1, rec.loss, rec.head, rec.rel_ang, rec.trans, rec.rel_dist, m.dist, m.ang, m.score, rec.seconds);
}

}  // namespace airalign::align
