// The fused element-wise passes (pi3/fused_cpu.h) against the unfused forms the blocks run without them. q/k:
// libtorch's LayerNorm in float32, the cast to the model dtype, then apply_rope; RoPE alone must give the same bits,
// and with the norm the two differ by the norm's summation order only, so each is held to a float64 reference of the
// same steps. A block's norm rounded to bf16: libtorch's layer_norm, then the cast.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <iostream>

#include "airalign/common/error.h"
#include "airalign/pi3/fused_cpu.h"
#include "airalign/pi3/layers.h"

namespace airalign::pi3 {
namespace {

struct Case {
  at::Tensor qkv;  // [S, T, 3, H, hd], a view of the projection's [S, T, 3 H hd]
  RopeTables rope;
  QkNorm qn, kn;
};

Case make_case(int64_t S, int64_t T, int64_t H, int64_t hd, c10::ScalarType dt, uint64_t seed) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  Case c;
  // an offset and a spread per channel, as a projection gives: the norm's mean and variance both matter
  auto base = at::randn({S, T, 3 * H * hd}, gen) * 1.7 + at::randn({3 * H * hd}, gen) * 0.6;
  c.qkv = base.to(dt).reshape({S, T, 3, H, hd});
  auto pos = at::randint(0, 23, {S, T, 2}, gen, at::kLong);
  c.rope = make_rope_tables(pos, hd, 100.0, dt, 23);
  c.qn = {at::randn({hd}, gen) * 0.5 + 1, at::randn({hd}, gen) * 0.1, 1e-5};
  c.kn = {at::randn({hd}, gen) * 0.5 + 1, at::randn({hd}, gen) * 0.1, 1e-5};
  return c;
}

// What Attention::forward computes without the fused pass, in the qkv's dtype or (f64) in float64.
at::Tensor unfused(const Case& c, int which, bool norm, bool rope, bool f64 = false) {
  const auto dt = f64 ? at::kDouble : c.qkv.scalar_type();
  auto x = c.qkv.select(2, which).permute({0, 2, 1, 3}).to(dt);  // [S, H, T, hd]
  const QkNorm& n = which == 0 ? c.qn : c.kn;
  if (norm) {
    const auto nt = f64 ? at::kDouble : at::kFloat;
    x = at::layer_norm(x.to(nt), {x.size(-1)}, n.weight.to(nt), n.bias.to(nt), n.eps).to(dt);
  }
  if (rope) {
    RopeTables t = c.rope;
    if (f64) t = {t.cos.to(at::kDouble), t.sin.to(at::kDouble)};
    x = apply_rope(x, t);
  }
  return x;
}

QkPrepared fused(const Case& c, bool norm, bool rope) {
  const QkNorm none;
  const at::Tensor no_table;
  return qk_prep_kernel(c.qkv, norm ? c.qn : none, norm ? c.kn : none, rope ? c.rope.cos : no_table,
                        rope ? c.rope.sin : no_table);
}

bool kernel_here() {
  Case c = make_case(1, 2, 1, 64, at::kFloat, 1);
  return qk_prep_kernel_applies(c.qkv, c.qn, c.kn, c.rope.cos, c.rope.sin);
}

TEST(Pi3QkPrep, RopeAloneGivesTheUnfusedBitsInBothDtypes) {
  if (!kernel_here()) GTEST_SKIP() << "this CPU has no AVX-512 (avx512f, bw, vl): the unfused form runs instead";
  for (auto dt : {at::kFloat, at::kBFloat16})
    for (int64_t hd : {16, 20, 64, 128}) {
      Case c = make_case(3, 37, 3, hd, dt, 10 + static_cast<uint64_t>(hd));
      auto p = fused(c, /*norm=*/false, /*rope=*/true);
      EXPECT_EQ(p.q.sizes(), (at::IntArrayRef{3, 3, 37, hd}));
      EXPECT_EQ(p.q.scalar_type(), dt);
      EXPECT_TRUE(at::equal(p.q, unfused(c, 0, false, true))) << c10::toString(dt) << " hd " << hd;
      EXPECT_TRUE(at::equal(p.k, unfused(c, 1, false, true))) << c10::toString(dt) << " hd " << hd;
    }
}

TEST(Pi3QkPrep, OneTableOfAllTokensServesTheGlobalForm) {
  // Global attention sees the S views as one sequence of S T tokens, with the per-view tables reshaped to match.
  if (!kernel_here()) GTEST_SKIP() << "no AVX-512 on this CPU";
  Case c = make_case(2, 29, 2, 64, at::kBFloat16, 5);
  Case g = c;
  g.qkv = c.qkv.reshape({1, 2 * 29, 3, 2, 64});
  g.rope = c.rope.reshaped(1, 2 * 29);
  auto p = fused(g, true, true), per_view = fused(c, true, true);
  auto as_views = [](const at::Tensor& t) { return t[0].reshape({2, 2, 29, 64}).permute({1, 0, 2, 3}); };
  EXPECT_TRUE(at::equal(as_views(p.q), per_view.q));
  EXPECT_TRUE(at::equal(as_views(p.k), per_view.k));
}

TEST(Pi3QkPrep, NormThenRopeIsAsCloseToFloat64AsTheUnfusedForm) {
  if (!kernel_here()) GTEST_SKIP() << "no AVX-512 on this CPU";
  for (auto dt : {at::kFloat, at::kBFloat16})
    for (int64_t hd : {16, 20, 64, 128})
      for (bool rope : {false, true}) {
        Case c = make_case(2, 41, 4, hd, dt, 100 + static_cast<uint64_t>(hd) + (rope ? 1 : 0));
        auto p = fused(c, /*norm=*/true, rope);
        for (int which : {0, 1}) {
          auto ref = unfused(c, which, true, rope, /*f64=*/true);
          auto mine = (which == 0 ? p.q : p.k).to(at::kDouble), theirs = unfused(c, which, true, rope).to(at::kDouble);
          const double e_mine = (mine - ref).abs().max().item<double>();
          const double e_theirs = (theirs - ref).abs().max().item<double>();
          const double same = (mine == theirs).to(at::kDouble).mean().item<double>();
          std::cout << c10::toString(dt) << " hd " << hd << (rope ? " norm+rope " : " norm ") << (which ? "k" : "q")
                    << ": largest error " << e_mine << " (unfused " << e_theirs << "), " << same * 100
                    << " % of values identical\n";
          // The same steps and roundings: the norm's order moves a float32 result by a few ulps, and a bf16 one
          // across a rounding boundary now and then (one bf16 ulp), which the float64 reference sees in both.
          const double ulp = dt == at::kFloat ? 1.0 / (1 << 23) : 1.0 / (1 << 7);
          const double scale = ref.abs().max().item<double>();
          EXPECT_LE(e_mine, e_theirs + 2 * ulp * scale) << c10::toString(dt) << " hd " << hd;
          EXPECT_GE(same, dt == at::kFloat ? 0.2 : 0.995) << c10::toString(dt) << " hd " << hd;
        }
      }
}

TEST(Pi3QkPrep, StridedInputAndNonFiniteValuesAreHandled) {
  if (!kernel_here()) GTEST_SKIP() << "no AVX-512 on this CPU";
  // a qkv whose rows are spread out (a wider buffer), and a NaN and an infinity in one row each
  Case c = make_case(2, 9, 2, 64, at::kBFloat16, 7);
  auto wide = at::zeros({2, 9, 3, 2, 80}, c.qkv.options());
  wide.narrow(4, 0, 64).copy_(c.qkv);
  wide[0][3][0][1][5] = NAN;
  wide[1][4][1][0][7] = INFINITY;
  Case s = c;
  s.qkv = wide.narrow(4, 0, 64);
  c.qkv = s.qkv.contiguous();
  auto p = fused(s, false, true), q = fused(c, false, true);
  EXPECT_TRUE(at::equal(p.q.isnan(), q.q.isnan()));
  EXPECT_TRUE(at::allclose(p.q.nan_to_num(0, 0, 0), q.q.nan_to_num(0, 0, 0)));
  EXPECT_TRUE(at::equal(p.q.nan_to_num(0, 0, 0), unfused(c, 0, false, true).nan_to_num(0, 0, 0)));
  EXPECT_TRUE(at::equal(p.q.isnan(), unfused(c, 0, false, true).isnan()));
  EXPECT_TRUE(p.q[0][1][3].isnan().any().item<bool>());
  // with the norm, a NaN row stays NaN (its mean is NaN), never a finite guess
  auto n = fused(s, true, true);
  EXPECT_TRUE(n.q[0][1][3].isnan().all().item<bool>());
  EXPECT_FALSE(n.q[0][0][3].isnan().any().item<bool>());
}

TEST(Pi3QkPrep, WhatItDoesNotTakeIsRefusedOrLeftToTheUnfusedForm) {
  // `airalign info` names the passes exactly where they run
  EXPECT_EQ(!fused_passes_form(at::kFloat).empty(), kernel_here());
  EXPECT_EQ(!fused_passes_form(at::kBFloat16).empty(), kernel_here());
  EXPECT_TRUE(fused_passes_form(at::kHalf).empty());
  Case c = make_case(1, 5, 2, 64, at::kFloat, 3);
  const QkNorm none;
  const at::Tensor no;
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv.to(at::kDouble), c.qn, c.kn, no, no));  // f64
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv.to(at::kHalf), c.qn, c.kn, no, no));    // f16
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv, none, none, no, no));                  // nothing to do
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv, c.qn, none, no, no));                  // a norm on q only
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv, c.qn, c.kn, c.rope.cos, no));          // cos without sin
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv, c.qn, c.kn, c.rope.cos.to(at::kBFloat16), c.rope.sin));
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv.narrow(4, 0, 62), c.qn, c.kn, no, no));  // hd not a multiple of 4
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv.transpose(3, 4), c.qn, c.kn, no, no));   // last dim strided
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv.reshape({1, 5, 6, 64}), c.qn, c.kn, no, no));
  QkNorm f64 = {c.qn.weight.to(at::kDouble), c.qn.bias.to(at::kDouble), 1e-5};
  EXPECT_FALSE(qk_prep_kernel_applies(c.qkv, f64, f64, no, no));
  try {
    qk_prep_kernel(c.qkv.to(at::kDouble), c.qn, c.kn, no, no);
    FAIL() << "an f64 qkv was taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("qk_prep_kernel"), std::string::npos) << e.what();
  }
}

