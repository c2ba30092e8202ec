// The heads (docs/method.md §3): shapes, unit-norm heading, sigmoid translation, input switches, names,
// seeded initialisation, standardisation.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <set>

#include "airalign/align/heads.h"
#include "airalign/common/error.h"

namespace airalign::align {
namespace {

HeadsSpec spec(const std::string& hin = "cam", const std::string& tin = "cam+pts") {
  HeadsSpec s;
  s.cam_dim = 6;
  s.pts_dim = 10;
  s.hidden = 8;
  s.heading_input = hin;
  s.translation_input = tin;
  return s;
}

TEST(Heads, ShapesUnitNormAndRange) {
  AirAlignHeads m(spec());
  m->reset_parameters(1);
  auto fc = at::randn({5, 6}) * 10, fp = at::randn({5, 10}) * 10;
  auto o = m->forward(fc, fp);
  EXPECT_EQ(o.heading_raw.sizes(), (at::IntArrayRef{5, 2}));
  EXPECT_EQ(o.heading_unit.sizes(), (at::IntArrayRef{5, 2}));
  EXPECT_EQ(o.trans_norm.sizes(), (at::IntArrayRef{5}));
  auto norms = o.heading_unit.norm(2, {1});
  EXPECT_LT((norms - 1).abs().max().item<float>(), 1e-6);
  EXPECT_TRUE(((o.trans_norm > 0) & (o.trans_norm < 1)).all().item<bool>());
  EXPECT_LT((o.trans_norm - at::sigmoid(o.trans_logit)).abs().max().item<float>(), 1e-7);
  // θ̂ = atan2(ĥ₂, ĥ₁)
  auto deg = heading_degrees(o.heading_unit);
  for (int i = 0; i < 5; ++i)
    EXPECT_NEAR(deg[i].item<float>(),
                std::atan2(o.heading_unit[i][1].item<float>(), o.heading_unit[i][0].item<float>()) * 180 / M_PI, 1e-4);
  auto t = denormalize_translation(at::tensor({0.0, 0.5, 1.0}, at::kDouble), -132, 132);
  EXPECT_DOUBLE_EQ(t[0].item<double>(), -132);
  EXPECT_DOUBLE_EQ(t[1].item<double>(), 0);
  EXPECT_DOUBLE_EQ(t[2].item<double>(), 132);
}

TEST(Heads, NamesFollowSequentialNumbering) {
  AirAlignHeads m(spec());
  std::set<std::string> names;
  for (const auto& p : m->named_parameters()) names.insert(p.key());
  std::set<std::string> want;
  for (auto h : {"heading_head", "translation_head"})
    for (auto l : {"0", "2", "4"})
      for (auto k : {"weight", "bias"}) want.insert(std::string(h) + "." + l + "." + k);
  EXPECT_EQ(names, want);
  EXPECT_EQ(m->heading_head->l0->weight.sizes(), (at::IntArrayRef{8, 6}));
  EXPECT_EQ(m->heading_head->l4->weight.sizes(), (at::IntArrayRef{2, 8}));
  EXPECT_EQ(m->translation_head->l0->weight.sizes(), (at::IntArrayRef{8, 16}));
  EXPECT_EQ(m->translation_head->l4->weight.sizes(), (at::IntArrayRef{1, 8}));
}

TEST(Heads, InputSwitchesChangeWhatEachHeadSees) {
  auto fc = at::randn({4, 6}), fp = at::randn({4, 10});
  auto fp2 = fp + 1.0;
  // heading head on f_cam only: changing f_pts leaves the heading unchanged
  AirAlignHeads a(spec("cam", "cam+pts"));
  a->reset_parameters(2);
  EXPECT_TRUE(at::equal(a->forward(fc, fp).heading_unit, a->forward(fc, fp2).heading_unit));
  EXPECT_FALSE(at::equal(a->forward(fc, fp).trans_norm, a->forward(fc, fp2).trans_norm));
  AirAlignHeads b(spec("cam+pts", "cam"));
  b->reset_parameters(2);
  EXPECT_EQ(b->heading_head->l0->weight.size(1), 16);
  EXPECT_FALSE(at::equal(b->forward(fc, fp).heading_unit, b->forward(fc, fp2).heading_unit));
  EXPECT_TRUE(at::equal(b->forward(fc, fp).trans_norm, b->forward(fc, fp2).trans_norm));
  AirAlignHeads c(spec("cam", "pts"));
  c->reset_parameters(2);
  EXPECT_EQ(c->translation_head->l0->weight.size(1), 10);
  EXPECT_TRUE(at::equal(c->forward(fc, fp).trans_norm, c->forward(fc + 1.0, fp).trans_norm));
}

TEST(Heads, SeededInitialisationLikePyTorchLinear) {
  AirAlignHeads a(spec()), b(spec()), c(spec());
  a->reset_parameters(7);
  b->reset_parameters(7);
  c->reset_parameters(8);
  EXPECT_TRUE(at::equal(a->translation_head->l2->weight, b->translation_head->l2->weight));
  EXPECT_FALSE(at::equal(a->translation_head->l2->weight, c->translation_head->l2->weight));
  // U(±1/√in)
  const double bound = 1.0 / std::sqrt(16.0);
  EXPECT_LE(a->translation_head->l0->weight.abs().max().item<float>(), bound);
  EXPECT_GT(a->translation_head->l0->weight.abs().max().item<float>(), 0.8 * bound);
}

TEST(Heads, StandardisationIsAppliedAndStored) {
  auto s = spec();
  s.standardize = true;
  AirAlignHeads m(s);
  m->reset_parameters(3);
  auto mc = at::randn({6}), sc = at::rand({6}) + 0.5, mp = at::randn({10}), sp = at::rand({10}) + 0.5;
  m->set_standardization(mc, sc, mp, sp);
  auto plain_spec = spec();
  AirAlignHeads plain(plain_spec);
  plain->reset_parameters(3);
  auto fc = at::randn({3, 6}), fp = at::randn({3, 10});
  auto o = m->forward(fc, fp), p = plain->forward((fc - mc) / sc, (fp - mp) / sp);
  EXPECT_LT((o.heading_unit - p.heading_unit).abs().max().item<float>(), 1e-6);
  std::set<std::string> names;
  for (const auto& [n, t] : named_state(m)) names.insert(n);
  EXPECT_TRUE(names.count("norm.cam_mean") && names.count("norm.pts_std"));
  AirAlignHeads nos(spec());
  EXPECT_THROW(nos->set_standardization(mc, sc, mp, sp), Error);
}

TEST(Heads, ForwardIsTheLinearChainBitForBit) {
  // The module's forward (heads_forward on its own tensors) is Linear → act → Linear → act → Linear per head.
  auto s = spec("cam", "cam+pts");
  s.activation = "silu";
  AirAlignHeads m(s);
  m->reset_parameters(4);
  auto fc = at::randn({7, 6}), fp = at::randn({7, 10});
  auto o = m->forward(fc, fp);
  auto chain = [](const Mlp& h, const at::Tensor& x) {
    auto y = at::silu(at::linear(x, h->l0->weight, h->l0->bias));
    y = at::silu(at::linear(y, h->l2->weight, h->l2->bias));
    return at::linear(y, h->l4->weight, h->l4->bias);
  };
  auto raw = chain(m->heading_head, fc);
  EXPECT_TRUE(at::equal(o.heading_raw, raw));
  EXPECT_TRUE(at::equal(o.heading_unit, raw / raw.norm(2, {1}, true).clamp_min(1e-12)));
  EXPECT_TRUE(at::equal(o.trans_logit, chain(m->translation_head, at::cat({fc, fp}, 1)).squeeze(1)));
}

TEST(Heads, StackedModelsGiveEachModelsForward) {
  // K models stacked along a leading dimension (the fold-batched trainer): every output of fold k is model k's.
  auto s = spec("cam+pts", "pts");
  s.standardize = true;
  std::vector<AirAlignHeads> models;
  std::vector<std::vector<at::Tensor>> per_model;
  for (int k = 0; k < 3; ++k) {
    AirAlignHeads m(s);
    m->reset_parameters(10 + k);
    m->set_standardization(at::randn({6}), at::rand({6}) + 0.5, at::randn({10}), at::rand({10}) + 0.5);
    std::vector<at::Tensor> state;
    for (const auto& [n, t] : named_state(m)) state.push_back(t.detach());
    per_model.push_back(state);
    models.push_back(m);
  }
  std::vector<at::Tensor> stacked;
  for (size_t j = 0; j < per_model[0].size(); ++j)
    stacked.push_back(at::stack({per_model[0][j], per_model[1][j], per_model[2][j]}));
  auto fc = at::randn({3, 5, 6}), fp = at::randn({3, 5, 10});
  auto o = heads_forward(s, HeadsTensors::from_state(s, stacked), fc, fp);
  EXPECT_EQ(o.heading_unit.sizes(), (at::IntArrayRef{3, 5, 2}));
  EXPECT_EQ(o.trans_norm.sizes(), (at::IntArrayRef{3, 5}));
  // The stacked form runs batched products, the single model plain ones: the same sums in another order, so the two
  // agree to float32 rounding, not bit for bit. Compared before the normalisation and the sigmoid (whose inputs are
  // of order 1 here): 1e-5 is about 100 roundings of these magnitudes, while another model's weights differ by O(1).
  // The unit heading's error is the raw one divided by the raw norm.
  for (int k = 0; k < 3; ++k) {
    auto ok = models[static_cast<size_t>(k)]->forward(fc[k], fp[k]);
    EXPECT_LT((o.heading_raw[k] - ok.heading_raw).abs().max().item<float>(), 1e-5) << k;
    EXPECT_LT((o.trans_logit[k] - ok.trans_logit).abs().max().item<float>(), 1e-5) << k;
    auto unit_bound = 2e-5 / ok.heading_raw.norm(2, {1});
    EXPECT_TRUE(((o.heading_unit[k] - ok.heading_unit).abs().amax(1) <= unit_bound).all().item<bool>()) << k;
    EXPECT_TRUE(at::allclose(o.trans_norm[k], at::sigmoid(o.trans_logit[k]))) << k;
  }
  // In float64 the two orders agree to 1e-12: the stacked form is each model's own forward, not just close to it.
  auto f64 = [](std::vector<at::Tensor> v) {
    for (auto& t : v) t = t.to(at::kDouble);
    return v;
  };
  auto o64 = heads_forward(s, HeadsTensors::from_state(s, f64(stacked)), fc.to(at::kDouble), fp.to(at::kDouble));
  for (int k = 0; k < 3; ++k) {
    auto ok = heads_forward(s, HeadsTensors::from_state(s, f64(per_model[static_cast<size_t>(k)])),
                            fc[k].to(at::kDouble), fp[k].to(at::kDouble));
    EXPECT_LT((o64.heading_raw[k] - ok.heading_raw).abs().max().item<double>(), 1e-12) << k;
    EXPECT_LT((o64.trans_logit[k] - ok.trans_logit).abs().max().item<double>(), 1e-12) << k;
  }
  EXPECT_THROW(heads_forward(s, HeadsTensors::from_state(s, stacked), fc[0], fp[0]), Error);  // 2-D inputs
}

TEST(Heads, LoadNamedStateChecksNamesShapesAndValues) {
  AirAlignHeads a(spec()), b(spec());
  a->reset_parameters(4);
  auto st = named_state(a);
  std::vector<std::pair<std::string, at::Tensor>> copy;
  for (auto& [n, t] : st) copy.emplace_back(n, t.detach().clone());
  load_named_state(b, copy, "w");
  EXPECT_TRUE(at::equal(a->heading_head->l2->bias, b->heading_head->l2->bias));
  auto missing = copy;
  missing.pop_back();
  EXPECT_THROW(load_named_state(b, missing, "w"), Error);
  auto extra = copy;
  extra.emplace_back("other", at::zeros({1}));
  EXPECT_THROW(load_named_state(b, extra, "w"), Error);
  auto shape = copy;
  shape[0].second = at::zeros({1, 1});
  EXPECT_THROW(load_named_state(b, shape, "w"), Error);
  auto nan = copy;
  nan[0].second = nan[0].second.clone().fill_(NAN);
  EXPECT_THROW(load_named_state(b, nan, "w"), Error);
}

TEST(Heads, MismatchedFeatureWidthsAreAClearError) {
  AirAlignHeads m(spec());
  try {
    m->forward(at::zeros({2, 7}), at::zeros({2, 10}));
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("widths"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace airalign::align
