// The rule a predictions file's training run selected its epochs with (docs/method.md §6): what score_files
// (airalign/metric.h, `airalign eval`) scores with unless told otherwise.
#pragma once

#include <string>

#include "airalign/metric.h"

namespace airalign::eval {

// The selection rule of the training run a predictions file belongs to (RUN/heldout_predictions.csv, or a predict
// folder's predictions.csv whose predict.json names the run), or "" when it belongs to none.
std::string run_rule_of(const std::string& pred);

}  // namespace airalign::eval
