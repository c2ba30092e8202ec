#include "airalign/eval/pair_table.h"

#include <algorithm>
#include <numeric>
#include <system_error>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/eval/result_txt.h"
#include "airalign/features/store_read.h"

namespace airalign::eval {

namespace {

// Row order of a table sorted by pair_index.
std::vector<size_t> order_by_index(const PairTable& t) {
  std::vector<size_t> order(t.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return t.pair_index[a] < t.pair_index[b]; });
  return order;
}

std::string describe(const PairTable& t) {
  return fmt::format("{} ({})", t.path, table_kind_name(t.kind));
}

}  // namespace

const char* table_kind_name(TableKind kind) {
  switch (kind) {
    case TableKind::ResultTxt:
      return "result.txt";
    case TableKind::PredictionsCsv:
      return "predictions.csv";
    case TableKind::FeatureStore:
      return "feature store";
  }
  return "?";
}

PairTable load_pair_table(const std::filesystem::path& path) {
  std::error_code ec;
  PairTable t;
  t.path = path.string();
  if (std::filesystem::is_directory(path, ec)) {
    auto labels = features::load_store_labels(t.path);
    t.kind = TableKind::FeatureStore;
    t.pair_index = std::move(labels.pair_index);
    t.heading = std::move(labels.heading);
    t.range = std::move(labels.range);
    for (size_t i = 0; i < t.pair_index.size(); ++i) t.line.push_back(labels.tsv_line[i]);
    return t;
  }
  std::string text = read_file(path);
  if (looks_like_predictions_csv(text)) {
    t.kind = TableKind::PredictionsCsv;
    Predictions p = parse_predictions_csv(text, t.path);
    for (size_t i = 0; i < p.rows.size(); ++i) {
      t.pair_index.push_back(p.rows[i].pair_index);
      t.heading.push_back(p.rows[i].heading);
      t.range.push_back(p.rows[i].range);
      t.line.push_back(i + 2);  // after the header; the reader rejects blank lines, so rows are consecutive
    }
  } else {
    t.kind = TableKind::ResultTxt;
    ResultRows r = parse_result_txt(text, t.path);
    t.heading = std::move(r.heading);
    t.range = std::move(r.range);
    t.pair_index.resize(t.heading.size());
    std::iota(t.pair_index.begin(), t.pair_index.end(), int64_t{0});
    t.line.resize(t.heading.size());
    std::iota(t.line.begin(), t.line.end(), size_t{1});
  }
  return t;
}

MatchedPairs match_pairs(const PairTable& pred, const PairTable& truth) {
  const bool pred_txt = pred.kind == TableKind::ResultTxt, truth_txt = truth.kind == TableKind::ResultTxt;
  if ((pred_txt || truth_txt) && pred.size() != truth.size())
    fail("row count mismatch: {} has {} rows, {} has {} rows", describe(pred), pred.size(), describe(truth),
         truth.size());
  std::vector<size_t> po = order_by_index(pred), to = order_by_index(truth);
  // Walk both sorted index lists; the first index present in one but not the other is the error.
  size_t i = 0, j = 0;
  while (i < po.size() || j < to.size()) {
    int64_t a = i < po.size() ? pred.pair_index[po[i]] : INT64_MAX;
    int64_t b = j < to.size() ? truth.pair_index[to[j]] : INT64_MAX;
    if (a == b) {
      ++i, ++j;
      continue;
    }
    const PairTable& has = a < b ? pred : truth;
    const PairTable& lacks = a < b ? truth : pred;
    size_t row = a < b ? po[i] : to[j];
    // With a result.txt on one side, the CSV's indices must be exactly the result.txt's row numbers.
    std::string hint;
    if (pred_txt != truth_txt)
      hint = fmt::format(" (a result.txt of {} rows holds pairs 0..{}: the predictions.csv must have exactly those)",
                         truth.size(), static_cast<int64_t>(truth.size()) - 1);
    fail("pair_index {} (line {} of {}) is missing from {}{}", std::min(a, b), has.line[row], describe(has),
         describe(lacks), hint);
  }
  MatchedPairs m;
  m.pair_index.reserve(po.size());
  for (size_t k = 0; k < po.size(); ++k) {
    m.pair_index.push_back(pred.pair_index[po[k]]);
    m.pred_heading.push_back(pred.heading[po[k]]);
    m.pred_range.push_back(pred.range[po[k]]);
    m.true_heading.push_back(truth.heading[to[k]]);
    m.true_range.push_back(truth.range[to[k]]);
  }
  return m;
}

}  // namespace airalign::eval
