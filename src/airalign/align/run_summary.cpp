#include "airalign/align/run_summary.h"

#include <spdlog/spdlog.h>

#include <cmath>

#include "airalign/align/crash_hook.h"
#include "airalign/common/circular.h"
#include "airalign/common/fs.h"
#include "airalign/eval/plot.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/eval/report.h"
#include "airalign/io/safetensors.h"

namespace airalign::align {

using nlohmann::json;

void write_log_and_plots(const RunFolder& run, const TrainConfig& cfg, const std::vector<FoldState>& states) {
  std::string csv = EpochRecord::csv_header() + "\n";
  for (const auto& st : states)
    for (const auto& r : st.history) csv += r.csv_row();
  write_file_atomic(run.file("log.csv"), csv);

  eval::LinePlot all;
  all.title = fmt::format("Held-out score per epoch ({} scene-disjoint folds, rule {})", cfg.folds, cfg.selection_rule);
  all.x_label = "epoch";
  all.y_label = "held-out score (lower is better)";
  all.log_y = true;
  for (int64_t e = 1; e <= cfg.epochs; ++e) all.x.push_back(static_cast<double>(e));
  for (size_t k = 0; k < states.size(); ++k) {
    eval::Series s{fmt::format("fold {}", k), std::vector<double>(static_cast<size_t>(cfg.epochs), NAN)};
    for (const auto& r : states[k].history) s.y[static_cast<size_t>(r.epoch - 1)] = r.val_score;
    all.series.push_back(std::move(s));
  }
  eval::write_svg(run.file("curves.svg"), eval::line_plot_svg(all));

  for (size_t k = 0; k < states.size(); ++k) {
    const auto& h = states[k].history;
    if (h.empty()) continue;
    eval::LinePlot p;
    p.title = fmt::format("Fold {}: training loss terms and held-out errors", k);
    p.x_label = "epoch";
    p.y_label = "value";
    p.log_y = true;
    std::vector<eval::Series> s = {{"loss", {}},         {"L_head", {}},        {"L_rel-ang", {}},
                                   {"L_trans", {}},      {"L_rel-dist", {}},    {"held-out dist", {}},
                                   {"held-out ang", {}}, {"held-out score", {}}};
    for (const auto& r : h) {
      p.x.push_back(static_cast<double>(r.epoch));
      double v[] = {r.loss, r.head, r.rel_ang, r.trans, r.rel_dist, r.val_dist, r.val_ang, r.val_score};
      for (size_t i = 0; i < s.size(); ++i) s[i].y.push_back(v[i]);
    }
    // a switched-off term is 0 at every epoch: no curve on a log axis
    if (!cfg.loss.rel_ang_loss) s.erase(s.begin() + 2);
    if (!cfg.loss.rel_dist_loss) s.erase(s.begin() + (cfg.loss.rel_ang_loss ? 4 : 3));
    p.series = std::move(s);
    eval::write_svg(run.fold_file(static_cast<int>(k), "curves.svg"), eval::line_plot_svg(p));
  }
}

HeldOut export_selected_model(const RunFolder& run, int fold, const FoldState& st, const TrainConfig& cfg,
                              const HeadsSpec& heads, const RunData& d, const json& store) {
  AirAlignHeads model(heads);
  load_named_state(model, st.best, run.fold_file(fold, "last.safetensors").string() + " (best model)");
  model->to(d.device);
  model->eval();
  const auto val_rows = d.folds.rows_in(fold);
  auto [ph, pr] = predict_rows(model, d, val_rows, cfg.eval_batch, cfg.loss.t_min, cfg.loss.t_max);
  auto m = score_rows(d, val_rows, ph, pr, eval::parse_rule(cfg.selection_rule));
  if (m.score != st.best_score)
    spdlog::warn(
        "train: fold {}/{}: the selected model scores {:.9g} now, {:.9g} when it was selected: the store's "
        "features changed since (a store re-extracted with the same settings but, say, another --batch rounds "
        "differently; its identity covers settings, not bytes) or the device is not deterministic",
        fold + 1, cfg.folds, m.score, st.best_score);

  const auto best_path = run.fold_file(fold, "best.safetensors");
  io::NamedTensors ts(st.best.begin(), st.best.end());
  io::write_safetensors(best_path.string(), ts,
                        {{"format", kModelFormat},
                         {"fold", std::to_string(fold)},
                         {"epoch", std::to_string(st.best_epoch)},
                         {"score", fmt::format("{:.17g}", st.best_score)},
                         // what the weights were trained as, so that an edited config.json beside them is found
                         {"heads", heads.to_json().dump()},
                         {"t_min", fmt::format("{:.17g}", cfg.loss.t_min)},
                         {"t_max", fmt::format("{:.17g}", cfg.loss.t_max)}});
  crash_point("finalize", fold, cfg.epochs);

  std::vector<eval::PredictionRow> rows;
  for (size_t i = 0; i < val_rows.size(); ++i)
    rows.push_back({d.pair_index[static_cast<size_t>(val_rows[i])], ph[i], pr[i], 0.0, 0.0});
  eval::write_predictions_csv(run.fold_file(fold, "heldout_predictions.csv"), rows);

  json fold_cfg = {{"format", kModelFormat},
                   {"format_version", kModelFormatVersion},
                   {"fold", fold},
                   {"epoch", st.best_epoch},
                   {"score", st.best_score},
                   {"dist", m.dist},
                   {"ang", m.ang},
                   {"rule", cfg.selection_rule},
                   {"metrics", st.best_metrics},
                   {"heads", heads.to_json()},
                   {"t_min", cfg.loss.t_min},
                   {"t_max", cfg.loss.t_max},
                   {"weights", "best.safetensors"},
                   {"weights_sha256", sha256_file(best_path)},
                   {"train_rows", d.folds.rows_not_in(fold).size()},
                   {"val_rows", val_rows.size()},
                   {"val_scenes", d.folds.scenes[static_cast<size_t>(fold)]},
                   {"train_config", cfg.to_json()},
                   {"store", store}};
  write_file_atomic(run.fold_file(fold, "config.json"), fold_cfg.dump(2) + "\n");
  return {std::move(ph), std::move(pr)};
}

TrainSummary write_run_summary(const RunFolder& run, const TrainConfig& cfg, const RunData& d,
                               const std::vector<FoldState>& states, const HeldOut& oof) {
  TrainSummary sum;
  const size_t n = d.heading.size();
  double mean = 0;
  for (int k = 0; k < cfg.folds; ++k) {
    const auto& st = states[static_cast<size_t>(k)];
    const size_t val_rows = d.folds.rows_in(k).size();
    FoldResult fr;
    fr.fold = k;
    fr.best_epoch = st.best_epoch;
    fr.score = st.best_score;
    fr.dist = st.best_metrics.value("dist", 0.0);
    fr.ang = st.best_metrics.value("ang", 0.0);
    fr.train_rows = static_cast<int64_t>(n - val_rows);
    fr.val_rows = static_cast<int64_t>(val_rows);
    fr.scenes = static_cast<int64_t>(d.folds.scenes[static_cast<size_t>(k)].size());
    fr.metrics = st.best_metrics;
    mean += fr.score / static_cast<double>(cfg.folds);
    sum.folds.push_back(fr);
  }
  auto pooled = eval::evaluate(oof.heading, oof.range, d.heading, d.range, eval::parse_rule(cfg.selection_rule));
  // RMS held-out errors of the non-self pairs: the per-run error scales `predict --snap` weighs its cost with.
  double se_h = 0, se_r = 0;
  size_t n_res = 0;
  for (size_t i = 0; i < n; ++i) {
    if (d.is_self[i]) continue;
    const double dh =
        angles::circular_distance(angles::floor_mod360(oof.heading[i]), angles::floor_mod360(d.heading[i]));
    se_h += dh * dh;
    se_r += (oof.range[i] - d.range[i]) * (oof.range[i] - d.range[i]);
    ++n_res;
  }
  const double rms_h = n_res ? std::sqrt(se_h / static_cast<double>(n_res)) : 0.0;
  const double rms_r = n_res ? std::sqrt(se_r / static_cast<double>(n_res)) : 0.0;
  sum.cv_score = pooled.score;
  sum.cv_dist = pooled.dist;
  sum.cv_ang = pooled.ang;
  sum.mean_fold_score = mean;

  std::vector<eval::PredictionRow> rows;
  for (size_t i = 0; i < n; ++i) rows.push_back({d.pair_index[i], oof.heading[i], oof.range[i], 0.0, 0.0});
  eval::write_predictions_csv(run.file("heldout_predictions.csv"), rows);

  json folds = json::array();
  for (const auto& f : sum.folds)
    folds.push_back({{"fold", f.fold},
                     {"dir", fold_dir_name(f.fold)},
                     {"best_epoch", f.best_epoch},
                     {"score", f.score},
                     {"dist", f.dist},
                     {"ang", f.ang},
                     {"train_rows", f.train_rows},
                     {"val_rows", f.val_rows},
                     {"val_scenes", f.scenes},
                     {"metrics", f.metrics}});
  sum.json = {{"format", "airalign-train-summary"},
              {"format_version", 1},
              {"folds", folds},
              {"k", cfg.folds},
              {"epochs", cfg.epochs},
              {"rule", cfg.selection_rule},
              {"cv",
               {{"score", sum.cv_score},
                {"dist", sum.cv_dist},
                {"ang", sum.cv_ang},
                {"what", "one eval::evaluate over the out-of-fold predictions of all rows"},
                {"metrics", eval::metrics_json(pooled)}}},
              {"mean_fold_score", sum.mean_fold_score},
              {"heldout_rms",
               {{"heading_deg", rms_h},
                {"range_m", rms_r},
                {"rows", n_res},
                {"what", "RMS out-of-fold errors of the non-self pairs (circular degrees, metres)"}}},
              {"identity", run.identity()}};
  write_file_atomic(run.file(kSummaryFile), sum.json.dump(2) + "\n");
  spdlog::info(
      "train: cross-validated score {:.6f} (dist {:.6f}, ang {:.6f}; mean of fold scores {:.6f}); models in {}",
      sum.cv_score, sum.cv_dist, sum.cv_ang, sum.mean_fold_score, run.dir());
  return sum;
}

}  // namespace airalign::align
