// Fused softmax attention for float32 on x86-64 CPUs with AVX2 and FMA, or AVX-512 (attention_cpu.h): register-tiled
// products over packed keys and values, an exact two-pass softmax per query row, no score matrix beyond a row block.
#include "airalign/pi3/attention_cpu.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/common/runtime.h"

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

// Strides (in elements) of a [S, H, T, 64] view whose last dim is contiguous.
template <typename E>
struct View {
  const E* data;
  int64_t s, h, t;
  const E* row(int64_t si, int64_t hi, int64_t ti) const { return data + si * s + hi * h + ti * t; }
};
template <typename E>
View<E> view_of(const at::Tensor& x) {
  return {static_cast<const E*>(x.data_ptr()), x.stride(0), x.stride(1), x.stride(2)};
}

// The row of token t, or zeros past T.
template <typename E>
const E* row_or_zeros(const View<E>& x, int64_t si, int64_t hi, int64_t t, int64_t T) {
  static const E zeros[kD] = {};
  return t < T ? x.row(si, hi, t) : zeros;
}
// Keys of one (sequence, head) as panels of NR keys; values as 64 / NR panels of NR channels. Keys and values past
// T are zero. With P = 1 (float32) a key panel is [64][NR] (a key per column), a value panel [Tpad][NR]; with P = 2
// (bf16, see namespace avx512bf16) pairs run along each product's sum: a key panel is [32 channel pairs][NR][2], a
// value panel [Tpad / 2 key pairs][NR][2].
template <int P, typename E>
void pack_keys(const View<E>& k, int64_t si, int64_t hi, int64_t T, int64_t NR, E* kp) {
  static_assert(sizeof(E) * P == 4, "a key panel moves 4-byte units: one float32, or one pair of bf16");
  constexpr int64_t U = kD / P;  // units per key
  const int64_t Tpad = round_up(T, NR);
  for (int64_t t0 = 0; t0 < Tpad; t0 += NR) {
    E* panel = kp + t0 * kD;
    for (int64_t c = 0; c < NR; ++c) {
      uint32_t units[U];
      std::memcpy(units, row_or_zeros(k, si, hi, t0 + c, T), sizeof units);
      for (int64_t u = 0; u < U; ++u) std::memcpy(panel + (u * NR + c) * P, &units[u], 4);
    }
  }
}
template <int P, typename E>
void pack_values(const View<E>& v, int64_t si, int64_t hi, int64_t T, int64_t NR, E* vp) {
  const int64_t Tpad = round_up(T, NR);
  for (int64_t t = 0; t < Tpad; t += P) {
    const E* rows[P];
    for (int p = 0; p < P; ++p) rows[p] = row_or_zeros(v, si, hi, t + p, T);
    for (int64_t jp = 0; jp < kD / NR; ++jp) {
      E* dst = vp + jp * NR * Tpad + t * NR;  // t is a multiple of P: units (t / P, c) start at t · NR
      for (int64_t c = 0; c < NR; ++c)
        for (int p = 0; p < P; ++p) dst[c * P + p] = rows[p][jp * NR + c];
    }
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

// bf16 inputs on a CPU with avx512_bf16: both products on its bf16 dot products (vdpbf16ps: each float32 lane adds
// the products of one pair of bf16 values, exactly, to its sum), the softmax in float32 as in the float32 kernel.
// The weights are rounded to bf16 for their product with the values (as a bf16 product takes them: libtorch 2.x's
// own fused CPU kernel does the same) and their sum is taken over the rounded weights, so each output is a convex
// combination of values, rounded to bf16 once at the end. Pairs run along the sum: key panels hold, per pair of
// head channels, 32 keys × 2 channels; value panels, per pair of keys, 32 channels × 2 keys.
namespace avx512bf16 {
#define AIRALIGN_TARGET __attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16")))
using avx512::Isa;
using Bf16 = uint16_t;
constexpr int64_t kNR = 2 * Isa::kLanes;  // keys of a score tile, channels of a value tile
// rows of its register tiles: 24 accumulators of AVX-512's 32 registers (12 rows ran about 5 % faster than 6 here)
constexpr int64_t kMR16 = 12;
static_assert(kRowBlock % kMR16 == 0);

AIRALIGN_TARGET inline __m512bh as_bh(__m512i x) {
  return (__m512bh)x;
}
// Two bf16 values at p (any alignment), repeated in every 32-bit lane.
AIRALIGN_TARGET inline __m512bh pair_at(const Bf16* p) {
  uint32_t two;
  std::memcpy(&two, p, sizeof two);
  return as_bh(_mm512_set1_epi32(static_cast<int>(two)));
}
AIRALIGN_TARGET inline __m512bh load_bh(const Bf16* p) {
  return as_bh(_mm512_load_si512(p));
}

// acc[r][h] = Σ_k a_r[k] · panel[k][16h .. 16h + 16) over k < K (even), for MR rows a_r = a + r · a_stride, with the
// panel laid out as [K / 2 pairs][kNR columns][2]: both products are this with their pairs along the sum.
template <int MR>
AIRALIGN_TARGET inline void pair_products(const Bf16* a, int64_t a_stride, const Bf16* panel, int64_t K,
                                          Isa::V (&acc)[MR][2]) {
  for (int r = 0; r < MR; ++r) acc[r][0] = acc[r][1] = Isa::zero();
  for (int64_t k = 0; k < K; k += 2) {
    const __m512bh b0 = load_bh(panel + k * kNR), b1 = load_bh(panel + k * kNR + 2 * Isa::kLanes);
    for (int r = 0; r < MR; ++r) {
      const __m512bh x = pair_at(a + r * a_stride + k);
      acc[r][0] = _mm512_dpbf16_ps(acc[r][0], x, b0);
      acc[r][1] = _mm512_dpbf16_ps(acc[r][1], x, b1);
    }
  }
}

// s[r][0..kNR) = q_r · (the panel's kNR keys), for MR query rows; the panel is [32 channel pairs][kNR keys][2].
template <int MR>
AIRALIGN_TARGET void score_tile(const Bf16* q, int64_t q_stride, const Bf16* panel, float* s, int64_t s_stride) {
  Isa::V acc[MR][2];
  pair_products<MR>(q, q_stride, panel, kD, acc);
  for (int r = 0; r < MR; ++r) {
    Isa::storeu(s + r * s_stride, acc[r][0]);
    Isa::storeu(s + r * s_stride + Isa::kLanes, acc[r][1]);
  }
}

AIRALIGN_TARGET inline void store_bf16(Bf16* o, Isa::V x) {
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(o), (__m256i)_mm512_cvtneps_pbh(x));
}

// o[r][0..kNR) = bf16(inv[r] · Σ_t p[r][t] · v[t][0..kNR)), for MR rows of bf16 weights over Tpad keys; the panel is
// [Tpad / 2 key pairs][kNR channels][2].
template <int MR>
AIRALIGN_TARGET void value_tile(const Bf16* p, int64_t p_stride, const Bf16* panel, int64_t Tpad, const float* inv,
                                Bf16* o, int64_t o_stride) {
  Isa::V acc[MR][2];
  pair_products<MR>(p, p_stride, panel, Tpad, acc);
  for (int r = 0; r < MR; ++r) {
    const Isa::V w = Isa::set1(inv[r]);
    store_bf16(o + r * o_stride, Isa::mul(acc[r][0], w));
    store_bf16(o + r * o_stride + Isa::kLanes, Isa::mul(acc[r][1], w));
  }
}

template <int MR>
AIRALIGN_TARGET void score_tiles(int64_t rows_left, const Bf16* q, int64_t q_stride, const Bf16* panel, float* s,
                                 int64_t s_stride) {
  if constexpr (MR > 1) {
    if (rows_left < MR) return score_tiles<MR - 1>(rows_left, q, q_stride, panel, s, s_stride);
  }
  score_tile<MR>(q, q_stride, panel, s, s_stride);
}
template <int MR>
AIRALIGN_TARGET void value_tiles(int64_t rows_left, const Bf16* p, int64_t p_stride, const Bf16* panel, int64_t Tpad,
                                 const float* inv, Bf16* o, int64_t o_stride) {
  if constexpr (MR > 1) {
    if (rows_left < MR) return value_tiles<MR - 1>(rows_left, p, p_stride, panel, Tpad, inv, o, o_stride);
  }
  value_tile<MR>(p, p_stride, panel, Tpad, inv, o, o_stride);
}

// 2^x: x = n + f with n integral and |f| <= 1/2, 2^f by its Taylor polynomial of degree 5 (relative error below
// 2.5e-6, small against the weights' rounding to bf16, 2^-9), times 2^n by vscalefps (0 for n below -149).
AIRALIGN_TARGET inline Isa::V exp2_approx(Isa::V x) {
  const Isa::V n = Isa::round(x), f = _mm512_sub_ps(x, n);
  Isa::V p = Isa::set1(1.3333558146e-3f);             // ln2^5 / 5!
  p = Isa::fmadd(p, f, Isa::set1(9.6181291076e-3f));  // ln2^4 / 4!
  p = Isa::fmadd(p, f, Isa::set1(5.5504108665e-2f));  // ln2^3 / 3!
  p = Isa::fmadd(p, f, Isa::set1(2.4022650696e-1f));  // ln2^2 / 2
  p = Isa::fmadd(p, f, Isa::set1(6.9314718056e-1f));  // ln2
  p = Isa::fmadd(p, f, Isa::set1(1.0f));
  return _mm512_scalef_ps(p, n);
}

// Stores 16 weights rounded to bf16 at w and adds the rounded ones to sum.
AIRALIGN_TARGET inline void store_weights(Bf16* w, Isa::V& sum, Isa::V e) {
  const __m256bh b = _mm512_cvtneps_pbh(e);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(w), (__m256i)b);
  // the rounded weights back in float32 (a bf16 is the top half of a float32)
  sum = Isa::add(sum, _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32((__m256i)b), 16)));
}

