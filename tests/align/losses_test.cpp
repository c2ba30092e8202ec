// AirAlign's loss (docs/method.md §4): hand-computed values, the 0/360 wrap, the validity rule, the switches,
// and gradients against central finite differences in float64.
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>

#include <cmath>

#include "airalign/align/heads.h"
#include "airalign/align/losses.h"
#include "airalign/metric.h"
#include "test_util.h"

namespace airalign::align {
namespace {

using test::kPi;
double rad(double d) {
  return d * kPi / 180.0;
}
double sl1(double x, double beta = 1.0) {
  return std::abs(x) < beta ? 0.5 * x * x / beta : std::abs(x) - 0.5 * beta;
}

at::Tensor unit_at(const std::vector<double>& deg) {
  auto u = at::empty({static_cast<int64_t>(deg.size()), 2}, at::kDouble);
  for (size_t i = 0; i < deg.size(); ++i) {
    u[i][0] = std::cos(rad(deg[i]));
    u[i][1] = std::sin(rad(deg[i]));
  }
  return u;
}

LossTargets targets(const std::vector<double>& h, const std::vector<double>& r, const LossConfig& c) {
  return make_loss_targets(at::tensor(h, at::kDouble), at::tensor(r, at::kDouble), c.t_min, c.t_max, at::kDouble);
}

TEST(AirAlignLoss, OneRowByHand) {
  LossConfig c;  // defaults: t ∈ [-132, 132], ε = 1e-6, λ_ang 0.4, λ_dist 0.6, β 1
  auto tg = targets({30.0}, {10.0}, c);
  auto L = airalign_loss(unit_at({40.0}), at::tensor({0.6}, at::kDouble), tg, c);
  const double head = (sl1(std::cos(rad(40)) - std::cos(rad(30))) + sl1(std::sin(rad(40)) - std::sin(rad(30)))) / 2;
  const double rel_ang = 10.0 / (30.0 + 1e-6);
  const double tbar = (10.0 + 132.0) / 264.0;
  const double trans = sl1(0.6 - tbar);
  const double ttilde = 0.6 * 264.0 - 132.0;  // 26.4
  const double rel_dist = std::abs(ttilde - 10.0) / (10.0 + 1e-6);
  EXPECT_NEAR(L.head.item<double>(), head, 1e-12);
  EXPECT_NEAR(L.rel_ang.item<double>(), rel_ang, 1e-9);
  EXPECT_NEAR(L.trans.item<double>(), trans, 1e-12);
  EXPECT_NEAR(L.rel_dist.item<double>(), rel_dist, 1e-9);
  EXPECT_NEAR(L.total.item<double>(), head + 0.4 * rel_ang + trans + 0.6 * rel_dist, 1e-9);
}

TEST(AirAlignLoss, SmoothL1BeyondBeta) {
  LossConfig c;
  c.smooth_l1_beta = 0.1;
  c.rel_ang_loss = c.rel_dist_loss = false;
  auto tg = targets({0.0}, {-132.0}, c);  // t̄ = 0
  auto L = airalign_loss(unit_at({90.0}), at::tensor({0.5}, at::kDouble), tg, c);
  // ĥ − h = (cos 90 − 1, sin 90 − 0) = (−1, 1): both beyond β → |x| − β/2
  EXPECT_NEAR(L.head.item<double>(), (sl1(std::cos(rad(90)) - 1, 0.1) + sl1(1.0, 0.1)) / 2, 1e-12);
  EXPECT_NEAR(L.head.item<double>(), 1.0 - 0.05, 1e-12);
  EXPECT_NEAR(L.trans.item<double>(), 0.5 - 0.05, 1e-12);
  EXPECT_NEAR(L.total.item<double>(), L.head.item<double>() + L.trans.item<double>(), 1e-15);
}

TEST(AirAlignLoss, RelativeAngleWrapsAcrossZero) {
  LossConfig c;
  c.eps = 0;
  // truth −5° (θ_mod 355), prediction 5°: d = min(350, 10) = 10, denominator 355
  auto L = airalign_loss(unit_at({5.0}), at::tensor({0.5}, at::kDouble), targets({-5.0}, {1.0}, c), c);
  EXPECT_NEAR(L.rel_ang.item<double>(), 10.0 / 355.0, 1e-9);
  // truth 350°-ish from the other side: truth 10°, prediction −10° (θ̂_mod 350): d = 20, denominator 10
  L = airalign_loss(unit_at({-10.0}), at::tensor({0.5}, at::kDouble), targets({10.0}, {1.0}, c), c);
  EXPECT_NEAR(L.rel_ang.item<double>(), 2.0, 1e-9);
  // truth 180 and −180 are one angle
  L = airalign_loss(unit_at({179.0}), at::tensor({0.5}, at::kDouble), targets({-180.0}, {1.0}, c), c);
  EXPECT_NEAR(L.rel_ang.item<double>(), 1.0 / 180.0, 1e-9);
}

TEST(AirAlignLoss, FloatNoiseAndZeroTruthsFollowTheMetricsValidityRule) {
  LossConfig c;
  c.eps = 0;
  // −2.842e−14 mod 360 = 360 exactly (docs/method.md §6): the row counts with denominator 360; a prediction of 1°
  // errs by 1°
  auto L =
      airalign_loss(unit_at({1.0}), at::tensor({0.5}, at::kDouble), targets({-2.842170943040401e-14}, {5.0}, c), c);
  EXPECT_NEAR(L.rel_ang.item<double>(), 1.0 / 360.0, 1e-9);
  // +2.842e−14 is <= 1e−9: left out; so is the zero range of that row. With no valid row, the term is 0.
  auto tg = targets({2.842170943040401e-14}, {0.0}, c);
  L = airalign_loss(unit_at({1.0}), at::tensor({0.7}, at::kDouble), tg, c);
  EXPECT_EQ(L.rel_ang.item<double>(), 0.0);
  EXPECT_EQ(L.rel_dist.item<double>(), 0.0);
  auto cnt = count_left_out(tg);
  EXPECT_EQ(cnt.left_out_ang, 1);
  EXPECT_EQ(cnt.left_out_dist, 1);
  // mixed batch: rows left out do not enter the mean's denominator
  auto tg2 = targets({0.0, 90.0, 45.0}, {0.0, 20.0, -40.0}, c);
  auto L2 = airalign_loss(unit_at({3.0, 99.0, 45.0}), at::tensor({0.5, 0.5, 0.5}, at::kDouble), tg2, c);
  EXPECT_NEAR(L2.rel_ang.item<double>(), (9.0 / 90.0 + 0.0 / 45.0) / 2.0, 1e-9);
  EXPECT_NEAR(L2.rel_dist.item<double>(), (20.0 / 20.0 + 40.0 / 40.0) / 2.0, 1e-9);  // t̃ = 0 for t̂ = 0.5
  auto cnt2 = count_left_out(tg2);
  EXPECT_EQ(cnt2.rows, 3);
  EXPECT_EQ(cnt2.left_out_ang, 1);
  EXPECT_EQ(cnt2.left_out_dist, 1);
  // the zero-truth row gets no gradient from the relative terms even with ε = 0
  auto raw = unit_at({3.0, 99.0, 45.0}).requires_grad_(true);
  auto logit = at::zeros({3}, at::kDouble).requires_grad_(true);
  auto L3 = airalign_loss(unit_heading(raw), at::sigmoid(logit), tg2, c);
  (L3.rel_ang + L3.rel_dist).backward();
  EXPECT_TRUE(at::isfinite(raw.grad()).all().item<bool>());
  EXPECT_EQ(raw.grad()[0].abs().sum().item<double>(), 0.0);
  EXPECT_EQ(logit.grad()[0].item<double>(), 0.0);
}

TEST(AirAlignLoss, AblationSwitchesDropTheTerms) {
  LossConfig c;
  auto tg = targets({30.0}, {10.0}, c);
  auto full = airalign_loss(unit_at({40.0}), at::tensor({0.6}, at::kDouble), tg, c);
  c.rel_ang_loss = false;
  auto no_ang = airalign_loss(unit_at({40.0}), at::tensor({0.6}, at::kDouble), tg, c);
  EXPECT_EQ(no_ang.rel_ang.item<double>(), 0.0);
  EXPECT_NEAR(no_ang.total.item<double>(), full.total.item<double>() - 0.4 * full.rel_ang.item<double>(), 1e-12);
  c.rel_dist_loss = false;
  auto none = airalign_loss(unit_at({40.0}), at::tensor({0.6}, at::kDouble), tg, c);
  EXPECT_NEAR(none.total.item<double>(), full.head.item<double>() + full.trans.item<double>(), 1e-12);
}

// Central differences of f at x (float64), element by element.
at::Tensor numeric_grad(const std::function<double(const at::Tensor&)>& f, const at::Tensor& x, double h = 1e-6) {
  auto g = at::zeros_like(x);
  auto xf = x.detach().clone().view(-1);
  auto gf = g.view(-1);
  for (int64_t i = 0; i < xf.numel(); ++i) {
    const double v = xf[i].item<double>();
    xf[i] = v + h;
    const double fp = f(xf.view(x.sizes()));
    xf[i] = v - h;
    const double fm = f(xf.view(x.sizes()));
    xf[i] = v;
    gf[i] = (fp - fm) / (2 * h);
  }
  return g;
}

TEST(AirAlignLoss, GradientsMatchFiniteDifferences) {
  LossConfig c;
  // headings on both sides of the wrap, float-noise zero, a zero range; ranges of both signs
  std::vector<double> h = {30.0, -5.0, 175.0, -170.0, -2.842170943040401e-14, 2.842170943040401e-14, 90.0, -120.0};
  std::vector<double> r = {10.0, -3.5, 0.0, 120.0, 45.0, -90.0, 2.0, -64.5};
  auto tg = targets(h, r, c);
  at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(3);
  auto raw = at::randn({8, 2}, gen, at::kDouble);
  auto logit = at::randn({8}, gen, at::kDouble);
  auto loss_of = [&](const at::Tensor& rw, const at::Tensor& lg) {
    return airalign_loss(unit_heading(rw), at::sigmoid(lg), tg, c).total;
  };
  auto rw = raw.clone().requires_grad_(true), lg = logit.clone().requires_grad_(true);
  loss_of(rw, lg).backward();
  auto n_raw = numeric_grad([&](const at::Tensor& x) { return loss_of(x, logit).item<double>(); }, raw);
  auto n_lg = numeric_grad([&](const at::Tensor& x) { return loss_of(raw, x).item<double>(); }, logit);
  EXPECT_LT((rw.grad() - n_raw).abs().max().item<double>(), 1e-6) << rw.grad() << n_raw;
  EXPECT_LT((lg.grad() - n_lg).abs().max().item<double>(), 1e-6) << lg.grad() << n_lg;
  EXPECT_GT(n_raw.abs().max().item<double>(), 1e-3);  // the check is not vacuous
}

TEST(AirAlignLoss, GradientsThroughTheHeadsMatchFiniteDifferences) {
  HeadsSpec s;
  s.cam_dim = 3;
  s.pts_dim = 2;
  s.hidden = 4;
  AirAlignHeads m(s);
  m->reset_parameters(11);
  m->to(at::kDouble);
  at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(5);
  auto fc = at::randn({6, 3}, gen, at::kDouble), fp = at::randn({6, 2}, gen, at::kDouble);
  LossConfig c;
  auto tg = targets({30.0, -5.0, 175.0, 60.0, -90.0, 1.0}, {10.0, -3.5, 100.0, 0.5, -20.0, 7.0}, c);
  auto loss = [&] {
    auto o = m->forward(fc, fp);
    return airalign_loss(o.heading_unit, o.trans_norm, tg, c).total;
  };
  m->zero_grad();
  loss().backward();
  for (const auto& p : m->named_parameters()) {
    auto& w = p.value();
    auto analytic = w.grad().clone();
    auto numeric = numeric_grad(
        [&](const at::Tensor& x) {
          at::NoGradGuard ng;
          auto saved = w.detach().clone();
          w.detach().copy_(x);
          double v = loss().item<double>();
          w.detach().copy_(saved);
          return v;
        },
        w.detach());
    EXPECT_LT((analytic - numeric).abs().max().item<double>(), 1e-6) << p.key();
  }
}

TEST(AirAlignLoss, FoldBatchedTermsAreEachFoldsLossOnItsRealRows) {
  // K = 3 folds' batches of width 6 with 6, 4 and 0 real rows (the rest padding with other values): fold k's terms
  // are airalign_loss on its real rows, and the padding gets no gradient.
  LossConfig c;
  const std::vector<double> h = {30, 0, -170, 90, 2.842170943040401e-14, 45}, r = {10, -3, 0, 50, 7, -20};
  auto tg1 = targets(h, r, c);
  auto tg = LossTargets{at::stack({tg1.table, tg1.table, tg1.table})};  // [3, 6, 7]
  auto unit =
      at::stack({unit_at({40, 10, 170, 80, 5, 60}), unit_at({-30, 20, 100, 80, 1, 2}), unit_at({1, 2, 3, 4, 5, 6})})
          .requires_grad_(true);
  auto trans = at::rand({3, 6}, at::kDouble).requires_grad_(true);
  auto rows = at::zeros({3, 6}, at::kDouble);
  rows[0].fill_(1);
  rows[1].narrow(0, 0, 4).fill_(1);
  auto L = airalign_loss_folds(unit, trans, tg, rows, c);
  ASSERT_EQ(L.total.sizes(), (at::IntArrayRef{3}));
  const int64_t n[] = {6, 4};
  for (int k = 0; k < 2; ++k) {
    auto one = airalign_loss(unit[k].narrow(0, 0, n[k]), trans[k].narrow(0, 0, n[k]),
                             LossTargets{tg1.table.narrow(0, 0, n[k])}, c);
    EXPECT_NEAR(L.head[k].item<double>(), one.head.item<double>(), 1e-12) << k;
    EXPECT_NEAR(L.rel_ang[k].item<double>(), one.rel_ang.item<double>(), 1e-9) << k;
    EXPECT_NEAR(L.trans[k].item<double>(), one.trans.item<double>(), 1e-12) << k;
    EXPECT_NEAR(L.rel_dist[k].item<double>(), one.rel_dist.item<double>(), 1e-9) << k;
    EXPECT_NEAR(L.total[k].item<double>(), one.total.item<double>(), 1e-9) << k;
  }
  EXPECT_EQ(L.total[2].item<double>(), 0.0);  // no real row
  L.total.sum().backward();
  EXPECT_EQ(unit.grad()[1].narrow(0, 4, 2).abs().max().item<double>(), 0.0);
  EXPECT_EQ(trans.grad()[1].narrow(0, 4, 2).abs().max().item<double>(), 0.0);
  EXPECT_EQ(unit.grad()[2].abs().max().item<double>(), 0.0);
  EXPECT_GT(unit.grad()[0].abs().max().item<double>(), 0.0);
}

TEST(LossTargets, LeaveOutTheRowsTheMetricLeavesOut) {
  // labels around the thresholds: float noise on both sides of 0, values just above and below 1e-9, 360 multiples
  std::vector<double> h = {0.0,
                           2.842170943040401e-14,
                           -2.842170943040401e-14,
                           1e-9,
                           2e-9,
                           360.0,
                           -360.0,
                           720.0 + 1e-10,
                           -1e-10,
                           180.0,
                           -180.0,
                           45.0};
  std::vector<double> r = {0.0, 1e-9, -1e-9, 2e-9, -2e-9, 1e-12, -0.0, 5.0, -5.0, 0.5, 132.0, -132.0};
  auto tg = make_loss_targets(at::tensor(h, at::kDouble), at::tensor(r, at::kDouble), -132, 132, at::kDouble);
  auto c = count_left_out(tg);
  std::vector<double> pred(h.size(), 10.0);
  auto m = eval::evaluate(pred, pred, h, r, eval::Rule::Default);
  EXPECT_EQ(static_cast<size_t>(c.left_out_ang), m.skipped_ang);
  EXPECT_EQ(static_cast<size_t>(c.left_out_dist), m.skipped_dist);
  EXPECT_GT(c.left_out_ang, 2);  // the case list exercises the rule
  EXPECT_GT(c.left_out_dist, 2);
}

TEST(LossTargets, ColumnsFromTheLabels) {
  auto t = make_loss_targets(at::tensor({-90.0, -2.842170943040401e-14}, at::kDouble),
                             at::tensor({66.0, 0.0}, at::kDouble), -132, 132, at::kDouble);
  EXPECT_NEAR(t.h()[0][0].item<double>(), 0.0, 1e-15);
  EXPECT_NEAR(t.h()[0][1].item<double>(), -1.0, 1e-15);
  EXPECT_EQ(t.theta_mod()[0].item<double>(), 270.0);
  EXPECT_EQ(t.theta_mod()[1].item<double>(), 360.0);  // floored mod in double (docs/method.md §6)
  EXPECT_EQ(t.ang_valid()[1].item<double>(), 1.0);
  EXPECT_NEAR(t.t_bar()[0].item<double>(), 198.0 / 264.0, 1e-15);
  EXPECT_EQ(t.dist_valid()[1].item<double>(), 0.0);
}

}  // namespace
}  // namespace airalign::align
