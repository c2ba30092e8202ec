// Training throughput of AirAlign's heads at the paper's sizes (batch 2048, f_cam 1024, f_pts 2048, h = 1024):
// one epoch over synthetic pairs stored in f16 exactly as `airalign train` runs it (per-epoch permutation, one
// index_select per batch, cast to float32, both heads, the full loss, AdamW), plus forward-only scoring of the
// held-out fold. Reports samples/s, achieved GFLOP/s against a float32 GEMM of the heads' shapes measured in the
// same run, and the projected time of the paper's schedule (5 folds × 550 epochs on PairUAV's 2,044,116 pairs:
// each round trains on 4/5 and scores 1/5 after every epoch). In the same run, the fold-batched step (the K folds'
// heads stacked, `fold_batched = true`, align/fold_batch_training.h) on the same pairs: its samples/s, the ratio to
// the sequential folds' and its projected schedule. Not a test: no assertions on timings.
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <torch/optim/adamw.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "airalign/align/fold_batch_training.h"
#include "airalign/align/heads.h"
#include "airalign/align/losses.h"
#include "airalign/common/fs.h"
#include "airalign/common/progress.h"
#include "airalign/common/runtime.h"

using namespace airalign;
using namespace airalign::align;

namespace {

double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Median seconds of `reps` calls of f (after one warm-up call).
template <typename F>
double median_time(int reps, F&& f) {
  f();
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    double t0 = now();
    f();
    t.push_back(now() - t0);
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

// What the benchmark runs on: the sizes, the schedule it projects, the device.
struct Setup {
  int64_t rows = 100000, batch = 0, cam = 1024, pts = 2048, hidden = 0, eval_batch = 0;
  int64_t full_pairs = 2044116, folds = 0, epochs = 0;
  c10::Device device = c10::kCPU;
  TrainConfig cfg;  // `airalign train`'s defaults (the paper's)
};

// float32 GEMM rate of an [m x k] · [k x n] product on the device, GFLOP/s.
double gemm_rate(c10::Device device, int64_t m, int64_t k, int64_t n) {
  auto opts = at::TensorOptions().dtype(at::kFloat).device(device);
  auto a = at::randn({m, k}, opts), b = at::randn({k, n}, opts);
  auto c = at::empty({m, n}, opts);
  double t = median_time(7, [&] {
    at::mm_out(c, a, b);
    if (device.is_cuda()) c.sum().item<float>();
  });
  return 2.0 * m * k * n / t / 1e9;
}

// A synthetic store on the device, in f16 like a real one, with its loss targets and an epoch's permutation.
struct SyntheticStore {
  at::Tensor f_cam, f_pts, perm;
  LossTargets targets;
};

SyntheticStore make_store(const Setup& su) {
  const int64_t rows = su.rows, cam = su.cam, pts = su.pts;
  const auto device = su.device;
  const auto& cfg = su.cfg;
  at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(1);
  auto f_cam = at::randn({rows, cam}, gen, at::kFloat).to(at::kHalf).to(device);
  auto f_pts = at::randn({rows, pts}, gen, at::kFloat).to(at::kHalf).to(device);
  auto heading = (at::rand({rows}, gen, at::kDouble) * 360.0 - 180.0);
  auto range = (at::rand({rows}, gen, at::kDouble) * 264.0 - 132.0);
  auto targets = LossTargets{make_loss_targets(heading, range, cfg.loss.t_min, cfg.loss.t_max).table.to(device)};
  auto perm = at::randperm(rows, gen, at::kLong).to(device);
  return {f_cam, f_pts, perm, targets};
}

HeadsSpec heads_spec(const Setup& su) {
  HeadsSpec spec;
  spec.cam_dim = su.cam;
  spec.pts_dim = su.pts;
  spec.hidden = su.hidden;
  return spec;
}

void sync(const Setup& su, const SyntheticStore& st) {
  if (su.device.is_cuda()) st.f_cam.sum().item<float>();
}

// One epoch as `airalign train` runs it (the folds one after another): samples/s.
double time_sequential_epoch(const Setup& su, const SyntheticStore& st) {
  const auto& cfg = su.cfg;
  const int64_t rows = su.rows, batch = su.batch;
  const auto& f_cam = st.f_cam;
  const auto& f_pts = st.f_pts;
  const auto& targets = st.targets;
  const auto& perm = st.perm;
  AirAlignHeads model(heads_spec(su));
  model->reset_parameters(1);
  model->to(su.device);
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(cfg.lr).weight_decay(cfg.weight_decay));
  auto loss_cfg = LossConfig::from(cfg);
  auto step = [&](const at::Tensor& idx) {
    auto out = model->forward(f_cam.index_select(0, idx).to(at::kFloat), f_pts.index_select(0, idx).to(at::kFloat));
    auto L = airalign_loss(out.heading_unit, out.trans_norm, targets.index(idx), loss_cfg);
    opt.zero_grad();
    L.total.backward();
    opt.step();
  };
  for (int w = 0; w < 2; ++w) step(perm.slice(0, w * batch, (w + 1) * batch));  // warm-up (allocations)
  sync(su, st);
  double t0 = now();
  {
    Progress p("bench epoch", rows, "pairs");
    for (int64_t b = 0; b < rows; b += batch) {
      step(perm.slice(0, b, std::min(rows, b + batch)));
      p.advance(std::min(rows, b + batch) - b);
    }
    sync(su, st);
    p.finish();
  }
  return static_cast<double>(rows) / (now() - t0);
}

// Held-out scoring: forward only, no grad; samples/s.
double time_scoring(const Setup& su, const SyntheticStore& st) {
  const int64_t rows = su.rows, eval_batch = su.eval_batch;
  const auto& f_cam = st.f_cam;
  const auto& f_pts = st.f_pts;
  const auto& perm = st.perm;
  AirAlignHeads model(heads_spec(su));
  model->reset_parameters(1);
  model->to(su.device);
  double t_eval, t0;
  {
    at::NoGradGuard ng;
    model->eval();
    t0 = now();
    for (int64_t b = 0; b < rows; b += eval_batch) {
      auto idx = perm.slice(0, b, std::min(rows, b + eval_batch));
      auto out = model->forward(f_cam.index_select(0, idx).to(at::kFloat), f_pts.index_select(0, idx).to(at::kFloat));
      auto h = heading_degrees(out.heading_unit).to(at::kCPU, at::kDouble);
      (void)h;
    }
    sync(su, st);
    t_eval = now() - t0;
  }
  return static_cast<double>(rows) / t_eval;
}

// The K folds' heads stacked, one step = one batch of every fold (fold_batched = true), on the same pairs dealt K
// batches per step; K fresh models (as K rounds start). Returns samples/s and sets `steps`.
double time_fold_batched(const Setup& su, const SyntheticStore& st, int64_t& batched_steps) {
  const auto& cfg = su.cfg;
  const int64_t rows = su.rows, batch = su.batch, cam = su.cam, pts = su.pts, folds = su.folds;
  const auto& f_cam = st.f_cam;
  const auto& f_pts = st.f_pts;
  const auto& targets = st.targets;
  const auto& perm = st.perm;
  const HeadsSpec spec = heads_spec(su);
  auto opts = at::TensorOptions().dtype(at::kFloat).device(su.device);
  auto loss_cfg = LossConfig::from(cfg);
  double t0 = 0;
  double batched_rate = 0;
  {
    std::vector<AirAlignHeads> models;
    for (int64_t k = 0; k < folds; ++k) {
      AirAlignHeads m(spec);
      m->reset_parameters(static_cast<uint64_t>(k) + 1);
      m->to(su.device);
      models.push_back(m);
    }
    StackedHeads stacked(spec, cfg, models, std::vector<AdamStates>(static_cast<size_t>(folds)));
    const std::vector<char> active(static_cast<size_t>(folds), 1);
    const std::vector<double> lr(static_cast<size_t>(folds), cfg.lr);
    auto real = at::ones({folds, batch}, opts);
    const int64_t per_step = folds * batch;
    auto batched_step = [&](int64_t s) {
      // rows s·K·B ... of the permutation, wrapping around: K batches of B rows
      auto idx = perm.index_select(0, (at::arange(per_step, perm.options()) + s * per_step) % rows);
      LossTargets tg{targets.table.index_select(0, idx).view({folds, batch, -1})};
      stacked.step(f_cam.index_select(0, idx).to(at::kFloat).view({folds, batch, cam}),
                   f_pts.index_select(0, idx).to(at::kFloat).view({folds, batch, pts}), tg, real, active, lr, loss_cfg);
    };
    for (int w = 0; w < 2; ++w) batched_step(w);  // warm-up (allocations)
    sync(su, st);
    batched_steps = (rows + per_step - 1) / per_step;
    t0 = now();
    {
      Progress p("bench fold-batched", batched_steps * per_step, "pairs");
      for (int64_t s = 0; s < batched_steps; ++s) {
        batched_step(s);
        p.advance(per_step);
      }
      sync(su, st);
      p.finish();
    }
    batched_rate = static_cast<double>(batched_steps * per_step) / (now() - t0);
  }
  return batched_rate;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_train: AirAlign head training throughput"};
  const TrainConfig defaults;  // the schedule and sizes of `airalign train`'s defaults (the paper's)
  int64_t rows = 100000, batch = defaults.batch, cam = 1024, pts = 2048, hidden = defaults.heads.hidden,
          eval_batch = defaults.eval_batch;
  int64_t full_pairs = 2044116, folds = defaults.folds, epochs = defaults.epochs;
  std::string device_name = defaults.device;
  app.add_option("--rows", rows, "synthetic training pairs in the timed epoch")->capture_default_str();
  app.add_option("--batch", batch)->capture_default_str();
  app.add_option("--cam", cam, "f_cam width")->capture_default_str();
  app.add_option("--pts", pts, "f_pts width")->capture_default_str();
  app.add_option("--hidden", hidden)->capture_default_str();
  app.add_option("--eval-batch", eval_batch)->capture_default_str();
  app.add_option("--device", device_name)->capture_default_str();
  app.add_option("--full-pairs", full_pairs, "pairs of the projected schedule")->capture_default_str();
  app.add_option("--folds", folds)->capture_default_str();
  app.add_option("--epochs", epochs)->capture_default_str();
  std::string json_out;
  app.add_option("--json", json_out, "also write the results as JSON here");
  CLI11_PARSE(app, argc, argv);
  Setup su;
  su.rows = rows, su.batch = batch, su.cam = cam, su.pts = pts, su.hidden = hidden, su.eval_batch = eval_batch;
  su.full_pairs = full_pairs, su.folds = folds, su.epochs = epochs;

  const int threads = configure_threads();
  const auto device = parse_device(device_name);
  su.device = device;
  const char* ct = std::getenv("OPENBLAS_CORETYPE");
  const char* l2 = std::getenv("OPENBLAS_L2_SIZE");
  std::printf("bench_train: device %s, %d threads, OPENBLAS_CORETYPE=%s OPENBLAS_L2_SIZE=%s\n", device.str().c_str(),
              threads, ct ? ct : "(unset)", l2 ? l2 : "(unset)");
  {
    std::ifstream la("/proc/loadavg");  // other jobs on a shared machine slow every figure below
    std::string l1, l5;
    la >> l1 >> l5;
    std::printf("load average at start: %s (1 min), %s (5 min)\n", l1.c_str(), l5.c_str());
  }
  std::printf("sizes: batch %lld, f_cam %lld, f_pts %lld, hidden %lld, %lld synthetic pairs (f16 store)\n",
              (long long)batch, (long long)cam, (long long)pts, (long long)hidden, (long long)rows);

  // ---- float32 GEMM reference: the heads' two shape classes ----
  const double g_first = gemm_rate(device, batch, cam + pts, hidden);
  const double g_hidden = gemm_rate(device, batch, hidden, hidden);
  std::printf("f32 GEMM %lldx%lld @ %lldx%lld: %.1f GFLOP/s;  %lldx%lld @ %lldx%lld: %.1f GFLOP/s\n", (long long)batch,
              (long long)(cam + pts), (long long)(cam + pts), (long long)hidden, g_first, (long long)batch,
              (long long)hidden, (long long)hidden, (long long)hidden, g_hidden);

  const SyntheticStore st = make_store(su);
  const double train_rate = time_sequential_epoch(su, st);
  const double t_train = static_cast<double>(rows) / train_rate;
  const double eval_rate = time_scoring(su, st);
  const HeadsSpec spec = heads_spec(su);
  const double in_h = static_cast<double>(spec.heading_in()), in_t = static_cast<double>(spec.translation_in());
  const double H = static_cast<double>(hidden);
  const double first = 2 * in_h * H + 2 * in_t * H;
  const double rest = (2 * H * H + 2 * H * 2) + (2 * H * H + 2 * H * 1);  // layers 2 and 4 of both heads
  const double fwd = first + rest;
  const double train_flops = fwd + fwd + rest;
  const double achieved = train_flops * train_rate / 1e9;
  // the GEMM again after the epoch: on a shared machine the load changes; the ratio uses the better of the two
  const double g_first_after = gemm_rate(device, batch, cam + pts, hidden);
  std::printf("f32 GEMM %lldx%lld @ %lldx%lld after the epoch: %.1f GFLOP/s\n", (long long)batch,
              (long long)(cam + pts), (long long)(cam + pts), (long long)hidden, g_first_after);
  const double gemm = std::max({g_first, g_hidden, g_first_after});
  std::printf(
      "train: %.0f samples/s (%.2f s for the epoch of %lld pairs, %lld batches), %.1f GFLOP/s = %.2f of the "
      "f32 GEMM rate (%.1f GFLOP/s; %.4f GFLOP per sample fwd+bwd)\n",
      train_rate, t_train, (long long)rows, (long long)((rows + batch - 1) / batch), achieved, achieved / gemm, gemm,
      train_flops / 1e9);
  std::printf("held-out scoring: %.0f samples/s (forward only, batch %lld), %.1f GFLOP/s\n", eval_rate,
              (long long)eval_batch, fwd * eval_rate / 1e9);

  int64_t batched_steps = 0;
  const double batched_rate = time_fold_batched(su, st, batched_steps);
  std::printf(
      "fold-batched train (%lld folds stacked, %lld steps of %lld x %lld rows): %.0f samples/s, %.2fx the sequential "
      "folds' %.0f samples/s (%.1f GFLOP/s)\n",
      (long long)folds, (long long)batched_steps, (long long)folds, (long long)batch, batched_rate,
      batched_rate / train_rate, train_rate, train_flops * batched_rate / 1e9);

  // projection: each of K rounds trains on (K-1)/K of the pairs and scores 1/K after every epoch; fold-batched, the
  // K rounds' training runs at the batched rate and the scoring stays per fold
  const double n = static_cast<double>(full_pairs);
  const double per_epoch = n * (folds - 1) / folds / train_rate + n / folds / eval_rate;
  const double total = per_epoch * static_cast<double>(epochs) * static_cast<double>(folds);
  const double per_epoch_batched = n * (folds - 1) / batched_rate + n / eval_rate;  // all K rounds' epochs
  const double total_batched = per_epoch_batched * static_cast<double>(epochs);
  std::printf(
      "projected: one epoch of one round on %lld pairs: %s; the paper's schedule (%lld folds x %lld epochs): "
      "%s (%.1f days) on this machine\n",
      (long long)full_pairs, format_duration(per_epoch).c_str(), (long long)folds, (long long)epochs,
      format_duration(total).c_str(), total / 86400.0);
  std::printf("projected fold-batched: one epoch of all %lld rounds: %s; the paper's schedule: %s (%.1f days)\n",
              (long long)folds, format_duration(per_epoch_batched).c_str(), format_duration(total_batched).c_str(),
              total_batched / 86400.0);
  std::printf("features on the device: %.1f GB for the full store in f16\n", n * (cam + pts) * 2 / 1e9);
  std::printf("peak RSS %.2f GB\n", peak_rss_bytes() / 1e9);
  if (!json_out.empty()) {
    nlohmann::json j{{"device", device.str()},
                     {"batch", batch},
                     {"f_cam", cam},
                     {"f_pts", pts},
                     {"hidden", hidden},
                     {"rows", rows},
                     {"train_samples_per_s", train_rate},
                     {"eval_samples_per_s", eval_rate},
                     {"train_gflops", achieved},
                     {"fraction_of_f32_gemm", achieved / gemm},
                     {"f32_gemm_gflops", gemm},
                     {"projected_schedule_days", total / 86400.0},
                     {"fold_batched_train_samples_per_s", batched_rate},
                     {"fold_batched_speedup", batched_rate / train_rate},
                     {"fold_batched_steps", batched_steps},
                     {"projected_schedule_days_fold_batched", total_batched / 86400.0},
                     {"schedule", {{"pairs", full_pairs}, {"folds", folds}, {"epochs", epochs}}}};
    write_file_atomic(json_out, j.dump(1) + "\n");
  }
  return 0;
}
