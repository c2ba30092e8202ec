#include "airalign/eval/score_files.h"

#include <spdlog/spdlog.h>

#include <filesystem>

#include "airalign/common/error.h"
#include "airalign/eval/pair_table.h"
#include "airalign/io/json.h"

namespace airalign::eval {

std::string run_rule_of(const std::string& pred) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::path dir = fs::path(pred).parent_path();
  auto summary = dir / "summary.json";
  if (!fs::is_regular_file(summary, ec) && fs::is_regular_file(dir / "predict.json", ec)) {
    auto p = io::read_json_file((dir / "predict.json").string());
    if (p.contains("model") && p["model"].is_string())
      summary = fs::path(p["model"].get<std::string>()) / "summary.json";
  }
  if (!fs::is_regular_file(summary, ec)) return "";
  auto s = io::read_json_file(summary.string());
  if (s.value("format", "") != "airalign-train-summary" || !s.contains("rule") || !s["rule"].is_string()) return "";
  return s["rule"].get<std::string>();
}

ScoredFiles score_files(const std::filesystem::path& pred_file, const std::filesystem::path& truth_file,
                        std::optional<Rule> rule) {
  const std::string pred_path = pred_file.string(), truth_path = truth_file.string();
  // Scored by default with the rule its training run selected epochs by, so that the numbers are the run's own
  // (docs/method.md §6); an explicit rule wins, with a note when it differs.
  std::string rule_s = rule ? rule_name(*rule) : "default";
  const std::string run_rule = run_rule_of(pred_path);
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
  out.pred = pred.path;
  out.truth = truth.path;
  out.rule = r;
  return out;
}

}  // namespace airalign::eval
