// Timing shared by the benchmarks, and their reference GEMM. A timed call: a warm-up call, then `reps` timed calls,
// each ended by a device synchronisation (a GPU's queued work is counted where it runs).
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include "airalign/common/device_info.h"

namespace airalign::bench {

// The two OpenBLAS settings that pick its kernels, and so the reference GEMM's rate on the CPU (some machines set
// OPENBLAS_CORETYPE to an older core than theirs, e.g. Haswell's AVX2 kernels on an AVX-512 CPU): printed by every
// benchmark that sets a rate against that GEMM, "(unset)" where unset.
inline nlohmann::json openblas_env() {
  nlohmann::json j;
  for (const char* v : {"OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"}) {
    const char* x = std::getenv(v);
    j[v] = x ? nlohmann::json(x) : nlohmann::json(nullptr);
  }
  return j;
}
inline std::string openblas_env_text() {
  const nlohmann::json env = openblas_env();  // held here: items() refers to it
  std::string s;
  for (const auto& [k, v] : env.items())
    s += (s.empty() ? "" : " ") + k + "=" + (v.is_null() ? "(unset)" : v.get<std::string>());
  return s;
}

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
// 1.5x between the two on one CPU): the faster is the reference. Median of `reps` calls each. GemmOperands holds
// the operands, made once, for a rate measured again and again.
struct GemmOperands {
  at::Tensor a, b, w, c;
  GemmOperands(c10::ScalarType dt, c10::Device dev, int64_t m) {
    auto o = at::TensorOptions().dtype(dt).device(dev);
    a = at::randn({m, 1024}, o), b = at::randn({1024, 4096}, o), w = at::randn({4096, 1024}, o);
    c = at::empty({m, 4096}, o);
  }
  double rate(c10::Device dev, int reps) {
    const double nn = median_seconds(reps, dev, [&] { at::mm_out(c, a, b); });
    const double nt = median_seconds(reps, dev, [&] { at::mm_out(c, a, w.t()); });
    return 2.0 * static_cast<double>(a.size(0)) * 1024 * 4096 / std::min(nn, nt);
  }
};

inline double reference_gemm_flops(c10::ScalarType dt, c10::Device dev, int64_t m, int reps = 5) {
  return GemmOperands(dt, dev, m).rate(dev, reps);
}

// The reference GEMM rate sampled all through a timed loop, for VMs whose speed drifts by 10-30 % within minutes: a
// rate measured once, before or after the loop, can be far from the one the loop ran at. maybe_sample() takes a short
// sample (3 calls of each layout) when at least `spacing` seconds of the loop went by since the last one, the
// spacing being 20 times a sample's own cost (at most 5 % of the loop spent on samples) and at least 1 s; the loop
// times its work without the samples. The operands are made once, so that sampling moves no memory in or out
// of the loop's resident set. around(t) is the rate for work that ended at time t: the mean of the samples
// just before and just after it.
class GemmSampler {
 public:
  GemmSampler(c10::ScalarType dt, c10::Device dev, int64_t m) : dev_(dev), ops_(dt, dev, m) {}
  // Takes a sample now (the first call, and when due). Returns the seconds it took (0 when none was due).
  double maybe_sample(bool force = false) {
    const double t0 = now_seconds();
    if (!force && !samples_.empty() && t0 - samples_.back().first < spacing_) return 0;
    const double rate = ops_.rate(dev_, 3);
    const double cost = now_seconds() - t0;
    spacing_ = std::max(1.0, 20 * cost);
    samples_.emplace_back(now_seconds(), rate);
    return cost;
  }
  double around(double t) const {
    double before = 0, after = 0;
    for (const auto& [at, rate] : samples_) {
      if (at <= t) before = rate;
      if (at >= t && after == 0) after = rate;
    }
    if (before == 0) return after;
    if (after == 0) return before;
    return 0.5 * (before + after);
  }
  std::vector<double> rates() const {
    std::vector<double> r;
    for (const auto& s : samples_) r.push_back(s.second);
    return r;
  }

 private:
  c10::Device dev_;
  GemmOperands ops_;
  double spacing_ = 1.0;
  std::vector<std::pair<double, double>> samples_;  // (steady seconds when taken, FLOP/s)
};

}  // namespace airalign::bench
