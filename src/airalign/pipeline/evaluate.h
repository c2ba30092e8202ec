// The metric's controller (`airalign eval` and the Python module's metric functions, docs/method.md §6): two files
// scored and reported as the command prints them (a table for people, a JSON object for programs), a scored set of
// arrays, and the two prediction tables read for a caller that scores them itself. Needs no libtorch (the front
// binary serves `eval`).
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "airalign/metric.h"

namespace airalign::pipeline {

// What `airalign eval` reports for one pair of files.
struct EvalReport {
  eval::ScoredFiles scored;
  // The metric's JSON object (eval/report.h's keys) with "pred" and "truth", the paths as read.
  nlohmann::json json() const;
  // "pred   PATH", "truth  PATH", then the metric's table; ends with a newline.
  std::string text() const;
};

// eval::score_files (airalign/metric.h): `rule` none for the predictions' training run's rule, else the default.
EvalReport evaluate_files(const std::filesystem::path& pred, const std::filesystem::path& truth,
                          std::optional<eval::Rule> rule = std::nullopt);

// The metric's JSON object for four columns (eval::evaluate's checks); zero rows is an error, as `airalign eval` on
// empty files: not a perfect 0.
nlohmann::json evaluate_columns(const std::vector<double>& pred_heading, const std::vector<double>& pred_range,
                                const std::vector<double>& true_heading, const std::vector<double>& true_range,
                                eval::Rule rule);

// A result.txt read and checked in full (eval/result_txt.h's grammar): headings and ranges as written.
struct ResultColumns {
  std::vector<double> heading, range;
};
ResultColumns read_result_columns(const std::filesystem::path& path);

// A predictions.csv read and checked in full (eval/predictions_csv.h's grammar), column by column in file order;
// extra columns are checked and dropped.
struct PredictionColumns {
  std::vector<int64_t> pair_index;
  std::vector<double> heading, range, heading_spread_deg, range_std;
};
PredictionColumns read_prediction_columns(const std::filesystem::path& path);

}  // namespace airalign::pipeline
