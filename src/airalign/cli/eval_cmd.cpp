// airalign eval: the challenge metric (docs/method.md §6) of predictions against truths.
#include <spdlog/spdlog.h>

#include <filesystem>
#include <iostream>
#include <memory>
#include <string>

#include "airalign/cli/command.h"
#include "airalign/common/error.h"
#include "airalign/eval/metric.h"
#include "airalign/eval/pair_table.h"
#include "airalign/eval/report.h"
#include "airalign/io/json.h"

namespace airalign::cli {
namespace {

struct EvalArgs {
  std::string pred, truth, rule = "default";
  bool rule_given = false;
  bool json = false;
};

// The selection rule of the training run a predictions file belongs to (RUN/heldout_predictions.csv, or a predict
// folder's predictions.csv whose predict.json names the run), or "" when it belongs to none.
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

void run_eval(const EvalArgs& a) {
  // Scored by default with the rule its training run selected epochs by, so that the numbers are the run's own
  // (docs/method.md §6); an explicit --rule wins, with a note when it differs.
  std::string rule_s = a.rule;
  const std::string run_rule = run_rule_of(a.pred);
  if (!run_rule.empty() && run_rule != a.rule) {
    if (a.rule_given) {
      spdlog::warn("eval: {} comes from a run that selected its epochs with rule {}; scoring with --rule {}", a.pred,
                   run_rule, a.rule);
    } else {
      rule_s = run_rule;
      spdlog::info(
          "eval: {} comes from a run that selected its epochs with rule {}: scoring with it (--rule to "
          "choose another)",
          a.pred, run_rule);
    }
  }
  eval::Rule rule = eval::parse_rule(rule_s);
  // Both inputs are read and checked in full before anything is computed or printed.
  eval::PairTable pred = eval::load_pair_table(a.pred);
  spdlog::info("{}: {} rows ({})", pred.path, pred.size(), eval::table_kind_name(pred.kind));
  eval::PairTable truth = eval::load_pair_table(a.truth);
  spdlog::info("{}: {} rows ({})", truth.path, truth.size(), eval::table_kind_name(truth.kind));
  eval::MatchedPairs m = eval::match_pairs(pred, truth);
  if (m.size() == 0) fail("{} and {}: no rows to score", pred.path, truth.path);
  eval::Metrics metrics = eval::evaluate(m.pred_heading, m.pred_range, m.true_heading, m.true_range, rule);
  if (a.json) {
    nlohmann::json j = eval::metrics_json(metrics);
    j["pred"] = pred.path;
    j["truth"] = truth.path;
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << "pred   " << pred.path << "\ntruth  " << truth.path << "\n" << eval::metrics_table(metrics);
  }
  std::cout.flush();
  if (!std::cout) fail("cannot write to stdout");
}

}  // namespace

void setup_eval(CLI::App& app) {
  auto* c = app.add_subcommand("eval", "Score predictions against truths with the challenge metric (dist, ang, score)");
  auto a = std::make_shared<EvalArgs>();
  c->add_option("--pred", a->pred, "predictions: result.txt-style file (`heading range` per line) or predictions.csv")
      ->required();
  c->add_option("--truth", a->truth, "truths: result.txt-style file or a CSV with the predictions.csv header")
      ->required();
  c->add_option("--rule", a->rule,
                "validity rule for zero truths: default | lamp | clamp1 (default: the training run's rule when the "
                "predictions come from a run, else default)")
      ->check(CLI::IsMember({"default", "lamp", "clamp1"}))
      ->capture_default_str();
  c->add_flag("--json", a->json, "print one JSON object on stdout (logs stay on stderr)");
  c->callback([a, c] {
    a->rule_given = c->count("--rule") > 0;
    run_eval(*a);
  });
}

}  // namespace airalign::cli
