// bf16 over the full depth of π³: the published architecture (24 encoder + 36 decoder + 3 x 5 transformer-decoder
// blocks, 959M parameters) with seeded random weights in the real layout, run in f32 and in bf16 (trunk matmuls in
// bf16, residual stream, norms and heads in f32: pi3/model.h Precision) on the same two views, on the test device.
// The tolerances are what bf16 reaches here, measured, with a margin; docs/pi3.md §5 states them.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/version.h>

#include <iostream>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/config.h"
#include "airalign/pi3/attention_cpu.h"
#include "airalign/pi3/layers.h"
#include "airalign/pi3/model.h"
#include "test_util.h"

namespace airalign::pi3 {
namespace {

// Relative L2 error ||a - ref|| / ||ref||, in float64 on the CPU.
double rel_l2(const at::Tensor& a, const at::Tensor& ref) {
  auto x = a.to(at::kCPU, at::kDouble), r = ref.to(at::kCPU, at::kDouble);
  return (x - r).norm().item<double>() / std::max(1e-30, r.norm().item<double>());
}

// Two smooth, different views (the fixture's image formula) at 112 x 112: 8 x 8 patches.
at::Tensor two_views() {
  auto h = at::arange(112, at::kDouble).view({1, 1, 112, 1});
  auto w = at::arange(112, at::kDouble).view({1, 1, 1, 112});
  auto c = at::arange(3, at::kDouble).view({1, 3, 1, 1});
  std::vector<at::Tensor> views;
  for (int n = 0; n < 2; ++n)
    views.push_back((0.5 + 0.45 * at::sin(0.31 * h * (1 + 0.1 * c) + 0.17 * w + 1.7 * c + 0.9 * n) *
                               at::cos(0.05 * (h - w) + 0.4 * n))
                        .clamp(0, 1));
  return at::cat(views, 0).unsqueeze(0).to(at::kFloat);  // [1, 2, 3, 112, 112]
}

TEST(Pi3Precision, Bf16OverTheFullDepthStaysWithinItsMeasuredTolerances) {
  if (AIRALIGN_SANITIZED) GTEST_SKIP() << "a 959M-parameter model under ASan: the normal builds run this test";
  Pi3 m(Pi3Config::full());
  init_random_weights(*m, 11);
  const auto dev = test::device();
  const auto imgs = two_views().to(dev);
  at::NoGradGuard ng;
  m->set_precision(Precision::make(at::kFloat, dev));
  Taps f32;
  m->forward(imgs, &f32);
  m->set_precision(Precision::make(at::kBFloat16, dev));
  Taps bf;
  m->forward(imgs, &bf);
  // Two paths, two sets of bounds (relative L2 against the f32 run), docs/pi3.md §5:
  // - bf16 products that accumulate in f32: hardware bf16 (a CPU with AMX/avx512_bf16, a GPU) and libtorch 2.x's
  //   emulation on any CPU. Measured on an Intel Xeon with AMX (seeds 3, 5 and 11, libtorch 1.13 and 2.11 alike):
  //   encoder output 5.2e-3..5.4e-3, decoder output 6.2e-3..6.8e-3, c_v (cam_more_mlps) 5.9e-3..6.5e-3, p_v
  //   (point_dec_patch_mean) 5.6e-3..7.1e-3, poses 3.3e-3..6.1e-3, local points 1.10e-2..1.17e-2, conf
  //   7.6e-3..8.4e-3; on an AMD EPYC without AVX-512 with libtorch 2.11 (seed 11): 5.3e-3, 6.5e-3, 6.2e-3, 6.3e-3,
  //   5.3e-3, 1.09e-2, 7.6e-3. On a CPU since qkv and fc1 add their bias after the product in bf16 (layers.h
  //   BiasForm; the Zen 5 EPYC, libtorch 1.13, seeds 3, 5, 11): 5.5e-3..5.8e-3, 6.8e-3..7.5e-3, 7.0e-3..7.1e-3,
  //   6.4e-3..7.8e-3, 3.1e-3..8.0e-3, 1.16e-2..1.28e-2, 8.2e-3..9.0e-3. Bounds 1.5-1.75x the worst seen.
  // - libtorch 1.13's emulated bf16 products on a CPU without native bf16, which lose more (AMD EPYC without
  //   AVX-512, seed 11): 2.64e-2, 2.13e-2, 1.31e-2, 1.20e-2, 1.00e-2, 3.05e-2, 1.92e-2. Bounds 2x those.
  // Random weights, not the trained checkpoint: its activations may spread otherwise.
  struct Bound {
    const char* tap;
    double rel;
  };
  const bool f32_accumulation = dev.is_cuda() || TORCH_VERSION_MAJOR >= 2 || cpu_info().native_bf16;
  const std::vector<Bound> bounds = f32_accumulation ? std::vector<Bound>{{"enc_patch_tokens", 9e-3},
                                                                          {"dec_out", 1.2e-2},
                                                                          {"cam_more_mlps", 1.1e-2},
                                                                          {"point_dec_patch_mean", 1.2e-2},
                                                                          {"camera_poses", 1.4e-2},
                                                                          {"local_points", 2e-2},
                                                                          {"conf", 1.5e-2}}
                                                     : std::vector<Bound>{{"enc_patch_tokens", 5.3e-2},
                                                                          {"dec_out", 4.3e-2},
                                                                          {"cam_more_mlps", 2.6e-2},
                                                                          {"point_dec_patch_mean", 2.4e-2},
                                                                          {"camera_poses", 2e-2},
                                                                          {"local_points", 6.1e-2},
                                                                          {"conf", 3.8e-2}};
  std::cout << "bf16 path: " << (f32_accumulation ? "f32 accumulation" : "libtorch 1.13 emulation") << "\n";
  for (const auto& b : bounds) {
    ASSERT_TRUE(f32.count(b.tap) && bf.count(b.tap)) << b.tap;
    const double e = rel_l2(bf.at(b.tap), f32.at(b.tap));
    std::cout << "bf16 vs f32 over the full depth on " << dev.str() << ": " << b.tap << " relative L2 " << e
              << " (bound " << b.rel << ")\n";
    EXPECT_LE(e, b.rel) << b.tap;
    EXPECT_GT(e, 0.0) << b.tap << ": bf16 gave f32's numbers, so it did not run in bf16";
  }
  // and the heads really run in f32 under bf16 (the reference forces them to f32)
  EXPECT_EQ(bf.at("cam_more_mlps").scalar_type(), at::kFloat);
}

// Where a Linear adds its bias (layers.h BiasForm). On the CPU in bf16 an AfterProduct Linear (the blocks' qkv and
// fc1) rounds the plain product to bf16 and then adds the bias; everywhere else, and every InProduct Linear, is
// at::linear. Each is also held to the float64 result: bf16 has a unit roundoff of u = 2^-8 and the product sums K
// terms in float32, so one rounding of product + bias is within u |e| + K 2^-24 Σ|x w| of it, and the after-product
// form, rounded twice, within u (|e - b| + |e|)(1 + 2u) + K 2^-24 Σ|x w| (e the exact result, b the bias).
TEST(Pi3Linear, TheBiasGoesWhereItsFormSays) {
  const int64_t K = 320, N = 96;
  at::manual_seed(17);
  // rows as a block gives them: [S, T, K], one of them a strided view; a bias of the product's size
  const auto x64 = at::randn({2, 37, K}, at::kDouble);
  const auto w64 = at::randn({N, K}, at::kDouble) / std::sqrt(double(K));
  const auto b64 = at::randn({N}, at::kDouble);
  for (const auto form : {BiasForm::InProduct, BiasForm::AfterProduct}) {
    for (const auto dt : {at::kFloat, at::kBFloat16}) {
      Linear lin(K, N, true, form);
      lin->weight = w64.to(dt);
      lin->bias = b64.to(dt);
      const auto x = x64.to(dt);
      const auto y = lin->forward(x);
      const bool after = form == BiasForm::AfterProduct && dt == at::kBFloat16;
      EXPECT_EQ(bias_after_product_applies(x), dt == at::kBFloat16);
      const std::string what = std::string(c10::toString(dt)) + (form == BiasForm::AfterProduct ? ", after" : ", in");
      ASSERT_EQ(y.sizes(), (std::vector<int64_t>{2, 37, N})) << what;
      ASSERT_EQ(y.scalar_type(), dt) << what;
      // the form that ran, bit for bit
      const auto expect =
          after ? at::matmul(x, lin->weight.t()).add_(lin->bias) : at::linear(x, lin->weight, lin->bias);
      EXPECT_TRUE(at::equal(y, expect)) << what;
      // a strided input (every other row of a wider tensor): after the product, the contiguous input's numbers
      // (at::linear takes another path for it, which libtorch 1.13 runs in bf16 far outside one rounding's bound;
      // in π³ only the heads, which run in float32, get strided inputs)
      const auto wide = at::cat({x.unsqueeze(2), x.unsqueeze(2)}, 2).reshape({2, 74, K}).slice(1, 0, 74, 2);
      ASSERT_FALSE(wide.is_contiguous());
      const auto y_wide = lin->forward(wide);
      if (after) {
        EXPECT_TRUE(at::equal(y_wide, y)) << what;
      }
      // and the error of each against float64 stays within its rounding bound
      const auto xd = x.to(at::kDouble), wd = lin->weight.to(at::kDouble), bd = lin->bias.to(at::kDouble);
      const auto e = at::matmul(xd, wd.t()) + bd;
      const auto sum_abs = at::matmul(xd.abs(), wd.abs().t());
      const double u = dt == at::kBFloat16 ? std::ldexp(1.0, -8) : std::ldexp(1.0, -24);
      const auto bound = (after ? u * ((e - bd).abs() + e.abs()) * (1 + 2 * u) : u * e.abs()) +
                         double(K) * std::ldexp(1.0, -24) * sum_abs + 1e-30;
      const auto ratio = ((y.to(at::kDouble) - e).abs() / bound).max().item<double>();
      EXPECT_LE(ratio, 1.0) << what;
      if (after || dt == at::kFloat) {
        EXPECT_LE(((y_wide.to(at::kDouble) - e).abs() / bound).max().item<double>(), 1.0) << what << ", strided";
      }
      std::cout << what << ": largest error " << ratio << " of its bound\n";
    }
  }
}

// The query-blocked attention (libtorch 1.13's path in every dtype) against the plain form that makes the whole
// T x T score matrix: T = 300 leaves a partial last block for every block size tried, and the scores are spread
// (q scaled by 3) so that the softmax is far from uniform. Both forms are held to the float64 plain result: the
// blocked one may differ from the plain one only by the order of its sums, so its error is at most twice the plain
// form's own (plus a floor at that dtype's rounding: f64 1e-13, f32 1e-6, bf16 1e-3), and the two agree to f64
// 1e-12, f32 2e-5, bf16 2e-2 absolute on outputs of magnitude about 1 (bf16 scores and products round to 8 bits).
TEST(Pi3Attention, BlockedAgreesWithThePlainScoreMatrix) {
  const auto dev = test::device();
  at::manual_seed(5);
  auto make = [&](double s) { return (s * at::randn({2, 4, 300, 64}, at::kDouble)).to(dev); };
  const auto q = make(3.0), k = make(1.0), v = make(1.0);
  const auto ref = attention_plain(q, k, v);
  {  // the plain form itself is softmax attention: checked in float64 against the formula
    auto p = at::softmax(at::matmul(q, k.transpose(-2, -1)) / 8.0, -1);
    EXPECT_LE((ref - at::matmul(p, v)).abs().max().item<double>(), 1e-12);
  }
  struct Case {
    c10::ScalarType dtype;
    double tol, floor;
  };
  const std::vector<Case> cases = {{at::kDouble, 1e-12, 1e-13}, {at::kFloat, 2e-5, 1e-6}, {at::kBFloat16, 2e-2, 1e-3}};
  auto err = [&](const at::Tensor& t) { return (t.to(at::kDouble) - ref).abs().max().item<double>(); };
  for (const auto& c : cases) {
    const auto qc = q.to(c.dtype), kc = k.to(c.dtype), vc = v.to(c.dtype);
    const auto plain = attention_plain(qc, kc, vc);
    const double e_plain = err(plain);
    for (int64_t rows : {1, 7, 64, 100, 299, 300, 1000}) {
      const auto blocked = attention_blocked(qc, kc, vc, rows);
      const std::string what = std::string("dtype ") + c10::toString(c.dtype) + ", rows " + std::to_string(rows);
      EXPECT_LE((blocked.to(at::kDouble) - plain.to(at::kDouble)).abs().max().item<double>(), c.tol) << what;
      EXPECT_LE(err(blocked), 2 * e_plain + c.floor) << what << " (plain form's error " << e_plain << ")";
    }
    // and what the model calls (fused scaled_dot_product_attention on 2.x, blocked on 1.13); in bf16 the fused
    // kernel keeps its scores in float32 where the plain form rounds them to bf16, hence the wider bound there
    const double tol = c.dtype == at::kBFloat16 ? 6e-2 : c.tol;
    const double d = (attention(qc, kc, vc).to(at::kDouble) - plain.to(at::kDouble)).abs().max().item<double>();
    EXPECT_LE(d, tol) << "attention(), dtype " << c10::toString(c.dtype);
    std::cout << c10::toString(c.dtype) << ": plain form's error " << e_plain << ", attention() vs plain " << d << "\n";
  }
  EXPECT_THROW(attention_blocked(q, k, v, 0), Error);
  // the 1.13 path's block heights (72 MiB of f32 scores): a pair's global attention at 448, 8 views, a pair's
  // frame attention, and a batch so large that the least height applies
  EXPECT_EQ(attention_block_rows(1, 16, 2058), 512);
  EXPECT_EQ(attention_block_rows(1, 16, 8232), 128);
  EXPECT_EQ(attention_block_rows(2, 16, 1029), 512);
  EXPECT_EQ(attention_block_rows(128, 16, 1029), 64);
}

// airalign's fused float32 kernel (attention_cpu.h) against the float64 plain form, on the CPU. Token counts that
// leave partial register tiles and row blocks (T = 1, 5, 17, 300: not multiples of 16 or 24) and q, k, v taken as
// strided views of one [S, T, 3, heads, 64] tensor, as the model's qkv projection gives them. Its error may be at
// most twice the float32 plain form's plus 1e-6 (the order of sums, a polynomial exp of about 1 ulp), and the two
// agree to 2e-5, as the blocked form must.
TEST(Pi3Attention, KernelAgreesWithThePlainScoreMatrix) {
  if (!attention_kernel_supported()) GTEST_SKIP() << "this build or CPU has no AVX2 and FMA: the kernel is not used";
  at::manual_seed(6);
  for (int64_t T : {1, 5, 17, 300}) {
    auto qkv = at::randn({2, T, 3, 4, 64}, at::kDouble);
    qkv.select(2, 0).mul_(3.0);                   // spread scores: a softmax far from uniform
    const auto p = qkv.permute({2, 0, 3, 1, 4});  // [3, S, heads, T, 64]
    const auto ref = attention_plain(p[0], p[1], p[2]);
    const auto p32 = qkv.to(at::kFloat).permute({2, 0, 3, 1, 4});
    const auto q = p32[0], k = p32[1], v = p32[2];
    ASSERT_TRUE(attention_kernel_applies(q, k, v));
    const auto plain = attention_plain(q.contiguous(), k.contiguous(), v.contiguous());
    const double e_plain = (plain.to(at::kDouble) - ref).abs().max().item<double>();
    for (auto isa : {AttentionIsa::kAvx2, AttentionIsa::kAvx512}) {  // each instruction set this CPU has
      if (!attention_kernel_supported(isa)) continue;
      const std::string what = std::string(attention_isa_name(isa)) + ", T " + std::to_string(T);
      const auto out = attention_kernel(q, k, v, isa);
      ASSERT_EQ(out.sizes(), q.sizes()) << what;
      const double e_kernel = (out.to(at::kDouble) - ref).abs().max().item<double>();
      EXPECT_LE(e_kernel, 2 * e_plain + 1e-6) << what << " (plain form's error " << e_plain << ")";
      EXPECT_LE((out - plain).abs().max().item<double>(), 2e-5) << what;
      EXPECT_TRUE(out.transpose(1, 2).is_contiguous()) << what << ": the heads' merge after it should be free";
      std::cout << what << ": kernel's error " << e_kernel << ", plain f32 form's " << e_plain << "\n";
    }
  }
  {  // bf16 through float32 copies (what attention() runs on a CPU without avx512_bf16): on bf16 inputs its error
     // is the output's rounding to bf16 (at most 2^-8 of each value, + 1e-5 for the float32 sums), which the bf16
     // plain form (scores and weights rounded too) does not meet
    auto qkv = at::randn({2, 300, 3, 4, 64}, at::kDouble);
    qkv.select(2, 0).mul_(3.0);
    qkv = qkv.to(at::kBFloat16).to(at::kDouble);  // inputs that bf16 holds exactly
    const auto p = qkv.permute({2, 0, 3, 1, 4});
    const auto ref = attention_plain(p[0], p[1], p[2]);
    const auto pb = qkv.to(at::kBFloat16).permute({2, 0, 3, 1, 4});
    ASSERT_TRUE(attention_kernel_applies(pb[0], pb[1], pb[2], /*float32_copies=*/true));
    auto excess = [&](const at::Tensor& out) {  // error beyond 2^-8 of each value
      return ((out.to(at::kDouble) - ref).abs() - ref.abs() / 256.0).max().item<double>();
    };
    const auto copies = attention_kernel_on_float32_copies(pb[0], pb[1], pb[2]);
    ASSERT_EQ(copies.scalar_type(), at::kBFloat16);
    const double e = excess(copies), e_plain = excess(attention_plain(pb[0], pb[1], pb[2]));
    EXPECT_LE(e, 1e-5) << "bf16 plain form's " << e_plain;
    std::cout << "bf16 through float32 copies: error beyond 2^-8 of each value " << e << ", bf16 plain form's "
              << e_plain << "\n";
    // attention() runs the bf16 kernel where the CPU has avx512_bf16, else exactly these copies
    if (!attention_kernel_supported(AttentionIsa::kAvx512Bf16))
      EXPECT_TRUE(at::equal(attention(pb[0], pb[1], pb[2]), copies));
    else
      EXPECT_TRUE(at::equal(attention(pb[0], pb[1], pb[2]), attention_kernel(pb[0], pb[1], pb[2])));
  }
  // what it refuses: another dtype, another head dim, mismatched shapes
  const auto q = at::randn({1, 2, 8, 64});
  const bool native_bf16 = attention_kernel_supported(AttentionIsa::kAvx512Bf16);
  EXPECT_FALSE(attention_kernel_applies(q.to(at::kDouble), q.to(at::kDouble), q.to(at::kDouble)));
  EXPECT_EQ(attention_kernel_applies(q.to(at::kBFloat16), q.to(at::kBFloat16), q.to(at::kBFloat16)), native_bf16);
  EXPECT_FALSE(attention_kernel_applies(q.to(at::kHalf), q.to(at::kHalf), q.to(at::kHalf)));
  EXPECT_FALSE(attention_kernel_applies(q.to(at::kDouble), q.to(at::kDouble), q.to(at::kDouble), true));
  const auto q32 = at::randn({1, 2, 8, 32});
  EXPECT_FALSE(attention_kernel_applies(q32, q32, q32));
  EXPECT_FALSE(attention_kernel_applies(q, q, at::randn({1, 2, 9, 64})));
  const auto q3 = at::randn({2, 8, 64});  // not [S, heads, T, 64]: refused, not an error
  EXPECT_FALSE(attention_kernel_applies(q3, q3, q3));
  EXPECT_FALSE(attention_kernel_applies(q3, q3, q3, /*float32_copies=*/true));
  EXPECT_THROW(attention_kernel(q32, q32, q32), Error);
  EXPECT_THROW(attention_kernel_on_float32_copies(q.to(at::kDouble), q.to(at::kDouble), q.to(at::kDouble)), Error);
  if (!attention_kernel_supported(AttentionIsa::kAvx512)) {
    EXPECT_THROW(attention_kernel(q, q, q, AttentionIsa::kAvx512), Error);
  }
  const auto qb = q.to(at::kBFloat16);
  EXPECT_THROW(attention_kernel(qb, qb, qb, AttentionIsa::kAvx2), Error);  // bf16 takes the bf16 dot products only
  if (!native_bf16) {
    EXPECT_THROW(attention_kernel(qb, qb, qb), Error);
  }
  const AttentionIsa best = attention_kernel_best_isa();
  const std::string floats = attention_isa_name(best == AttentionIsa::kAvx512Bf16 ? AttentionIsa::kAvx512 : best);
  EXPECT_EQ(attention_backend(c10::kCPU, at::kFloat), "airalign fused kernel (" + floats + ")");
  EXPECT_EQ(attention_backend(c10::kCPU, at::kBFloat16),
            native_bf16 ? std::string("airalign fused kernel (AVX-512 BF16)")
                        : "airalign fused kernel (" + floats + ", on float32 copies)");
  EXPECT_EQ(attention_backend(c10::kCPU, at::kHalf), "airalign fused kernel (" + floats + ", on float32 copies)");
}

// The bf16 kernel on avx512_bf16's dot products against the float64 plain form of the same (bf16-exact) inputs. Its
// scores are exact sums of exact products, its softmax float32; what it adds is the weights' rounding to bf16 for
// their product with v (each weight within 2^-9 of itself, after an exp within 2.5e-6) and the output's rounding
// (within 2^-8 of the value). With weights w and output o, weights w(1 + δ), |δ| <= δmax = 2^-9 + 1e-5, give an
// output that differs from o by Σ w δ (v − o) / Σ w (1 + δ), so by at most δmax / (1 − δmax) · D,
// D = Σ w |v − o| / Σ w. Each output must stay within 2^-8 |o| + δmax / (1 − δmax) · D + 1e-5; T as in the float32
// test (partial tiles and masked lanes), plus 40.
TEST(Pi3Attention, Bf16KernelStaysWithinItsRoundingBound) {
  if (!attention_kernel_supported(AttentionIsa::kAvx512Bf16))
    GTEST_SKIP() << "this CPU has no avx512_bf16: bf16 runs the float32 kernel on copies (tested above)";
  at::manual_seed(7);
  for (int64_t T : {1, 5, 17, 40, 300}) {
    auto qkv = at::randn({2, T, 3, 4, 64}, at::kDouble);
    qkv.select(2, 0).mul_(3.0);
    qkv = qkv.to(at::kBFloat16).to(at::kDouble);
    const auto p = qkv.permute({2, 0, 3, 1, 4});
    const auto pb = qkv.to(at::kBFloat16).permute({2, 0, 3, 1, 4});
    ASSERT_TRUE(attention_kernel_applies(pb[0], pb[1], pb[2]));
    const auto out = attention_kernel(pb[0], pb[1], pb[2]);
    ASSERT_EQ(out.scalar_type(), at::kBFloat16);
    ASSERT_EQ(out.sizes(), pb[0].sizes());
    EXPECT_TRUE(out.transpose(1, 2).is_contiguous());
    const auto w = at::softmax(at::matmul(p[0], p[1].transpose(-2, -1)) / 8.0, -1);  // [S, H, T, T]
    const auto ref = at::matmul(w, p[2]);                                            // [S, H, T, 64]
    // D per output, one (sequence, head) at a time: Σ_t w[i, t] |v[t, j] − o[i, j]|
    auto D = at::empty_like(ref);
    for (int64_t s = 0; s < 2; ++s)
      for (int64_t h = 0; h < 4; ++h)
        D[s][h] = (w[s][h].unsqueeze(-1) * (p[2][s][h].unsqueeze(0) - ref[s][h].unsqueeze(1)).abs()).sum(1);
    const double dmax = 1.0 / 512 + 1e-5;
    const auto bound = ref.abs() / 256.0 + D * (dmax / (1 - dmax)) + 1e-5;
    const auto err = (out.to(at::kDouble) - ref).abs();
    const double worst = (err / bound).max().item<double>();
    EXPECT_LE(worst, 1.0) << "T " << T << ": the largest error is " << worst << " of its bound";
    // the bf16 plain form (scores and weights rounded to bf16) is far from it: the bound is not loose
    const double plain =
        ((attention_plain(pb[0], pb[1], pb[2]).to(at::kDouble) - ref).abs() / bound).max().item<double>();
    if (T == 300) {
      EXPECT_GT(plain, 1.0) << "the bf16 plain form should miss the bound";
    }
    std::cout << "bf16 kernel, T " << T << ": error at most " << worst << " of its bound (bf16 plain form: " << plain
              << "), largest " << err.max().item<double>() << "\n";
  }
}

}  // namespace
}  // namespace airalign::pi3
