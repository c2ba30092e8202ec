// Element-wise passes of π³'s blocks fused on AVX-512 (fused_cpu.h): q/k norm + RoPE per head row; block norms rounded.
#include "airalign/pi3/fused_cpu.h"

#include <ATen/ATen.h>
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <type_traits>

#include "airalign/common/error.h"
#include "airalign/common/runtime.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define AIRALIGN_FUSED_X86 1
#include <immintrin.h>
#endif

namespace airalign::pi3 {

namespace {

constexpr int64_t kQkMaxHeadDim = 512;
constexpr int64_t kQkTokensPerTask = 16;

#ifdef AIRALIGN_FUSED_X86
bool fused_cpu_has_avx512() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl");
}

// GCC 12 warns of the undefined vectors inside its own AVX-512 intrinsics: a false positive.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
namespace fused_avx512 {
#define AIRALIGN_FUSED_TARGET __attribute__((target("avx512f,avx512bw,avx512vl")))

AIRALIGN_FUSED_TARGET inline __mmask16 lanes(int64_t n) {
  return n >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << n) - 1);
}
AIRALIGN_FUSED_TARGET inline __m512 load(const float* p, __mmask16 m) {
  return _mm512_maskz_loadu_ps(m, p);
}
AIRALIGN_FUSED_TARGET inline __m512 load(const uint16_t* p, __mmask16 m) {  // bf16 -> float32, exact
  return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(_mm256_maskz_loadu_epi16(m, p)), 16));
}
// float32 -> bf16 bits, round to nearest even, NaN -> 0x7fc0: c10::BFloat16's own conversion, on 16 lanes.
AIRALIGN_FUSED_TARGET inline __m512i bf16_bits(__m512 x) {
  const __m512i u = _mm512_castps_si512(x);
  const __m512i lsb = _mm512_and_si512(_mm512_srli_epi32(u, 16), _mm512_set1_epi32(1));
  const __m512i r = _mm512_srli_epi32(_mm512_add_epi32(u, _mm512_add_epi32(lsb, _mm512_set1_epi32(0x7fff))), 16);
  return _mm512_mask_mov_epi32(r, _mm512_cmp_ps_mask(x, x, _CMP_UNORD_Q), _mm512_set1_epi32(0x7fc0));
}
// x rounded to E's precision, as float32 (exact for float32 itself).
template <typename E>
AIRALIGN_FUSED_TARGET inline __m512 rounded(__m512 x) {
  if constexpr (std::is_same_v<E, float>)
    return x;
  else
    return _mm512_castsi512_ps(_mm512_slli_epi32(bf16_bits(x), 16));
}
AIRALIGN_FUSED_TARGET inline void store(float* p, __mmask16 m, __m512 x) {
  _mm512_mask_storeu_ps(p, m, x);
}
AIRALIGN_FUSED_TARGET inline void store(uint16_t* p, __mmask16 m, __m512 x) {
  _mm256_mask_storeu_epi16(p, m, _mm512_cvtepi32_epi16(bf16_bits(x)));
}
// Products and sums that must round as libtorch's separate operations round them: the _round forms are never
// contracted into a fused multiply-add.
AIRALIGN_FUSED_TARGET inline __m512 mul(__m512 a, __m512 b) {
  return _mm512_mul_round_ps(a, b, _MM_FROUND_CUR_DIRECTION);
}
AIRALIGN_FUSED_TARGET inline __m512 add(__m512 a, __m512 b) {
  return _mm512_add_round_ps(a, b, _MM_FROUND_CUR_DIRECTION);
}

