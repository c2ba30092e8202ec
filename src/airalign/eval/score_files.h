// `airalign eval`'s computation, for every caller (the CLI, the Python module): two tables read in full and
// checked, matched by pair index, scored under a rule (by default the one the predictions' training run selected
// its epochs with, docs/method.md §6).
#pragma once

#include <optional>
#include <string>

#include "airalign/eval/metric.h"

namespace airalign::eval {

// The selection rule of the training run a predictions file belongs to (RUN/heldout_predictions.csv, or a predict
// folder's predictions.csv whose predict.json names the run), or "" when it belongs to none.
std::string run_rule_of(const std::string& pred);

struct ScoredFiles {
  Metrics metrics;
  std::string pred, truth;  // the paths as read
  std::string rule;         // the rule scored with
};

// `rule`: a rule name, or nullopt for the predictions' run's rule (else "default"). An explicit rule that differs
// from the run's is used, with a warning; the run's rule is used with a note. Fails naming the file on bad input and
// when no row matches.
ScoredFiles score_files(const std::string& pred, const std::string& truth, const std::optional<std::string>& rule);

}  // namespace airalign::eval
