// Timing shared by the benchmarks, and their reference GEMM. A timed call: a warm-up call, then `reps` timed calls, each ended by a device
// synchronisation (a GPU's queued work is counted where it runs).
#pragma once

#include <algorithm>
#include <chrono>
#include <utility>
#include <vector>

#include <ATen/ATen.h>

#include "airalign/common/device_info.h"

namespace airalign::bench {

inline double now_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The seconds of each timed call, sorted (median: t[t.size() / 2]).
template <typename F>
std::vector<double> timed_calls(int reps, c10::Device dev, F&& f) {
  f();
  device_synchronize(dev);
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const double t0 = now_seconds();
    f();
    device_synchronize(dev);
    t.push_back(now_seconds() - t0);
  }
  std::sort(t.begin(), t.end());
  return t;
}

template <typename F>
double median_seconds(int reps, c10::Device dev, F&& f) {
  const auto t = timed_calls(reps, dev, std::forward<F>(f));
  return t[t.size() / 2];
}

// The reference GEMM rate in FLOP/s: the decoder MLP's shape ([m x 1024] · [1024 x 4096]), with the weight stored
// both ways ([1024 x 4096], and [4096 x 1024] transposed as a Linear layer holds it; BLAS libraries can differ by
// 1.5x between the two on one CPU): the faster is the reference. Median of 5 calls each.
inline double reference_gemm_flops(c10::ScalarType dt, c10::Device dev, int64_t m) {
  auto o = at::TensorOptions().dtype(dt).device(dev);
  auto a = at::randn({m, 1024}, o), b = at::randn({1024, 4096}, o), w = at::randn({4096, 1024}, o);
  auto c = at::empty({m, 4096}, o);
  const double nn = median_seconds(5, dev, [&] { at::mm_out(c, a, b); });
  const double nt = median_seconds(5, dev, [&] { at::mm_out(c, a, w.t()); });
  return 2.0 * static_cast<double>(m) * 1024 * 4096 / std::min(nn, nt);
}

}  // namespace airalign::bench
