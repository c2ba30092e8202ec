#include "airalign/eval/score_files.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "airalign/common/error.h"
#include "airalign/eval/pair_table.h"
#include "airalign/io/json.h"

namespace airalign::eval {

namespace {
// A rule read from a file, checked where it is read: an unknown one names that file.
std::string checked_rule(const io::json& j, const std::string& file) {
  const std::string r = io::require_string(j, "rule", file);
  try {
    parse_rule(r);
  } catch (const Error& e) {
    fail("{}: field \"rule\": {}", file, e.what());
  }
  return r;
}
}  // namespace

std::string run_rule_of(const std::string& pred) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path dir = fs::path(pred).parent_path();
  const fs::path summary = dir / "summary.json", predict = dir / "predict.json";
  auto from_summary = [&](const fs::path& file) {
    auto s = io::read_json_file(file.string());
    if (!s.is_object() || s.value("format", "") != "airalign-train-summary" || !s.contains("rule"))
      return std::string();
    return checked_rule(s, file.string());
  };
  if (fs::is_regular_file(summary, ec)) return from_summary(summary);  // RUN/heldout_predictions.csv
  if (!fs::is_regular_file(predict, ec)) return "";
  // A predict folder: its predict.json records the rule the run selected by; one written before it did names the
  // run, whose summary is read if it is still where it was.
  const auto p = io::read_json_file(predict.string());
  if (!p.is_object())
    fail("{}: expected a JSON object (airalign predict's record), got {}", predict.string(), p.type_name());
  if (p.contains("rule")) return checked_rule(p, predict.string());
  if (!p.contains("model") || !p["model"].is_string()) return "";
  const fs::path run_summary = fs::path(p["model"].get<std::string>()) / "summary.json";
  if (fs::is_regular_file(run_summary, ec)) return from_summary(run_summary);
  fail(
      "{}: names the training run {}, which holds no summary.json (moved or removed): its selection rule is not "
      "known; give --rule",
      predict.string(), p["model"].get<std::string>());
}

ScoredFiles score_files(const std::filesystem::path& pred_file, const std::filesystem::path& truth_file,
                        std::optional<Rule> rule) {
  const std::string pred_path = pred_file.string(), truth_path = truth_file.string();
  // Scored by default with the rule its training run selected epochs by, so that the numbers are the run's own
  // (docs/method.md §6); an explicit rule wins, with a note when it differs.
  std::string rule_s = rule ? rule_name(*rule) : "default";
  std::string run_rule;
  try {
    run_rule = run_rule_of(pred_path);
  } catch (const Error& e) {
    if (!rule) throw;  // the rule the numbers depend on is unknown: never a silent default
    spdlog::warn("eval: {} (scoring with --rule {} as given)", e.what(), rule_s);
  }
  if (!run_rule.empty() && run_rule != rule_s) {
    if (rule) {
      spdlog::warn("eval: {} comes from a run that selected its epochs with rule {}; scoring with --rule {}", pred_path,
                   run_rule, rule_s);
    } else {
      rule_s = run_rule;
      spdlog::info(
          "eval: {} comes from a run that selected its epochs with rule {}: scoring with it (--rule to "
          "choose another)",
          pred_path, run_rule);
    }
  }
  const Rule r = parse_rule(rule_s);
  // Both inputs are read and checked in full before anything is computed.
  PairTable pred = load_pair_table(pred_path);
  spdlog::info("{}: {} rows ({})", pred.path, pred.size(), table_kind_name(pred.kind));
  PairTable truth = load_pair_table(truth_path);
  spdlog::info("{}: {} rows ({})", truth.path, truth.size(), table_kind_name(truth.kind));
  MatchedPairs m = match_pairs(pred, truth);
  if (m.size() == 0) fail("{} and {}: no rows to score", pred.path, truth.path);
  ScoredFiles out;
  out.metrics = evaluate(m.pred_heading, m.pred_range, m.true_heading, m.true_range, r);
  if (!std::isfinite(out.metrics.score)) {
    double largest = 0;
    for (double v : m.pred_range) largest = std::max(largest, std::abs(v));
    fail(
        "{}: the score is not finite (dist {}, ang {}): a prediction's relative error is beyond the range of a double "
        "(largest |range| {:g} m)",
        pred.path, out.metrics.dist, out.metrics.ang, largest);
  }
  out.pred = pred.path;
  out.truth = truth.path;
  out.rule = r;
  return out;
}

}  // namespace airalign::eval
