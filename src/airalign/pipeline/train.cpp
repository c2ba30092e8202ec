// The controller of `airalign train`: checks the inputs, opens the run folder (align/run_folder.h), loads the data
// once, reads what the checkpoints say is done (align/checkpoint.h), drives the rounds (align/fold_training.h) and
// has the results written (align/run_summary.h). It holds no algorithm of its own. With fold_batched the rounds run
// together (align/fold_batch_training.h), else one after another (align/fold_training.h).
#include "airalign/pipeline/train.h"

#include <ATen/Parallel.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <optional>

#include "airalign/align/checkpoint.h"
#include "airalign/align/crash_hook.h"
#include "airalign/align/fold_batch_training.h"
#include "airalign/align/fold_training.h"
#include "airalign/align/folds.h"
#include "airalign/align/heads.h"
#include "airalign/align/run_folder.h"
#include "airalign/align/run_summary.h"
#include "airalign/common/error.h"
#include "airalign/common/progress.h"
#include "airalign/common/runtime.h"

namespace airalign::pipeline {

using namespace align;  // the heads, folds, ensemble and run folder this controller drives

namespace {

class Trainer {
 public:
  Trainer(const features::FeatureTable& table, std::string store_dir, std::string run_dir, TrainConfig config,
          Progress* outer)
      : outer_(outer),
        table_(table),
        store_dir_(std::move(store_dir)),
        run_dir_(std::move(run_dir)),
        cfg_(std::move(config)),
        heads_(HeadsSpec::from(cfg_, table_.spec.cam_dim, table_.spec.pts_dim)) {}

  TrainSummary run();

 private:
  // Fails before RUN is created or touched: labels present, enough scenes for the folds, the device exists.
  void check_inputs();
  FoldCheckpoint checkpoint(const RunFolder& run, int fold) const {
    return FoldCheckpoint(run.fold_file(fold, "last.safetensors"), run.identity(), heads_, cfg_.epochs);
  }