// One head row of hd values: n = norm(x) rounded to E (or x), then n·cos + swap(n)·sin with E's roundings.
template <typename E>
AIRALIGN_FUSED_TARGET void prep_row(const E* x, const QkNorm* norm, const float* w, const float* b, const E* c,
                                    const E* s, int64_t hd, E* out) {
  alignas(64) float n[kQkMaxHeadDim];
  alignas(64) float m[kQkMaxHeadDim];
  if (norm) {
    __m512 sum = _mm512_setzero_ps();
    for (int64_t i = 0; i < hd; i += 16) sum = _mm512_add_ps(sum, load(x + i, lanes(hd - i)));
    const float mean = _mm512_reduce_add_ps(sum) / static_cast<float>(hd);
    const __m512 vmean = _mm512_set1_ps(mean);
    __m512 sq = _mm512_setzero_ps();
    for (int64_t i = 0; i < hd; i += 16) {
      const __mmask16 k = lanes(hd - i);
      const __m512 d = _mm512_maskz_sub_ps(k, load(x + i, k), vmean);
      sq = _mm512_fmadd_ps(d, d, sq);
    }
    const float rstd =
        1.0f / std::sqrt(_mm512_reduce_add_ps(sq) / static_cast<float>(hd) + static_cast<float>(norm->eps));
    const __m512 vr = _mm512_set1_ps(rstd);
    for (int64_t i = 0; i < hd; i += 16) {
      const __mmask16 k = lanes(hd - i);
      const __m512 d = _mm512_sub_ps(load(x + i, k), vmean);
      const __m512 y = _mm512_fmadd_ps(_mm512_mul_ps(d, vr), load(w + i, k), load(b + i, k));
      _mm512_store_ps(n + i, rounded<E>(y));
    }
  } else {
    for (int64_t i = 0; i < hd; i += 16) _mm512_store_ps(n + i, load(x + i, lanes(hd - i)));
  }
  if (!c) {
    for (int64_t i = 0; i < hd; i += 16) store(out + i, lanes(hd - i), _mm512_load_ps(n + i));
    return;
  }
  // swap: the two quarters of each axis's half exchange places
  const int64_t Q = hd / 4;
  const size_t qb = static_cast<size_t>(Q) * sizeof(float);
  std::memcpy(m, n + Q, qb);
  std::memcpy(m + Q, n, qb);
  std::memcpy(m + 2 * Q, n + 3 * Q, qb);
  std::memcpy(m + 3 * Q, n + 2 * Q, qb);
  for (int64_t i = 0; i < hd; i += 16) {
    const __mmask16 k = lanes(hd - i);
    const __m512 p1 = rounded<E>(mul(_mm512_load_ps(n + i), load(c + i, k)));
    const __m512 p2 = rounded<E>(mul(_mm512_load_ps(m + i), load(s + i, k)));
    store(out + i, k, add(p1, p2));
  }
}

// The same for hd = 64 (π³'s heads), the row in four registers: the two quarters of an axis's half are registers
// 0, 1 and 2, 3, so the swap is a choice of register. Inlined, so that a task's q and k rows overlap in the core.
template <typename E>
AIRALIGN_FUSED_TARGET __attribute__((always_inline)) inline void prep_row64(const E* x, const QkNorm* norm,
                                                                            const float* w, const float* b, const E* c,
                                                                            const E* s, E* out) {
  constexpr __mmask16 all = 0xffff;
  __m512 v[4];
  for (int j = 0; j < 4; ++j) v[j] = load(x + 16 * j, all);
  if (norm) {
    const __m512 sum = _mm512_add_ps(_mm512_add_ps(v[0], v[1]), _mm512_add_ps(v[2], v[3]));
    const __m512 vmean = _mm512_set1_ps(_mm512_reduce_add_ps(sum) / 64.0f);
    __m512 d[4], sq = _mm512_setzero_ps();
    for (int j = 0; j < 4; ++j) {
      d[j] = _mm512_sub_ps(v[j], vmean);
      sq = _mm512_fmadd_ps(d[j], d[j], sq);
    }
    const __m512 vr =
        _mm512_set1_ps(1.0f / std::sqrt(_mm512_reduce_add_ps(sq) / 64.0f + static_cast<float>(norm->eps)));
    for (int j = 0; j < 4; ++j)
      v[j] = rounded<E>(_mm512_fmadd_ps(_mm512_mul_ps(d[j], vr), load(w + 16 * j, all), load(b + 16 * j, all)));
  }
  for (int j = 0; j < 4; ++j) {
    if (!c) {
      store(out + 16 * j, all, v[j]);
      continue;
    }
    const __m512 p1 = rounded<E>(mul(v[j], load(c + 16 * j, all)));
    const __m512 p2 = rounded<E>(mul(v[j ^ 1], load(s + 16 * j, all)));
    store(out + 16 * j, all, add(p1, p2));
  }
}

