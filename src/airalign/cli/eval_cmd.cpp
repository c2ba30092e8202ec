// airalign eval: the challenge metric (airalign-method.md §6) of predictions against truths.
#include <spdlog/spdlog.h>

#include <iostream>
#include <memory>
#include <string>

#include "airalign/cli/command.h"
#include "airalign/common/error.h"
#include "airalign/eval/metric.h"
#include "airalign/eval/pair_table.h"
#include "airalign/eval/report.h"

namespace airalign::cli {
namespace {

struct EvalArgs {
  std::string pred, truth, rule = "default";
  bool json = false;
};

void run_eval(const EvalArgs& a) {
  eval::Rule rule = eval::parse_rule(a.rule);
  // Both inputs are read and checked in full before anything is computed or printed (issue 4).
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
  c->add_option("--rule", a->rule, "validity rule for zero truths: default | lamp | clamp1")
      ->check(CLI::IsMember({"default", "lamp", "clamp1"}))
      ->capture_default_str();
  c->add_flag("--json", a->json, "print one JSON object on stdout (logs stay on stderr)");
  c->callback([a] { run_eval(*a); });
}

}  // namespace airalign::cli