// One row of float32 scores s[0..Tpad) (those from T on are padding) becomes bf16 weights w[0..Tpad) =
// bf16(exp((s - max) · scale)) for t < T and zero after; returns 1 / the sum of the rounded weights.
AIRALIGN_TARGET float softmax_row(const float* s, Bf16* w, int64_t T, int64_t Tpad, float scale) {
  const int64_t full = T / Isa::kLanes * Isa::kLanes;  // vectors of real keys only; then one partial, then padding
  const auto tail = static_cast<__mmask16>((1u << (T - full)) - 1);
  Isa::V mv = Isa::set1(-INFINITY);
  for (int64_t t = 0; t < full; t += Isa::kLanes) mv = Isa::max(mv, Isa::loadu(s + t));
  if (tail != 0) mv = _mm512_mask_max_ps(mv, tail, mv, Isa::loadu(s + full));
  const float m = _mm512_reduce_max_ps(mv);
  // exp((s - m) · scale) = 2^((s - m) · scale · log2 e)
  const float c = scale * 1.44269504088896341f;
  const Isa::V cv = Isa::set1(c), mc = Isa::set1(m * c);
  Isa::V sum = Isa::zero();
  for (int64_t t = 0; t < full; t += Isa::kLanes)
    store_weights(w + t, sum, exp2_approx(Isa::fmsub(Isa::loadu(s + t), cv, mc)));
  int64_t t = full;
  if (tail != 0) {
    store_weights(w + t, sum, _mm512_maskz_mov_ps(tail, exp2_approx(Isa::fmsub(Isa::loadu(s + t), cv, mc))));
    t += Isa::kLanes;
  }
  std::fill(w + t, w + Tpad, Bf16{0});
  alignas(64) float lanes[Isa::kLanes];
  Isa::store(lanes, sum);
  double total = 0.0;
  for (float x : lanes) total += x;
  return static_cast<float>(1.0 / total);
}