// Where one call's rows are.
template <typename E>
struct Rows {
  const E* x;
  int64_t xs, xt, xw, xh;  // qkv strides: sequence, token, which of q/k/v, head
  const E *cos, *sin;      // tables (null: no rope)
  int64_t cs, ct, ss, st;  // their sequence and token strides
  const QkNorm *qn, *kn;   // norms (null: none)
  const float *qw, *qb, *kw, *kb;
  E *qo, *ko;  // [S, T, H, hd]
  int64_t T, H, hd;
};

template <typename E, int HD>
AIRALIGN_FUSED_TARGET void prep_tokens(const Rows<E>& a, int64_t r0, int64_t r1) {
  for (int64_t r = r0; r < r1; ++r) {
    const int64_t si = r / a.T, ti = r % a.T;
    const E* row = a.x + si * a.xs + ti * a.xt;
    const E* c = a.cos ? a.cos + si * a.cs + ti * a.ct : nullptr;
    const E* s = a.sin ? a.sin + si * a.ss + ti * a.st : nullptr;
    for (int64_t h = 0; h < a.H; ++h) {
      const int64_t o = (r * a.H + h) * a.hd;
      if constexpr (HD == 64) {
        prep_row64<E>(row + h * a.xh, a.qn, a.qw, a.qb, c, s, a.qo + o);
        prep_row64<E>(row + a.xw + h * a.xh, a.kn, a.kw, a.kb, c, s, a.ko + o);
      } else {
        prep_row<E>(row + h * a.xh, a.qn, a.qw, a.qb, c, s, a.hd, a.qo + o);
        prep_row<E>(row + a.xw + h * a.xh, a.kn, a.kw, a.kb, c, s, a.hd, a.ko + o);
      }
    }
  }
}

template <typename E>
void prep_all(const at::Tensor& qkv, const QkNorm& qn, const QkNorm& kn, const at::Tensor& cos, const at::Tensor& sin,
              at::Tensor& q_out, at::Tensor& k_out) {
  Rows<E> a{};
  a.x = static_cast<const E*>(qkv.data_ptr());
  a.xs = qkv.stride(0), a.xt = qkv.stride(1), a.xw = qkv.stride(2), a.xh = qkv.stride(3);
  if (cos.defined()) {
    // a table of one sequence serves them all
    a.cos = static_cast<const E*>(cos.data_ptr()), a.sin = static_cast<const E*>(sin.data_ptr());
    a.cs = cos.size(0) > 1 ? cos.stride(0) : 0, a.ct = cos.stride(2);
    a.ss = sin.size(0) > 1 ? sin.stride(0) : 0, a.st = sin.stride(2);
  }
  if (qn.defined()) {
    a.qn = &qn, a.kn = &kn;
    a.qw = qn.weight.data_ptr<float>(), a.qb = qn.bias.data_ptr<float>();
    a.kw = kn.weight.data_ptr<float>(), a.kb = kn.bias.data_ptr<float>();
  }
  a.qo = static_cast<E*>(q_out.data_ptr()), a.ko = static_cast<E*>(k_out.data_ptr());
  a.T = qkv.size(1), a.H = qkv.size(3), a.hd = qkv.size(4);
  const int64_t tokens = qkv.size(0) * a.T, tasks = (tokens + kQkTokensPerTask - 1) / kQkTokensPerTask;
  intraop_parallel_for(static_cast<size_t>(tasks), [&](size_t task) {
    const int64_t r0 = static_cast<int64_t>(task) * kQkTokensPerTask, r1 = std::min(tokens, r0 + kQkTokensPerTask);
    if (a.hd == 64)
      prep_tokens<E, 64>(a, r0, r1);
    else
      prep_tokens<E, 0>(a, r0, r1);
  });
}
// Σ x and Σ (x - mean)² over a float32 row, four accumulators each (the adds' latency hidden). A lambda would not
// carry the function's target, so the two sums are one function.
template <bool Deviations>
AIRALIGN_FUSED_TARGET inline float row_sum(const float* x, int64_t C, __m512 mean) {
  __m512 acc[4] = {_mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps(), _mm512_setzero_ps()};
  for (int64_t i = 0; i < C; i += 16) {
    const __mmask16 k = lanes(C - i);
    __m512 v = _mm512_maskz_loadu_ps(k, x + i);
    if constexpr (Deviations) {
      v = _mm512_maskz_sub_ps(k, v, mean);
      v = _mm512_mul_ps(v, v);
    }
    acc[(i / 16) % 4] = _mm512_add_ps(acc[(i / 16) % 4], v);
  }
  return _mm512_reduce_add_ps(_mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3])));
}