TEST(Pi3FusedNorm, RoundedNormIsAsCloseToFloat64AsLayerNormThenCast) {
  if (!kernel_here()) GTEST_SKIP() << "no AVX-512 on this CPU";
  auto gen = at::make_generator<at::CPUGeneratorImpl>(21);
  for (int64_t C : {1024, 1000, 24, 7}) {
    auto x = at::randn({3, 33, C}, gen) * 3 + at::randn({C}, gen) * 2;
    auto w = at::randn({C}, gen) * 0.3 + 1, b = at::randn({C}, gen) * 0.2;
    ASSERT_TRUE(layer_norm_rounded_applies(x, w, b, at::kBFloat16));
    auto mine = layer_norm_rounded(x, w, b, 1e-6, at::kBFloat16);
    EXPECT_EQ(mine.sizes(), x.sizes());
    EXPECT_EQ(mine.scalar_type(), at::kBFloat16);
    auto theirs = at::layer_norm(x, {C}, w, b, 1e-6).to(at::kBFloat16);
    auto ref = at::layer_norm(x.to(at::kDouble), {C}, w.to(at::kDouble), b.to(at::kDouble), 1e-6);
    const double e_mine = (mine.to(at::kDouble) - ref).abs().max().item<double>();
    const double e_theirs = (theirs.to(at::kDouble) - ref).abs().max().item<double>();
    const double same = (mine == theirs).to(at::kDouble).mean().item<double>();
    std::cout << "C " << C << ": largest error " << e_mine << " (layer_norm then cast " << e_theirs << "), "
              << same * 100 << " % identical\n";
    EXPECT_LE(e_mine, e_theirs + ref.abs().max().item<double>() / 128) << C;
    EXPECT_GE(same, 0.995) << C;
  }
  // a row holding a NaN is NaN throughout; the other rows are untouched by it
  auto x = at::randn({4, 64}, gen);
  x[2][9] = NAN;
  auto y = layer_norm_rounded(x, at::ones({64}), at::zeros({64}), 1e-6, at::kBFloat16);
  EXPECT_TRUE(y[2].isnan().all().item<bool>());
  EXPECT_FALSE(y[1].isnan().any().item<bool>());
}

TEST(Pi3FusedNorm, WhatItDoesNotTakeIsRefusedOrLeftToLibtorch) {
  auto x = at::randn({5, 16}), w = at::ones({16}), b = at::zeros({16});
  EXPECT_FALSE(layer_norm_rounded_applies(x, w, b, at::kFloat));                                  // nothing to round to
  EXPECT_FALSE(layer_norm_rounded_applies(x, w, b, at::kHalf));                                   // f16
  EXPECT_FALSE(layer_norm_rounded_applies(x.to(at::kDouble), w, b, at::kBFloat16));               // f64 stream
  EXPECT_FALSE(layer_norm_rounded_applies(x.t(), at::ones({5}), at::zeros({5}), at::kBFloat16));  // not contiguous
  EXPECT_FALSE(layer_norm_rounded_applies(x, at::ones({15}), b, at::kBFloat16));                  // widths differ
  EXPECT_FALSE(layer_norm_rounded_applies(x, w.to(at::kBFloat16), b, at::kBFloat16));             // weights not float32
  try {
    layer_norm_rounded(x, at::ones({15}), b, 1e-6, at::kBFloat16);
    FAIL() << "a weight of the wrong width was taken";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("layer_norm_rounded"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace airalign::pi3
