// The challenge metric on hand-made cases; every expected value is worked out by hand in the comments
// (docs/method.md §6, docs/pairuav.md §6).
#include "airalign/metric.h"

#include <gtest/gtest.h>

#include <cmath>

#include "airalign/common/circular.h"
#include "airalign/common/error.h"

namespace airalign::eval {
namespace {

using namespace angles;

constexpr double kTol = 1e-14;

Metrics eval1(double ph, double pr, double th, double tr, Rule rule = Rule::Default) {
  return evaluate({ph}, {pr}, {th}, {tr}, rule);
}

TEST(Metric, TwoRowsByHand) {
  // Row 0: truth (90, 40), pred (100, 50): e_dist = 10/40 = 0.25, e_ang = 10/90.
  // Row 1: truth (20, -25), pred (-10, -20): pred mod 360 = 350, circular distance to 20 = min(330, 30) = 30,
  //        e_ang = 30/20 = 1.5; e_dist = 5/25 = 0.2.
  auto m = evaluate({100, -10}, {50, -20}, {90, 20}, {40, -25});
  EXPECT_EQ(m.rows, 2u);
  EXPECT_EQ(m.counted_dist, 2u);
  EXPECT_EQ(m.counted_ang, 2u);
  EXPECT_EQ(m.skipped_dist, 0u);
  EXPECT_EQ(m.skipped_ang, 0u);
  EXPECT_NEAR(m.dist, (0.25 + 0.2) / 2, kTol);
  EXPECT_NEAR(m.ang, (10.0 / 90 + 1.5) / 2, kTol);
  EXPECT_NEAR(m.score, ((0.25 + 0.2) / 2 + (10.0 / 90 + 1.5) / 2) / 2, kTol);
  EXPECT_NEAR(m.score_rowwise, m.score, kTol);  // nothing skipped: both forms agree
  EXPECT_NEAR(m.mae_deg, (10.0 + 30.0) / 2, kTol);
  EXPECT_NEAR(m.mae_m, (10.0 + 5.0) / 2, kTol);
  EXPECT_NEAR(m.ang_180, 20.0 / 180, kTol);
  EXPECT_NEAR(m.score_180, ((0.25 + 0.2) / 2 + 20.0 / 180) / 2, kTol);
}

TEST(Metric, WrapAroundAtZero) {
  // truth 350, pred 10: the short way round is 20 degrees, over 350.
  EXPECT_NEAR(eval1(10, 1, 350, 1).ang, 20.0 / 350, kTol);
  // truth 10, pred 350: 20 degrees over 10.
  EXPECT_NEAR(eval1(350, 1, 10, 1).ang, 2.0, kTol);
  // pred 370 is pred 10: no error against a truth of 10.
  EXPECT_NEAR(eval1(370, 1, 10, 1).ang, 0.0, kTol);
  // pred -350 is pred 10.
  EXPECT_NEAR(eval1(-350, 1, 10, 1).ang, 0.0, kTol);
  EXPECT_NEAR(eval1(10, 1, 350, 1).mae_deg, 20.0, kTol);
}

TEST(Metric, NegativeHeadingsDivideByTheirModulo) {
  // truth -20 is 340 mod 360: pred -30 (330) is 10 degrees off, over 340 (not over 20).
  EXPECT_NEAR(eval1(-30, 1, -20, 1).ang, 10.0 / 340, kTol);
  // truth -100, pred 100: |260 - 100| = 160, over 260.
  EXPECT_NEAR(eval1(100, 1, -100, 1).ang, 160.0 / 260, kTol);
}

TEST(Metric, FloatNoiseBelowZeroIsThreeSixty) {
  const double noise = -2.842170943040401e-14;  // a real label (docs/pairuav.md §3.1)
  EXPECT_EQ(floor_mod360(noise), 360.0);
  // It counts, with denominator 360; a prediction of 0 has error 0, of 1 has error 1 (min(359, 1)).
  auto m = eval1(0, 90, noise, 90);
  EXPECT_EQ(m.counted_ang, 1u);
  EXPECT_EQ(m.skipped_ang, 0u);
  EXPECT_EQ(m.ang, 0.0);
  EXPECT_NEAR(eval1(1, 90, noise, 90).ang, 1.0 / 360, kTol);
  EXPECT_NEAR(eval1(-1, 90, noise, 90).ang, 1.0 / 360, kTol);
  // LaMP's rule sees the same 360: |wrap180(1 - noise)| = 1 (to double precision), over 360.
  EXPECT_NEAR(eval1(1, 90, noise, 90, Rule::Lamp).ang, 1.0 / 360, kTol);
}

TEST(Metric, FloatNoiseAboveZeroIsLeftOut) {
  const double noise = 2.842170943040401e-14;
  EXPECT_EQ(floor_mod360(noise), noise);
  auto m = eval1(0, 45, noise, 45);
  EXPECT_EQ(m.counted_ang, 0u);
  EXPECT_EQ(m.skipped_ang, 1u);
  EXPECT_EQ(m.guarded_ang, 1u);
  EXPECT_EQ(m.ang, 0.0);  // mean over no rows is defined as 0
  EXPECT_EQ(m.counted_dist, 1u);
  // LaMP: 2.8e-14 <= 1e-12 is zero; the error |wrap180(0 - 2.8e-14)| = 2.8e-14 <= 1e-12 scores 0 and counts.
  auto l = eval1(0, 45, noise, 45, Rule::Lamp);
  EXPECT_EQ(l.counted_ang, 1u);
  EXPECT_EQ(l.ang, 0.0);
  // ... and a wrong prediction of it is left out.
  auto l2 = eval1(5, 45, noise, 45, Rule::Lamp);
  EXPECT_EQ(l2.counted_ang, 0u);
  EXPECT_EQ(l2.skipped_ang, 1u);
  // clamp1: the denominator becomes 1: error 5 - 2.842e-14 over 1.
  auto c = eval1(5, 45, noise, 45, Rule::Clamp1);
  EXPECT_EQ(c.counted_ang, 1u);
  EXPECT_NEAR(c.ang, 5.0, 1e-12);
  EXPECT_EQ(c.guarded_ang, 1u);
}

TEST(Metric, ZeroTruthsDefaultRule) {
  // Self-pairs: truth (0, 0). Default: left out of both means whatever the prediction.
  auto m = evaluate({0, 3, 100}, {0, 0.5, 50}, {0, 0, 90}, {0, 0, 40});
  EXPECT_EQ(m.counted_dist, 1u);
  EXPECT_EQ(m.counted_ang, 1u);
  EXPECT_EQ(m.skipped_dist, 2u);
  EXPECT_EQ(m.skipped_ang, 2u);
  EXPECT_EQ(m.guarded_dist, 2u);
  EXPECT_NEAR(m.dist, 10.0 / 40, kTol);
  EXPECT_NEAR(m.ang, 10.0 / 90, kTol);
  // MAEs are over all rows: (0 + 3 + 10)/3 degrees, (0 + 0.5 + 10)/3 metres.
  EXPECT_NEAR(m.mae_deg, 13.0 / 3, kTol);
  EXPECT_NEAR(m.mae_m, 10.5 / 3, kTol);
}

TEST(Metric, ZeroTruthsLampRule) {
  // Exact prediction of a zero truth scores 0 and counts; a wrong one is left out.
  auto m = evaluate({0, 3, 100}, {0, 0.5, 50}, {0, 0, 90}, {0, 0, 40}, Rule::Lamp);
  EXPECT_EQ(m.counted_dist, 2u);
  EXPECT_EQ(m.counted_ang, 2u);
  EXPECT_EQ(m.skipped_dist, 1u);
  EXPECT_EQ(m.skipped_ang, 1u);
  EXPECT_EQ(m.guarded_dist, 2u);
  EXPECT_EQ(m.guarded_ang, 2u);
  EXPECT_NEAR(m.dist, (0 + 10.0 / 40) / 2, kTol);
  EXPECT_NEAR(m.ang, (0 + 10.0 / 90) / 2, kTol);
  // A truth of 1e-10 m is above LaMP's 1e-12 but below the default's 1e-9.
  EXPECT_EQ(eval1(10, 0, 10, 1e-10).counted_dist, 0u);
  auto l = eval1(10, 0, 10, 1e-10, Rule::Lamp);
  EXPECT_EQ(l.counted_dist, 1u);
  EXPECT_NEAR(l.dist, 1.0, kTol);  // |0 - 1e-10| / 1e-10
  // An error of 1e-13 on a zero truth is "exact" for LaMP (<= 1e-12), 1e-11 is not.
  EXPECT_EQ(eval1(10, 1e-13, 10, 0, Rule::Lamp).counted_dist, 1u);
  EXPECT_EQ(eval1(10, 1e-11, 10, 0, Rule::Lamp).counted_dist, 0u);
}

TEST(Metric, ZeroTruthsClamp1Rule) {
  // Every row counts; denominators below 1 become 1: row 1 has dist 0.5/1, ang 3/1.
  auto m = evaluate({0, 3, 100}, {0, 0.5, 50}, {0, 0, 90}, {0, 0, 40}, Rule::Clamp1);
  EXPECT_EQ(m.counted_dist, 3u);
  EXPECT_EQ(m.counted_ang, 3u);
  EXPECT_EQ(m.skipped_dist, 0u);
  EXPECT_EQ(m.skipped_ang, 0u);
  EXPECT_EQ(m.guarded_dist, 2u);
  EXPECT_EQ(m.guarded_ang, 2u);
  EXPECT_NEAR(m.dist, (0 + 0.5 + 10.0 / 40) / 3, kTol);
  EXPECT_NEAR(m.ang, (0 + 3.0 + 10.0 / 90) / 3, kTol);
  // A truth of 0.5 m is clamped too: error 1 over max(0.5, 1) = 1.
  EXPECT_NEAR(eval1(10, 1.5, 10, 0.5, Rule::Clamp1).dist, 1.0, kTol);
  // Above 1 nothing changes: error 1 over 2.
  EXPECT_NEAR(eval1(10, 3, 10, 2, Rule::Clamp1).dist, 0.5, kTol);
}

TEST(Metric, RangeSignFlips) {
  // Opposite sign: |(-30) - 30| / 30 = 2, both ways.
  EXPECT_NEAR(eval1(10, -30, 10, 30).dist, 2.0, kTol);
  EXPECT_NEAR(eval1(10, 30, 10, -30).dist, 2.0, kTol);
  // The denominator is |t|: truth -40, pred -30 gives 10/40.
  EXPECT_NEAR(eval1(10, -30, 10, -40).dist, 0.25, kTol);
  EXPECT_NEAR(eval1(10, -30, 10, 30).mae_m, 60.0, kTol);
}

TEST(Metric, PlusMinus180) {
  for (Rule rule : {Rule::Default, Rule::Lamp, Rule::Clamp1}) {
    SCOPED_TRACE(rule_name(rule));
    // 180 and -180 are the same direction (both 180 mod 360): no error.
    EXPECT_NEAR(eval1(-180, 1, 180, 1, rule).ang, 0.0, kTol);
    EXPECT_NEAR(eval1(180, 1, -180, 1, rule).ang, 0.0, kTol);
    // 0 against 180: half a turn, over 180.
    EXPECT_NEAR(eval1(0, 1, 180, 1, rule).ang, 1.0, kTol);
    EXPECT_NEAR(eval1(0, 1, -180, 1, rule).ang, 1.0, kTol);
    // 90 against -180: 90 degrees over 180.
    EXPECT_NEAR(eval1(90, 1, -180, 1, rule).ang, 0.5, kTol);
  }
}

TEST(Metric, ScoreIsTheMeanOfTheAggregates) {
  // Row A: truth (0, 10), pred (5, 12): ang left out (zero heading), e_dist = 2/10.
  // Row B: truth (90, 0), pred (100, 1): dist left out (zero range), e_ang = 10/90.
  auto m = evaluate({5, 100}, {12, 1}, {0, 90}, {10, 0});
  EXPECT_NEAR(m.dist, 0.2, kTol);
  EXPECT_NEAR(m.ang, 10.0 / 90, kTol);
  EXPECT_NEAR(m.score, (0.2 + 10.0 / 90) / 2, kTol);
  EXPECT_EQ(m.counted_both, 0u);  // no row is in both means
  EXPECT_EQ(m.score_rowwise, 0.0);
}

TEST(Metric, RowwiseScoreDiffersWhenSkipsDiffer) {
  // A: truth (90, 10), pred (90, 12): e = (0.2, 0). B: truth (0, 20), pred (0, 30): e_dist 0.5, ang left out.
  auto m = evaluate({90, 0}, {12, 30}, {90, 0}, {10, 20});
  EXPECT_NEAR(m.dist, (0.2 + 0.5) / 2, kTol);
  EXPECT_NEAR(m.ang, 0.0, kTol);
  EXPECT_NEAR(m.score, 0.35 / 2, kTol);
  EXPECT_EQ(m.counted_both, 1u);
  EXPECT_NEAR(m.score_rowwise, 0.1, kTol);  // only row A: (0.2 + 0) / 2
}

TEST(Metric, AllRowsSkippedGivesZeroMeansAndCounts) {
  auto m = evaluate({1, 2}, {1, 2}, {0, 0}, {0, 0});
  EXPECT_EQ(m.dist, 0.0);
  EXPECT_EQ(m.ang, 0.0);
  EXPECT_EQ(m.score, 0.0);
  EXPECT_EQ(m.skipped_dist, 2u);
  EXPECT_EQ(m.skipped_ang, 2u);
  auto e = evaluate({}, {}, {}, {});
  EXPECT_EQ(e.rows, 0u);
  EXPECT_EQ(e.score, 0.0);
}

TEST(Metric, RangeBuckets) {
  const auto& edges = range_bucket_edges();
  ASSERT_EQ(edges.size(), 8u);
  EXPECT_EQ(edges.front(), 0.0);
  EXPECT_TRUE(std::isinf(edges.back()));
  // |range| 0 -> [0,5) (skipped in dist), 4.9 -> [0,5), 5 -> [5,15), -130 -> [115,inf), 200 -> [115,inf).
  std::vector<double> tr{0, 4.9, 5, -130, 200}, pr{1, 5.9, 6, -120, 100}, th{10, 10, 10, 10, 10},
      ph{11, 12, 13, 14, 15};
  auto m = evaluate(ph, pr, th, tr);
  ASSERT_EQ(m.buckets.size(), 7u);
  EXPECT_EQ(m.buckets[0].rows, 2u);
  EXPECT_EQ(m.buckets[0].counted_dist, 1u);
  EXPECT_NEAR(m.buckets[0].dist, 1.0 / 4.9, kTol);
  EXPECT_NEAR(m.buckets[0].mae_m, 1.0, kTol);
  EXPECT_NEAR(m.buckets[0].mae_deg, 1.5, kTol);  // errors 1 and 2 degrees
  EXPECT_NEAR(m.buckets[0].ang, (0.1 + 0.2) / 2, kTol);
  EXPECT_EQ(m.buckets[1].rows, 1u);
  EXPECT_NEAR(m.buckets[1].dist, 1.0 / 5, kTol);
  for (int k = 2; k < 6; ++k) EXPECT_EQ(m.buckets[k].rows, 0u);
  EXPECT_EQ(m.buckets[6].rows, 2u);
  EXPECT_NEAR(m.buckets[6].dist, (10.0 / 130 + 100.0 / 200) / 2, kTol);
  EXPECT_NEAR(m.buckets[6].mae_m, 55.0, kTol);
  EXPECT_EQ(m.buckets[2].dist, 0.0);
  EXPECT_EQ(m.buckets[6].lo, 115.0);
}

TEST(Metric, ManyRowsMeanStaysAccurate) {
  // 1e6 rows of e_dist = 1/3 (truth 3, pred 4): the mean must be 1/3 to double precision.
  const size_t n = 1000000;
  std::vector<double> ph(n, 10), pr(n, 4), th(n, 10), tr(n, 3);
  auto m = evaluate(ph, pr, th, tr);
  EXPECT_NEAR(m.dist, 1.0 / 3, 1e-15);
  EXPECT_EQ(m.ang, 0.0);
}

TEST(Metric, BadInputFails) {
  EXPECT_THROW(evaluate({1, 2}, {1}, {1, 2}, {1, 2}), Error);
  try {
    evaluate({1, NAN}, {1, 1}, {1, 1}, {1, 1});
    FAIL() << "no error for a NaN prediction";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("row 1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(evaluate({1}, {INFINITY}, {1}, {1}), Error);
  EXPECT_THROW(evaluate({1}, {1}, {1}, {-INFINITY}), Error);
}

TEST(Metric, RuleNames) {
  for (Rule r : {Rule::Default, Rule::Lamp, Rule::Clamp1}) EXPECT_EQ(parse_rule(rule_name(r)), r);
  EXPECT_STREQ(rule_name(Rule::Default), "default");
  EXPECT_STREQ(rule_name(Rule::Lamp), "lamp");
  EXPECT_STREQ(rule_name(Rule::Clamp1), "clamp1");
  EXPECT_THROW(parse_rule("Default"), Error);
  EXPECT_THROW(parse_rule(""), Error);
}

}  // namespace
}  // namespace airalign::eval