// One task, as the float32 kernel's attend_rows; weights holds kRowBlock × Tpad bf16 values, out is bf16.
AIRALIGN_TARGET void attend_rows(const Bf16* q0, int64_t q_t, int64_t n, int64_t T, const Bf16* kp, const Bf16* vp,
                                 float scale, float* scores, Bf16* weights, Bf16* out, int64_t out_t) {
  const int64_t Tpad = round_up(T, kNR);
  for (int64_t t0 = 0; t0 < Tpad; t0 += kNR)
    for (int64_t r = 0; r < n; r += kMR16)
      score_tiles<kMR16>(n - r, q0 + r * q_t, q_t, kp + t0 * kD, scores + r * Tpad + t0, Tpad);
  float inv[kRowBlock];
  for (int64_t r = 0; r < n; ++r) inv[r] = softmax_row(scores + r * Tpad, weights + r * Tpad, T, Tpad, scale);
  for (int64_t j = 0; j < kD; j += kNR)
    for (int64_t r = 0; r < n; r += kMR16)
      value_tiles<kMR16>(n - r, weights + r * Tpad, Tpad, vp + j * Tpad, Tpad, inv + r, out + r * out_t + j, out_t);
}
#undef AIRALIGN_TARGET
}  // namespace avx512bf16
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
    case AttentionIsa::kAvx512Bf16:
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
             __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bf16");
    default:
      return false;
  }
}
#else
bool cpu_has(AttentionIsa) {
  return false;
}
#endif

