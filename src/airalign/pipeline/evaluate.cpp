#include "airalign/pipeline/evaluate.h"

#include <spdlog/spdlog.h>

#include <utility>

#include "airalign/common/error.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/eval/report.h"
#include "airalign/eval/result_txt.h"

namespace airalign::pipeline {

namespace {

// A mean over no rows is defined as 0 (airalign/metric.h): the table says "over 0 rows", and this says it louder,
// since a 0 reads as a perfect score. Under the default rule, every truth at its zero guard; under lamp, every one
// there with an inexact prediction; clamp1 counts every row.
void warn_empty_means(const eval::Metrics& m, const std::string& truth) {
  for (const auto& [name, counted] : {std::pair{"dist", m.counted_dist}, std::pair{"ang", m.counted_ang}})
    if (counted == 0)
      spdlog::warn("eval: no row of {} counts in the {} mean under rule {} ({}): its 0 is not a score", truth, name,
                   eval::rule_name(m.rule), eval::rule_guard_description(m.rule));
}

}  // namespace

nlohmann::json EvalReport::json() const {
  nlohmann::json j = eval::metrics_json(scored.metrics);
  j["pred"] = scored.pred;
  j["truth"] = scored.truth;
  return j;
}

std::string EvalReport::text() const {
  return "pred   " + scored.pred + "\ntruth  " + scored.truth + "\n" + eval::metrics_table(scored.metrics);
}

EvalReport evaluate_files(const std::filesystem::path& pred, const std::filesystem::path& truth,
                          std::optional<eval::Rule> rule) {
  EvalReport r{eval::score_files(pred, truth, rule)};
  warn_empty_means(r.scored.metrics, r.scored.truth);
  return r;
}

nlohmann::json evaluate_columns(const std::vector<double>& pred_heading, const std::vector<double>& pred_range,
                                const std::vector<double>& true_heading, const std::vector<double>& true_range,
                                eval::Rule rule) {
  const auto m = eval::evaluate(pred_heading, pred_range, true_heading, true_range, rule);
  if (m.rows == 0) fail("metric: no rows to score");
  warn_empty_means(m, "the truths");
  return eval::metrics_json(m);
}

ResultColumns read_result_columns(const std::filesystem::path& path) {
  auto r = eval::read_result_txt(path);
  return {std::move(r.heading), std::move(r.range)};
}

PredictionColumns read_prediction_columns(const std::filesystem::path& path) {
  const auto p = eval::read_predictions_csv(path);
  PredictionColumns c;
  for (const auto& row : p.rows) {
    c.pair_index.push_back(row.pair_index);
    c.heading.push_back(row.heading);
    c.range.push_back(row.range);
    c.heading_spread_deg.push_back(row.heading_spread_deg);
    c.range_std.push_back(row.range_std);
  }
  return c;
}

}  // namespace airalign::pipeline
