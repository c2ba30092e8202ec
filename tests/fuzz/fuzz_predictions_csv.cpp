// libFuzzer target: predictions.csv (eval::parse_predictions_csv). Any byte string must either parse or throw
// airalign::Error. Parsed rows must keep the file's promises (non-negative, unique pair_index; finite numbers;
// spreads >= 0), and encode_predictions_csv (what `airalign predict` writes) must read back to the same doubles.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_set>

#include "airalign/common/error.h"
#include "airalign/eval/predictions_csv.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace e = airalign::eval;
  std::string_view text(reinterpret_cast<const char*>(data), size);
  e::Predictions p;
  try {
    p = e::parse_predictions_csv(text, "fuzz/predictions.csv");
  } catch (const airalign::Error&) {
    return 0;
  }
  if (!e::looks_like_predictions_csv(text)) __builtin_trap();
  std::unordered_set<int64_t> seen;
  for (const auto& r : p.rows) {
    if (r.pair_index < 0 || !seen.insert(r.pair_index).second) __builtin_trap();
    for (double v : {r.heading, r.range, r.heading_spread_deg, r.range_std})
      if (!std::isfinite(v)) __builtin_trap();
    if (r.heading_spread_deg < 0 || r.range_std < 0) __builtin_trap();
  }
  std::string again;
  try {
    again = e::encode_predictions_csv(p.rows, "fuzz/predictions.csv (rewritten)");
  } catch (const airalign::Error&) {
    __builtin_trap();  // rows the reader accepts must be writable
  }
  auto back = e::parse_predictions_csv(again, "fuzz/predictions.csv (rewritten)");
  if (back.rows.size() != p.rows.size() || !back.extra_columns.empty()) __builtin_trap();
  for (size_t i = 0; i < p.rows.size(); ++i) {
    const auto &a = p.rows[i], &b = back.rows[i];
    if (a.pair_index != b.pair_index || a.heading != b.heading || a.range != b.range ||
        a.heading_spread_deg != b.heading_spread_deg || a.range_std != b.range_std)
      __builtin_trap();
  }
  return 0;
}
