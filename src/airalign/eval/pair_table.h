// What `airalign eval` compares: a table of (pair_index, heading, range) from a result.txt-style file or a
// predictions.csv, and the matching of a prediction table to a truth table.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace airalign::eval {

enum class TableKind { ResultTxt, PredictionsCsv, FeatureStore };
const char* table_kind_name(TableKind kind);  // "result.txt" | "predictions.csv" | "feature store"

struct PairTable {
  std::string path;
  TableKind kind = TableKind::ResultTxt;
  std::vector<int64_t> pair_index;  // result.txt: 0..n-1 (row i is pair i, docs/pairuav.md §5)
  std::vector<double> heading, range;
  std::vector<size_t> line;  // 1-based line of each row in its file (store: line in pairs.tsv), for messages
  size_t size() const { return heading.size(); }
};

// The single place where an input's kind is decided: a directory (a feature store with labels: its pair_index,
// heading and range, every shard validated), a file whose first line's first field is "pair_index" (predictions.csv),
// else a result.txt. The whole file is read and checked before it returns.
PairTable load_pair_table(const std::filesystem::path& path);

struct MatchedPairs {
  std::vector<int64_t> pair_index;  // ascending
  std::vector<double> pred_heading, pred_range, true_heading, true_range;
  size_t size() const { return pair_index.size(); }
};

// Aligns the two tables by pair index. Two result.txt files: same row count. Two CSVs: the same set of pair
// indices. One of each: the CSV's indices must be exactly 0..n-1 for the result.txt's n rows. Any mismatch is an
// error naming both files (row counts, or the first index missing from one of them).
MatchedPairs match_pairs(const PairTable& pred, const PairTable& truth);

}  // namespace airalign::eval
