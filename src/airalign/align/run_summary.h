// What a run reports, from the rounds' states: RUN/log.csv and the curves (rebuilt from the checkpoints' histories,
// so a resumed run rewrites them whole), each round's selected model exported (fold_k/best.safetensors,
// fold_k/heldout_predictions.csv, fold_k/config.json), and at the end the pooled out-of-fold predictions
// (RUN/heldout_predictions.csv) and RUN/summary.json, whose presence marks a finished run.
#pragma once

#include <nlohmann/json.hpp>

#include <vector>

#include "airalign/align/checkpoint.h"
#include "airalign/align/config.h"
#include "airalign/align/fold_training.h"
#include "airalign/align/heads.h"
#include "airalign/align/run_folder.h"
#include "airalign/align/run_layout.h"
#include "airalign/metric.h"

namespace airalign::align {

// log.csv (one row per fold and epoch), curves.svg (held-out score of every fold) and fold_k/curves.svg (that
// fold's loss terms and held-out errors).
void write_log_and_plots(const RunFolder& run, const TrainConfig& cfg, const std::vector<FoldState>& states);

struct HeldOut {  // one model's predictions for the rows of its held-out fold, in row order
  std::vector<double> heading, range;
};

// Writes fold_k/best.safetensors, heldout_predictions.csv and config.json (last: it marks the fold as usable) from
// the state's best model; `store` is store_json of the run's store. Idempotent.
HeldOut export_selected_model(const RunFolder& run, int fold, const FoldState& st, const TrainConfig& cfg,
                              const HeadsSpec& heads, const RunData& d, const nlohmann::json& store);

// The pooled score of the out-of-fold predictions (`oof`: every row, by its round's model), heldout_predictions.csv
// and summary.json (written last).
TrainSummary write_run_summary(const RunFolder& run, const TrainConfig& cfg, const RunData& d,
                               const std::vector<FoldState>& states, const HeldOut& oof);

}  // namespace airalign::align