#ifdef AIRALIGN_ATTENTION_X86
// The kernel for elements E (pairs of P along the sums, as pack_keys lays them out) with panels NR wide: packs the
// keys and values of each (sequence, head), then runs attend(q0, q_t, n, T, kp, vp, o0, out_t) on each task of
// kRowBlock query rows. Returns the [S, H, T, 64] view of its output in [S, T, H, 64] memory, so that the heads'
// merge that follows is free. libtorch's own at::parallel_for runs serially in a file built without OpenMP, so
// intraop_parallel_for (common/runtime.h) hands the tasks to libtorch's threads: its OpenMP team where it has one.
template <typename E, int P, typename Attend>
at::Tensor drive(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, int64_t NR, const Attend& attend) {
  const int64_t S = q.size(0), H = q.size(1), T = q.size(2), Tpad = round_up(T, NR);
  const int64_t blocks = (T + kRowBlock - 1) / kRowBlock;
  const auto qv = view_of<E>(q), kv = view_of<E>(k), vv = view_of<E>(v);
  auto out = at::empty({S, T, H, kD}, q.options());
  auto* o = static_cast<E*>(out.data_ptr());
  auto packed = at::empty({2, S * H, Tpad * kD}, q.options());  // 64-byte aligned; each panel a multiple of 64 bytes
  auto* kp = static_cast<E*>(packed[0].data_ptr());
  auto* vp = static_cast<E*>(packed[1].data_ptr());
  intraop_parallel_for(static_cast<size_t>(S * H), [&](size_t sh) {
    const auto i = static_cast<int64_t>(sh);
    pack_keys<P>(kv, i / H, i % H, T, NR, kp + i * Tpad * kD);
    pack_values<P>(vv, i / H, i % H, T, NR, vp + i * Tpad * kD);
  });
  intraop_parallel_for(static_cast<size_t>(S * H * blocks), [&](size_t task) {
    const auto t = static_cast<int64_t>(task);
    const int64_t sh = t / blocks, i0 = t % blocks * kRowBlock, si = sh / H, hi = sh % H;
    attend(qv.row(si, hi, i0), qv.t, std::min(kRowBlock, T - i0), T, kp + sh * Tpad * kD, vp + sh * Tpad * kD,
           o + ((si * T + i0) * H + hi) * kD, H * kD);
  });
  return out.permute({0, 2, 1, 3});
}
#endif

}  // namespace

AttentionIsa attention_kernel_best_isa() {
  static const AttentionIsa best = cpu_has(AttentionIsa::kAvx512Bf16) ? AttentionIsa::kAvx512Bf16
                                   : cpu_has(AttentionIsa::kAvx512)   ? AttentionIsa::kAvx512
                                   : cpu_has(AttentionIsa::kAvx2)     ? AttentionIsa::kAvx2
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
    case AttentionIsa::kAvx512Bf16:
      return "AVX-512 BF16";
    default:
      return "none";
  }
}

std::string attention_kernel_form(c10::ScalarType dtype) {
  const AttentionIsa best = attention_kernel_best_isa();
  if (best == AttentionIsa::kNone) return "";
  const char* floats = attention_isa_name(best == AttentionIsa::kAvx512Bf16 ? AttentionIsa::kAvx512 : best);
  if (dtype == at::kFloat) return floats;
  if (dtype == at::kBFloat16 && best == AttentionIsa::kAvx512Bf16) return attention_isa_name(best);
  if (dtype == at::kBFloat16 || dtype == at::kHalf) return std::string(floats) + ", on float32 copies";
  return "";
}