// Rows [r0, r1) of x [rows, C]: mean, then the variance about it, then (x - mean) · rstd · w + b rounded to O.
template <typename O>
AIRALIGN_FUSED_TARGET void norm_rows(const float* x, int64_t C, const float* w, const float* b, float eps, O* out,
                                     int64_t r0, int64_t r1) {
  for (int64_t r = r0; r < r1; ++r) {
    const float* row = x + r * C;
    const float mean = row_sum<false>(row, C, _mm512_setzero_ps()) / static_cast<float>(C);
    const __m512 vmean = _mm512_set1_ps(mean);
    const float var = row_sum<true>(row, C, vmean) / static_cast<float>(C);
    const __m512 vr = _mm512_set1_ps(1.0f / std::sqrt(var + eps));
    for (int64_t i = 0; i < C; i += 16) {
      const __mmask16 k = lanes(C - i);
      const __m512 d = _mm512_sub_ps(_mm512_maskz_loadu_ps(k, row + i), vmean);
      store(out + r * C + i, k, _mm512_fmadd_ps(_mm512_mul_ps(d, vr), load(w + i, k), load(b + i, k)));
    }
  }
}
#undef AIRALIGN_FUSED_TARGET
}  // namespace fused_avx512
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
#endif

bool qk_norm_fits(const QkNorm& n, int64_t hd) {
  if (!n.defined()) return true;
  auto ok = [&](const at::Tensor& t) {
    return t.defined() && t.device().is_cpu() && t.scalar_type() == at::kFloat && t.dim() == 1 && t.size(0) == hd &&
           t.is_contiguous();
  };
  return ok(n.weight) && ok(n.bias);
}

bool qk_table_fits(const at::Tensor& t, const at::Tensor& qkv) {
  if (!t.defined()) return true;
  const int64_t S = qkv.size(0), T = qkv.size(1), hd = qkv.size(4);
  return t.device().is_cpu() && t.scalar_type() == qkv.scalar_type() && t.dim() == 4 &&
         (t.size(0) == S || t.size(0) == 1) && t.size(1) == 1 && t.size(2) == T && t.size(3) == hd &&
         t.stride(3) == 1 && !t.requires_grad();
}

bool fused_cpu_ok() {
#ifdef AIRALIGN_FUSED_X86
  static const bool cpu = fused_cpu_has_avx512();
  return cpu;
#else
  return false;
#endif
}

}  // namespace

std::string fused_passes_form(c10::ScalarType dtype) {
  if (!fused_cpu_ok()) return "";
  if (dtype == at::kFloat) return "q/k norm and RoPE (AVX-512)";
  if (dtype == at::kBFloat16) return "q/k norm and RoPE, block norms rounded to bf16 (AVX-512)";
  return "";
}

bool layer_norm_rounded_applies(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias,
                                c10::ScalarType dtype) {
  auto f32 = [](const at::Tensor& t) {
    return t.defined() && t.device().is_cpu() && t.layout() == at::kStrided && t.scalar_type() == at::kFloat &&
           t.is_contiguous() && !t.requires_grad();
  };
  return fused_cpu_ok() && dtype == at::kBFloat16 && f32(x) && x.dim() >= 1 && x.size(-1) > 0 && f32(weight) &&
         f32(bias) && weight.dim() == 1 && bias.dim() == 1 && weight.size(0) == x.size(-1) &&
         bias.size(0) == x.size(-1);
}