  Progress* outer_;
  const features::FeatureTable& table_;
  std::string store_dir_, run_dir_;
  TrainConfig cfg_;
  HeadsSpec heads_;
  SceneFolds folds_;
  c10::Device device_{c10::kCPU};
};

void Trainer::check_inputs() {
  if (!table_.has_labels())
    fail("{}: the store has no labels (split \"{}\"): training needs a labelled store", store_dir_, table_.spec.split);
  if (table_.size() == 0) fail("{}: the store holds no pairs", store_dir_);
  std::vector<std::string> scenes;
  for (const auto& r : table_.rows) scenes.push_back(r.scene);
  folds_ = make_scene_folds(scenes, cfg_.folds, cfg_.seed);  // fails clearly on too few scenes
  device_ = parse_device(cfg_.device);
  check_dtype_supported(at::kFloat, device_);
  // The translation head's sigmoid spans [t_min, t_max]: a label outside it can never be predicted. Said once, with
  // how many and how far, so that a t range set for another dataset is noticed before 550 epochs.
  const auto r = table_.range.to(at::kDouble);
  const auto outside = r.lt(cfg_.loss.t_min).logical_or(r.gt(cfg_.loss.t_max));
  if (const int64_t n = outside.sum().item<int64_t>(); n > 0)
    spdlog::warn(
        "train: {} of {} training ranges lie outside [t_min, t_max] = [{}, {}] m (they span {:.6g} to {:.6g} m): the "
        "translation head cannot reach them",
        n, r.numel(), cfg_.loss.t_min, cfg_.loss.t_max, r.min().item<double>(), r.max().item<double>());
}

TrainSummary Trainer::run() {
  check_inputs();
  // On the CPU the thread count changes the numbers (the order of the reductions): it is fitted to the free cores
  // once, kept for the whole run and recorded in run.json, and a resume runs on the recorded count.
  int threads = 0;
  if (device_.is_cpu()) {
    adapt_threads();
    fix_threads();
    threads = at::get_num_threads();
  }
  const RunFolder run(run_dir_, cfg_, table_.spec, store_dir_, folds_, threads, table_.content_sha256);
  if (device_.is_cpu() && run.recorded_cpu_threads() > 0 && run.recorded_cpu_threads() != threads) {
    spdlog::warn("train: {} was started on {} CPU threads: resuming on {} too, not {} (the numbers depend on it)",
                 run_dir_, run.recorded_cpu_threads(), run.recorded_cpu_threads(), threads);
    at::set_num_threads(run.recorded_cpu_threads());
  }
  const RunData d = load_run_data(table_, cfg_, std::move(folds_), device_);
  std::vector<FoldState> states(static_cast<size_t>(cfg_.folds));
  // What is already done (resume): read every fold's checkpoint header first, for the progress total.
  int64_t total = 0, done = 0;
  for (int k = 0; k < cfg_.folds; ++k) {
    const int64_t n_train = static_cast<int64_t>(d.folds.rows_not_in(k).size());
    total += cfg_.epochs * n_train;
    if (checkpoint(run, k).read(states[static_cast<size_t>(k)]))
      done += states[static_cast<size_t>(k)].epochs_done * n_train;
  }
  write_log_and_plots(run, cfg_, states);
  {
    const FoldTrainer trainer(cfg_, heads_, d);
    // log.csv and the plots are derived from the checkpoints (rebuilt on resume): refresh them at most every 10 s
    // during a round and always at its end, so tiny epochs are not dominated by file syncs.
    auto last_report = std::chrono::steady_clock::now();
    auto after_epoch = [&](int64_t epoch) {
      const auto now = std::chrono::steady_clock::now();
      if (epoch == cfg_.epochs || now - last_report >= std::chrono::seconds(10)) {
        write_log_and_plots(run, cfg_, states);
        last_report = now;
      }
    };
    std::optional<Progress> own;
    if (!outer_) own.emplace("train", total, "pairs", done);
    if (outer_) outer_->skip(done);
    Progress& progress = outer_ ? *outer_ : *own;
    auto report_done = [&](int k) {
      const auto& st = states[static_cast<size_t>(k)];
      spdlog::info("train: fold {}/{} done: best epoch {} of {}, held-out score {:.6f}", k + 1, cfg_.folds,
                   st.best_epoch, cfg_.epochs, st.best_score);
    };
    std::vector<FoldCheckpoint> ckpts;
    for (int k = 0; k < cfg_.folds; ++k) {
      ckpts.push_back(checkpoint(run, k));
      const auto& st = states[static_cast<size_t>(k)];
      if (st.epochs_done >= cfg_.epochs)
        spdlog::info("train: fold {}/{} already finished (best epoch {}, score {:.6f})", k + 1, cfg_.folds,
                     st.best_epoch, st.best_score);
    }
    if (cfg_.fold_batched) {
      // All unfinished rounds at once (align/fold_batch_training.h).
      FoldBatchTrainer(trainer).train(ckpts, states, progress, [&](int k, int64_t epoch) {
        after_epoch(epoch);
        if (epoch == cfg_.epochs) report_done(k);
      });
    } else {
      for (int k = 0; k < cfg_.folds; ++k) {
        if (states[static_cast<size_t>(k)].epochs_done >= cfg_.epochs) continue;
        trainer.train(k, ckpts[static_cast<size_t>(k)], states[static_cast<size_t>(k)], progress, after_epoch);
        report_done(k);
      }
    }
    if (own) own->finish();
  }

  // Selected models, out-of-fold predictions, summary.
  const auto store = store_json(table_.spec, store_dir_);
  HeldOut oof{std::vector<double>(d.heading.size()), std::vector<double>(d.heading.size())};
  for (int k = 0; k < cfg_.folds; ++k) {
    auto fold = export_selected_model(run, k, states[static_cast<size_t>(k)], cfg_, heads_, d, store);
    const auto rows = d.folds.rows_in(k);
    for (size_t i = 0; i < rows.size(); ++i) {
      oof.heading[static_cast<size_t>(rows[i])] = fold.heading[i];
      oof.range[static_cast<size_t>(rows[i])] = fold.range[i];
    }
  }
  return write_run_summary(run, cfg_, d, states, oof);
}

}  // namespace

TrainSummary train(const features::FeatureTable& table, const std::string& store_dir, const std::string& run_dir,
                   const TrainConfig& config, Progress* progress) {
  warn_if_crash_hook_armed();
  config.validate("training config");
  Trainer t(table, store_dir, run_dir, config, progress);
  return t.run();
}

TrainConfig resolve_train_config(const std::string& config_path, const std::vector<std::string>& sets) {
  TrainConfig cfg;
  if (!config_path.empty()) cfg = align::read_train_config(config_path);
  for (const auto& s : sets) cfg.set(s);
  return cfg;
}

TrainSummary train_from_store(const std::string& store_dir, const std::string& run_dir, const TrainConfig& config) {
  warn_if_crash_hook_armed();
  config.validate("training config");  // before the store is read
  auto table = features::load_store(store_dir);
  Trainer t(table, store_dir, run_dir, config, nullptr);
  return t.run();
}

}  // namespace airalign::pipeline
