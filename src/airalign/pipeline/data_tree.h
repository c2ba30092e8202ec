// `airalign data check | index`: the controllers over a PairUAV tree (docs/pairuav.md §2-§5). They pick the splits,
// run the checker (data/check.h) or the index loader with its cache (data/pairuav.h) on each, and write the pairs
// TSV; the CLI prints what they return.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "airalign/data/check.h"
#include "airalign/data/pairuav.h"

namespace airalign::pipeline {

// A split choice: one split (required to exist), or none = both, meaning the splits whose label folder exists (at
// least one must).
std::optional<data::Split> parse_split_choice(const std::string& text);  // train | test | both; else UsageError
std::vector<data::Split> splits_of(const std::string& root, std::optional<data::Split> choice);

struct DataCheckOptions {
  std::string root;
  std::optional<data::Split> split;  // none: both
  bool decode = false;               // also read every image's header
  bool use_cache = true;             // false: read every label file again, write no cache
  int frames = data::kDefaultFrames;
  int threads = 0;
  int64_t max_problems = 200;  // problems the CLI lists per split (all are counted)

  void validate() const;  // UsageError naming the option
};

struct DataCheckResult {
  std::vector<data::SplitReport> splits;
  int64_t errors = 0, warnings = 0;
};

// Checks each chosen split; problems are collected in the result, not thrown.
DataCheckResult check_tree(const DataCheckOptions& o);

struct DataIndexOptions {
  std::string root;
  std::optional<data::Split> split;  // none: both
  data::IndexOptions index;          // cache mode and folder, scenes, subsampling, threads
  std::string pairs_tsv;             // non-empty: write the selected pairs as TSV here (one split only)

  void validate() const;
};

struct SplitIndex {
  data::PairIndex index;
  int64_t images = 0, labelled = 0;
};

// Loads (and caches) the index of each chosen split; writes pairs_tsv atomically when asked.
std::vector<SplitIndex> index_tree(const DataIndexOptions& o);

}  // namespace airalign::pipeline
