// airalign eval: the challenge metric (docs/method.md §6) of predictions against truths (pipeline/evaluate.h).
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "airalign/cli/command.h"
#include "airalign/common/error.h"
#include "airalign/metric.h"
#include "airalign/pipeline/evaluate.h"

namespace airalign::cli {
namespace {

struct EvalArgs {
  std::string pred, truth;
  std::optional<eval::Rule> rule;  // none: the predictions' training run's rule, else the default
  bool json = false;
};

void run_eval(const EvalArgs& a) {
  const pipeline::EvalReport r = pipeline::evaluate_files(a.pred, a.truth, a.rule);
  if (a.json)
    std::cout << r.json().dump(2) << "\n";
  else
    std::cout << r.text();
  std::cout.flush();
  if (!std::cout) fail("cannot write to stdout");
}

}  // namespace

void setup_eval(CLI::App& app) {
  auto* c = app.add_subcommand("eval", "Score predictions against truths with the challenge metric (dist, ang, score)");
  auto a = std::make_shared<EvalArgs>();
  c->add_option("--pred", a->pred, "predictions: result.txt-style file (`heading range` per line) or predictions.csv")
      ->required();
  c->add_option(
       "--truth", a->truth,
       "truths: result.txt-style file, a CSV with the predictions.csv header, or a labelled feature store (folder)")
      ->required();
  c->add_option_function<std::string>(
       "--rule", [a](const std::string& text) { a->rule = eval::parse_rule(text); },
       "validity rule for zero truths: default | lamp | clamp1 (default: the training run's rule when the "
       "predictions come from a run, else default)")
      ->check(CLI::IsMember({"default", "lamp", "clamp1"}))
      ->default_str("");  // no "=default": the run's rule comes first (above)
  c->add_flag("--json", a->json, "print one JSON object on stdout (logs stay on stderr)");
  c->callback([a] { run_eval(*a); });
}

}  // namespace airalign::cli
