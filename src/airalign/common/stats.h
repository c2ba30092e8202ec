// Small order statistics for reported figures (latency medians and tails).
#pragma once

#include <algorithm>
#include <vector>

namespace airalign {

// The q-quantile (0 <= q <= 1) of `v` by linear interpolation between order statistics (numpy's default);
// 0 for an empty list.
inline double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<size_t>(pos);
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (v[hi] - v[lo]) * (pos - static_cast<double>(lo));
}

}  // namespace airalign