bool attention_kernel_applies(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, bool float32_copies) {
  auto fits = [&](const at::Tensor& x) {
    if (!x.device().is_cpu() || x.layout() != at::kStrided || x.dim() != 4 || x.size(3) != kD) return false;
    const auto t = x.scalar_type();
    const bool native =
        t == at::kFloat || (t == at::kBFloat16 && attention_kernel_best_isa() == AttentionIsa::kAvx512Bf16);
    const bool dtype_ok =
        float32_copies ? (t == at::kFloat || t == at::kBFloat16 || t == at::kHalf) : native && x.stride(3) == 1;
    return dtype_ok && x.sizes() == q.sizes() && !x.requires_grad();
  };
  return attention_kernel_best_isa() != AttentionIsa::kNone && fits(q) && fits(k) && fits(v) && q.size(2) > 0;
}

at::Tensor attention_kernel(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, AttentionIsa isa) {
  if (isa == AttentionIsa::kNone) isa = attention_kernel_best_isa();
  const bool bf16 = q.scalar_type() == at::kBFloat16;
  if (!attention_kernel_applies(q, k, v) || !attention_kernel_supported(isa) ||
      (bf16 && isa != AttentionIsa::kAvx512Bf16))
    fail(
        "attention_kernel: needs float32 CPU tensors [S, heads, T, {}] of one shape, last dim contiguous, on a CPU "
        "with {}, or bf16 ones on a CPU with AVX-512 BF16 (got {} {} on {})",
        kD, isa == AttentionIsa::kNone ? "AVX2 and FMA" : attention_isa_name(isa),
        fmt::format("{}", fmt::join(q.sizes().vec(), "x")), c10::toString(q.scalar_type()), q.device().str());
#ifdef AIRALIGN_ATTENTION_X86
  const auto scale = static_cast<float>(1.0 / std::sqrt(static_cast<double>(kD)));
  if (bf16)
    return drive<uint16_t, 2>(q, k, v, avx512bf16::kNR,
                              [scale](const uint16_t* q0, int64_t q_t, int64_t n, int64_t T, const uint16_t* kp,
                                      const uint16_t* vp, uint16_t* o0, int64_t out_t) {
                                const int64_t Tpad = round_up(T, avx512bf16::kNR);
                                thread_local std::vector<float> scores;
                                thread_local std::vector<uint16_t> weights;
                                scores.resize(static_cast<size_t>(kRowBlock * Tpad));
                                weights.resize(static_cast<size_t>(kRowBlock * Tpad));
                                avx512bf16::attend_rows(q0, q_t, n, T, kp, vp, scale, scores.data(), weights.data(), o0,
                                                        out_t);
                              });
  const bool wide = isa == AttentionIsa::kAvx512 || isa == AttentionIsa::kAvx512Bf16;
  const int64_t NR = wide ? avx512::kNR : avx2::kNR;
  return drive<float, 1>(q, k, v, NR,
                         [scale, wide, NR](const float* q0, int64_t q_t, int64_t n, int64_t T, const float* kp,
                                           const float* vp, float* o0, int64_t out_t) {
                           thread_local std::vector<float> scores;
                           scores.resize(static_cast<size_t>(kRowBlock * round_up(T, NR)));
                           if (wide)
                             avx512::attend_rows(q0, q_t, n, T, kp, vp, scale, scores.data(), o0, out_t);
                           else
                             avx2::attend_rows(q0, q_t, n, T, kp, vp, scale, scores.data(), o0, out_t);
                         });
#else
  return {};
#endif
}

at::Tensor attention_kernel_on_float32_copies(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  if (!attention_kernel_applies(q, k, v, /*float32_copies=*/true))
    fail(
        "attention_kernel_on_float32_copies: needs bf16, f16 or float32 CPU tensors [S, heads, T, {}] of one shape "
        "on a CPU with AVX2 and FMA (got {} {} on {})",
        kD, fmt::format("{}", fmt::join(q.sizes().vec(), "x")), c10::toString(q.scalar_type()), q.device().str());
  auto f32 = [](const at::Tensor& x) { return x.to(at::kFloat); };
  return attention_kernel(f32(q), f32(k), f32(v)).to(q.scalar_type());
}

}  // namespace airalign::pi3