at::Tensor layer_norm_rounded(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias, double eps,
                              c10::ScalarType dtype) {
  if (!layer_norm_rounded_applies(x, weight, bias, dtype))
    fail(
        "layer_norm_rounded: needs a contiguous float32 CPU tensor [..., C], float32 weight and bias [C] and "
        "dtype bf16, on a CPU with AVX-512 (got {} {}, weight {}, into {})",
        fmt::format("{}", fmt::join(x.sizes().vec(), "x")), c10::toString(x.scalar_type()),
        weight.defined() ? fmt::format("{}", fmt::join(weight.sizes().vec(), "x")) : "undefined", c10::toString(dtype));
  auto out = at::empty(x.sizes(), x.options().dtype(dtype));
#ifdef AIRALIGN_FUSED_X86
  const int64_t C = x.size(-1), rows = x.numel() / C;
  constexpr int64_t kRowsPerTask = 8;
  const float* xp = x.data_ptr<float>();
  const float *w = weight.data_ptr<float>(), *b = bias.data_ptr<float>();
  auto* o = static_cast<uint16_t*>(out.data_ptr());
  intraop_parallel_for(static_cast<size_t>((rows + kRowsPerTask - 1) / kRowsPerTask), [&](size_t task) {
    const int64_t r0 = static_cast<int64_t>(task) * kRowsPerTask;
    fused_avx512::norm_rows<uint16_t>(xp, C, w, b, static_cast<float>(eps), o, r0, std::min(rows, r0 + kRowsPerTask));
  });
#endif
  return out;
}

bool qk_prep_kernel_applies(const at::Tensor& qkv, const QkNorm& q_norm, const QkNorm& k_norm, const at::Tensor& cos,
                            const at::Tensor& sin) {
#ifdef AIRALIGN_FUSED_X86
  if (!fused_cpu_ok() || !qkv.defined() || !qkv.device().is_cpu() || qkv.layout() != at::kStrided || qkv.dim() != 5 ||
      qkv.size(2) != 3 || qkv.requires_grad())
    return false;
  const auto dt = qkv.scalar_type();
  const int64_t hd = qkv.size(4);
  if ((dt != at::kFloat && dt != at::kBFloat16) || qkv.stride(4) != 1 || hd <= 0 || hd % 4 != 0 || hd > kQkMaxHeadDim)
    return false;
  if (q_norm.defined() != k_norm.defined() || cos.defined() != sin.defined()) return false;
  if (!q_norm.defined() && !cos.defined()) return false;
  return qk_norm_fits(q_norm, hd) && qk_norm_fits(k_norm, hd) && qk_table_fits(cos, qkv) && qk_table_fits(sin, qkv);
#else
  (void)qkv, (void)q_norm, (void)k_norm, (void)cos, (void)sin;
  return false;
#endif
}

QkPrepared qk_prep_kernel(const at::Tensor& qkv, const QkNorm& q_norm, const QkNorm& k_norm, const at::Tensor& cos,
                          const at::Tensor& sin) {
  if (!qk_prep_kernel_applies(qkv, q_norm, k_norm, cos, sin))
    fail(
        "qk_prep_kernel: needs a float32 or bf16 CPU tensor [S, T, 3, heads, head_dim] (head_dim a multiple of 4, at "
        "most {}, last dim contiguous), float32 norms [head_dim] and/or rope tables [S, 1, T, head_dim] of its dtype, "
        "on a CPU with AVX-512 (got {} {} on {})",
        kQkMaxHeadDim, fmt::format("{}", fmt::join(qkv.sizes().vec(), "x")), c10::toString(qkv.scalar_type()),
        qkv.device().str());
  QkPrepared out;
#ifdef AIRALIGN_FUSED_X86
  const int64_t S = qkv.size(0), T = qkv.size(1), H = qkv.size(3), hd = qkv.size(4);
  auto q = at::empty({S, T, H, hd}, qkv.options()), k = at::empty({S, T, H, hd}, qkv.options());
  if (qkv.scalar_type() == at::kFloat)
    fused_avx512::prep_all<float>(qkv, q_norm, k_norm, cos, sin, q, k);
  else
    fused_avx512::prep_all<uint16_t>(qkv, q_norm, k_norm, cos, sin, q, k);
  out.q = q.permute({0, 2, 1, 3});
  out.k = k.permute({0, 2, 1, 3});
#endif
  return out;
}

}  // namespace airalign::pi3
