// Fused softmax attention for float32 on x86-64 CPUs with AVX2 and FMA, or AVX-512 (attention_cpu.h): register-tiled
// products over packed keys and values, an exact two-pass softmax per query row, no score matrix beyond a row block.
#include "airalign/pi3/attention_cpu.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/common/parallel.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define AIRALIGN_ATTENTION_X86 1
#include <immintrin.h>
#endif

namespace airalign::pi3 {

namespace {

constexpr int64_t kD = kAttentionKernelHeadDim;  // head dim
constexpr int64_t kMR = 6;                       // rows of a register tile (12 accumulators)
constexpr int64_t kRowBlock = 24;                // query rows of one task (a multiple of kMR)

int64_t round_up(int64_t n, int64_t m) {
  return (n + m - 1) / m * m;
}

// Strides (in floats) of a [S, H, T, 64] view whose last dim is contiguous.
struct View {
  const float* data;
  int64_t s, h, t;
  const float* row(int64_t si, int64_t hi, int64_t ti) const { return data + si * s + hi * h + ti * t; }
};
View view_of(const at::Tensor& x) {
  return {x.data_ptr<float>(), x.stride(0), x.stride(1), x.stride(2)};
}

// Keys of one (sequence, head) as panels of NR keys, each [64][NR] (a key per column); values as 64 / NR panels of
// NR channels, each [Tpad][NR]. Keys and values past T are zero.
void pack_keys(const View& k, int64_t si, int64_t hi, int64_t T, int64_t NR, float* kp) {
  const int64_t Tpad = round_up(T, NR);
  for (int64_t t0 = 0; t0 < Tpad; t0 += NR) {
    float* panel = kp + t0 * kD;
    for (int64_t c = 0; c < NR; ++c) {
      const int64_t t = t0 + c;
      const float* src = t < T ? k.row(si, hi, t) : nullptr;
      for (int64_t d = 0; d < kD; ++d) panel[d * NR + c] = src ? src[d] : 0.0f;
    }
  }
}
void pack_values(const View& v, int64_t si, int64_t hi, int64_t T, int64_t NR, float* vp) {
  const int64_t Tpad = round_up(T, NR);
  for (int64_t t = 0; t < Tpad; ++t) {
    const float* src = t < T ? v.row(si, hi, t) : nullptr;
    for (int64_t jp = 0; jp < kD / NR; ++jp)
      for (int64_t c = 0; c < NR; ++c) vp[(jp * Tpad + t) * NR + c] = src ? src[jp * NR + c] : 0.0f;
  }
}

#ifdef AIRALIGN_ATTENTION_X86
namespace avx2 {
#define AIRALIGN_TARGET __attribute__((target("avx2,fma")))
struct Isa {
  using V = __m256;
  static constexpr int64_t kLanes = 8;
  AIRALIGN_TARGET static V zero() { return _mm256_setzero_ps(); }
  AIRALIGN_TARGET static V set1(float x) { return _mm256_set1_ps(x); }
  AIRALIGN_TARGET static V load(const float* p) { return _mm256_load_ps(p); }
  AIRALIGN_TARGET static V loadu(const float* p) { return _mm256_loadu_ps(p); }
  AIRALIGN_TARGET static void store(float* p, V x) { _mm256_store_ps(p, x); }
  AIRALIGN_TARGET static void storeu(float* p, V x) { _mm256_storeu_ps(p, x); }
  AIRALIGN_TARGET static V fmadd(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
  AIRALIGN_TARGET static V fmsub(V a, V b, V c) { return _mm256_fmsub_ps(a, b, c); }
  AIRALIGN_TARGET static V fnmadd(V a, V b, V c) { return _mm256_fnmadd_ps(a, b, c); }
  AIRALIGN_TARGET static V mul(V a, V b) { return _mm256_mul_ps(a, b); }
  AIRALIGN_TARGET static V add(V a, V b) { return _mm256_add_ps(a, b); }
  AIRALIGN_TARGET static V max(V a, V b) { return _mm256_max_ps(a, b); }
  AIRALIGN_TARGET static V round(V x) { return _mm256_round_ps(x, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
  // 2^n for integral n in [-126, 127]
  AIRALIGN_TARGET static V pow2(V n) {
    return _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23));
  }
};
#include "airalign/pi3/attention_cpu_kernel.inc"
#undef AIRALIGN_TARGET
}  // namespace avx2

// GCC 12 warns of the undefined vectors inside its own AVX-512 intrinsics (cvtps_epi32, set1): a false positive.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
namespace avx512 {
#define AIRALIGN_TARGET __attribute__((target("avx512f")))
struct Isa {
  using V = __m512;
  static constexpr int64_t kLanes = 16;
  AIRALIGN_TARGET static V zero() { return _mm512_setzero_ps(); }
  AIRALIGN_TARGET static V set1(float x) { return _mm512_set1_ps(x); }
  AIRALIGN_TARGET static V load(const float* p) { return _mm512_load_ps(p); }
  AIRALIGN_TARGET static V loadu(const float* p) { return _mm512_loadu_ps(p); }
  AIRALIGN_TARGET static void store(float* p, V x) { _mm512_store_ps(p, x); }
  AIRALIGN_TARGET static void storeu(float* p, V x) { _mm512_storeu_ps(p, x); }
  AIRALIGN_TARGET static V fmadd(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
  AIRALIGN_TARGET static V fmsub(V a, V b, V c) { return _mm512_fmsub_ps(a, b, c); }
  AIRALIGN_TARGET static V fnmadd(V a, V b, V c) { return _mm512_fnmadd_ps(a, b, c); }
  AIRALIGN_TARGET static V mul(V a, V b) { return _mm512_mul_ps(a, b); }
  AIRALIGN_TARGET static V add(V a, V b) { return _mm512_add_ps(a, b); }
  AIRALIGN_TARGET static V max(V a, V b) { return _mm512_max_ps(a, b); }
  AIRALIGN_TARGET static V round(V x) { return _mm512_roundscale_ps(x, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
  AIRALIGN_TARGET static V pow2(V n) {
    return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_add_epi32(_mm512_cvtps_epi32(n), _mm512_set1_epi32(127)), 23));
  }
};
#include "airalign/pi3/attention_cpu_kernel.inc"
#undef AIRALIGN_TARGET
}  // namespace avx512
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif

bool cpu_has(AttentionIsa isa) {
  __builtin_cpu_init();
  switch (isa) {
    case AttentionIsa::kAvx2:
      return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    case AttentionIsa::kAvx512:
      return __builtin_cpu_supports("avx512f");
    default:
      return false;
  }
}
#else
bool cpu_has(AttentionIsa) {
  return false;
}
#endif

}  // namespace

AttentionIsa attention_kernel_best_isa() {
  static const AttentionIsa best = cpu_has(AttentionIsa::kAvx512) ? AttentionIsa::kAvx512
                                   : cpu_has(AttentionIsa::kAvx2) ? AttentionIsa::kAvx2
                                                                  : AttentionIsa::kNone;
  return best;
}

bool attention_kernel_supported(AttentionIsa isa) {
  return isa != AttentionIsa::kNone && cpu_has(isa);
}

const char* attention_isa_name(AttentionIsa isa) {
  switch (isa) {
    case AttentionIsa::kAvx2:
      return "AVX2, FMA";
    case AttentionIsa::kAvx512:
      return "AVX-512";
    default:
      return "none";
  }
}

bool attention_kernel_applies(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, bool float32_copies) {
  auto fits = [&](const at::Tensor& x) {
    if (!x.device().is_cpu() || x.layout() != at::kStrided || x.dim() != 4 || x.size(3) != kD) return false;
    const auto t = x.scalar_type();
    const bool dtype_ok = float32_copies ? (t == at::kFloat || t == at::kBFloat16 || t == at::kHalf)
                                         : t == at::kFloat && x.stride(3) == 1;
    return dtype_ok && x.sizes() == q.sizes() && !x.requires_grad();
  };
  return attention_kernel_best_isa() != AttentionIsa::kNone && fits(q) && fits(k) && fits(v) && q.size(2) > 0;
}

at::Tensor attention_kernel(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, AttentionIsa isa) {
  if (isa == AttentionIsa::kNone) isa = attention_kernel_best_isa();
  if (!attention_kernel_applies(q, k, v) || !attention_kernel_supported(isa))
    fail(
        "attention_kernel: needs float32 CPU tensors [S, heads, T, {}] of one shape, last dim contiguous, on a CPU "
        "with {} (got {} {} on {})",
        kD, isa == AttentionIsa::kNone ? "AVX2 and FMA" : attention_isa_name(isa),
        fmt::format("{}", fmt::join(q.sizes().vec(), "x")), c10::toString(q.scalar_type()), q.device().str());
#ifdef AIRALIGN_ATTENTION_X86
  const bool wide = isa == AttentionIsa::kAvx512;
  const int64_t NR = wide ? avx512::kNR : avx2::kNR;
  const int64_t S = q.size(0), H = q.size(1), T = q.size(2), Tpad = round_up(T, NR);
  const View qv = view_of(q), kv = view_of(k), vv = view_of(v);
  // Output in [S, T, H, 64] memory, returned as the [S, H, T, 64] view: the heads' merge that follows is free.
  auto out = at::empty({S, T, H, kD}, q.options());
  float* o = out.data_ptr<float>();
  auto packed = at::empty({2, S * H, Tpad * kD}, q.options());  // 64-byte aligned; each panel a multiple of 64 bytes
  float* kp = packed[0].data_ptr<float>();
  float* vp = packed[1].data_ptr<float>();
  // libtorch's own at::parallel_for runs serially in a file built without OpenMP, so airalign's pool fans out,
  // with libtorch's thread count.
  const int threads = std::max(1, at::get_num_threads());
  parallel_for(static_cast<size_t>(S * H), threads, [&](size_t sh) {
    const auto i = static_cast<int64_t>(sh);
    pack_keys(kv, i / H, i % H, T, NR, kp + i * Tpad * kD);
    pack_values(vv, i / H, i % H, T, NR, vp + i * Tpad * kD);
  });
  const int64_t blocks = (T + kRowBlock - 1) / kRowBlock;
  const auto scale = static_cast<float>(1.0 / std::sqrt(static_cast<double>(kD)));
  parallel_for(static_cast<size_t>(S * H * blocks), threads, [&](size_t task) {
    thread_local std::vector<float> scores;
    scores.resize(static_cast<size_t>(kRowBlock * Tpad));
    const auto t = static_cast<int64_t>(task);
    const int64_t sh = t / blocks, i0 = t % blocks * kRowBlock, si = sh / H, hi = sh % H;
    const float* q0 = qv.row(si, hi, i0);
    float* o0 = o + ((si * T + i0) * H + hi) * kD;
    const int64_t n = std::min(kRowBlock, T - i0);
    if (wide)
      avx512::attend_rows(q0, qv.t, n, T, kp + sh * Tpad * kD, vp + sh * Tpad * kD, scale, scores.data(), o0, H * kD);
    else
      avx2::attend_rows(q0, qv.t, n, T, kp + sh * Tpad * kD, vp + sh * Tpad * kD, scale, scores.data(), o0, H * kD);
  });
  return out.permute({0, 2, 1, 3});
#else
  return {};
#endif
}

}  // namespace airalign::pi3
