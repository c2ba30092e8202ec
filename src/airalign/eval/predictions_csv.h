// predictions.csv: what `airalign predict` writes next to result.txt, one row per pair:
//   pair_index,heading,range,heading_spread_deg,range_std
// heading in degrees, range in metres (signed), and the spread of the ensemble's members for that pair
// (circular spread in degrees, standard deviation in metres).
//
// Strict grammar: the header line first, exactly those five names in that order, optionally followed by more
// named columns (non-empty, distinct names of [A-Za-z0-9_.-]); every row has exactly as many comma-separated
// fields as the header. No quoting, no blanks around fields. pair_index is a non-negative decimal integer
// (digits only), unique within the file, rows in any order; the four numbers follow eval/number.h and the two
// spreads must be >= 0. Extra columns are checked for their count only and their values are not kept. Lines end
// in "\n" or "\r\n", the final newline is optional; an empty or blank line, a NUL, a control or non-ASCII byte is
// an error. Every error names the file and 1-based line. A header-only file is zero rows.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace airalign::eval {

inline constexpr const char* kPredictionsHeader = "pair_index,heading,range,heading_spread_deg,range_std";

struct PredictionRow {
  int64_t pair_index = 0;
  double heading = 0;             // degrees
  double range = 0;               // metres, signed
  double heading_spread_deg = 0;  // >= 0
  double range_std = 0;           // >= 0
};

struct Predictions {
  std::vector<PredictionRow> rows;         // in file order
  std::vector<std::string> extra_columns;  // names of the columns after the five, if any
};

// True when the first line of `text` is a predictions.csv header (its first field is "pair_index"): how
// `airalign eval` tells a predictions.csv from a result.txt.
bool looks_like_predictions_csv(std::string_view text);

Predictions read_predictions_csv(const std::filesystem::path& path);
Predictions parse_predictions_csv(std::string_view text, const std::string& name);

// Writes the header and one row per entry, atomically; numbers in their shortest round-trip form (so reading the
// file back gives the same doubles). Fails on a non-finite value, a negative spread or pair_index, or a repeated
// pair_index, naming the row.
void write_predictions_csv(const std::filesystem::path& path, const std::vector<PredictionRow>& rows);
// The bytes write_predictions_csv writes, with the same checks; `name` names the file in errors.
std::string encode_predictions_csv(const std::vector<PredictionRow>& rows, const std::string& name);

}  // namespace airalign::eval
