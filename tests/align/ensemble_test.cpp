// The ensemble's combination rule (docs/method.md §5) and the PairUAV snap (docs/pairuav.md §3.2).
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "airalign/align/ensemble.h"
#include "airalign/align/snap.h"
#include "airalign/common/error.h"

namespace airalign::align {
namespace {

using test::kPi;

// members' headings (degrees) for one pair each column: unit [M, N, 2]
at::Tensor units(const std::vector<std::vector<double>>& deg) {
  const int64_t m = static_cast<int64_t>(deg.size()), n = static_cast<int64_t>(deg[0].size());
  auto u = at::empty({m, n, 2}, at::kDouble);
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) {
      u[i][j][0] = std::cos(deg[i][j] * kPi / 180);
      u[i][j][1] = std::sin(deg[i][j] * kPi / 180);
    }
  return u;
}

TEST(Ensemble, VectorAveragingAcrossTheWrap) {
  // pair 0: 350°, 10°, 10°; pair 1: 170°, −170°, 180° -> 180°; pair 2: 20°, 40°, 90° -> atan2(Σ sin, Σ cos)
  auto c = combine_members(units({{350, 170, 20}, {10, -170, 40}, {10, 180, 90}}), at::zeros({3, 3}, at::kDouble));
  // members 350, 10, 10: the mean vector points to atan2(sin350 + 2 sin10, cos350 + 2 cos10)
  const double s = std::sin(350 * kPi / 180) + 2 * std::sin(10 * kPi / 180);
  const double co = std::cos(350 * kPi / 180) + 2 * std::cos(10 * kPi / 180);
  EXPECT_NEAR(c.heading[0].item<double>(), std::atan2(s, co) * 180 / kPi, 1e-9);
  EXPECT_NEAR(std::abs(c.heading[1].item<double>()), 180.0, 1e-9);
  const double s2 = std::sin(20 * kPi / 180) + std::sin(40 * kPi / 180) + std::sin(90 * kPi / 180);
  const double c2 = std::cos(20 * kPi / 180) + std::cos(40 * kPi / 180) + std::cos(90 * kPi / 180);
  EXPECT_NEAR(c.heading[2].item<double>(), std::atan2(s2, c2) * 180 / kPi, 1e-9);

  // 350° and 10° give 0° (an arithmetic mean of the angles would say 180°)
  auto two = combine_members(units({{350}, {10}}), at::zeros({2, 1}, at::kDouble));
  EXPECT_NEAR(two.heading[0].item<double>(), 0.0, 1e-9);
  EXPECT_NEAR(two.heading_spread_deg[0].item<double>(), 10.0, 1e-9);  // each member is 10° from 0°
}

TEST(Ensemble, SpreadsAreMeanAngularDeviationAndPopulationStd) {
  auto c = combine_members(units({{30, 5}, {30, -5}, {30, 5}, {30, -5}}),
                           at::tensor({10.0, 1.0, 20.0, 1.0, 30.0, 1.0, 40.0, 1.0}, at::kDouble).view({4, 2}));
  EXPECT_NEAR(c.heading[0].item<double>(), 30.0, 1e-9);
  EXPECT_NEAR(c.heading_spread_deg[0].item<double>(), 0.0, 1e-9);
  EXPECT_NEAR(c.heading[1].item<double>(), 0.0, 1e-9);
  EXPECT_NEAR(c.heading_spread_deg[1].item<double>(), 5.0, 1e-9);
  EXPECT_NEAR(c.range[0].item<double>(), 25.0, 1e-12);
  EXPECT_NEAR(c.range_std[0].item<double>(), std::sqrt((225.0 + 25 + 25 + 225) / 4.0), 1e-12);
  EXPECT_NEAR(c.range_std[1].item<double>(), 0.0, 1e-12);
  auto one = combine_members(units({{123}}), at::tensor({7.5}, at::kDouble).view({1, 1}));
  EXPECT_NEAR(one.heading[0].item<double>(), 123.0, 1e-9);
  EXPECT_EQ(one.heading_spread_deg[0].item<double>(), 0.0);
  EXPECT_EQ(one.range_std[0].item<double>(), 0.0);
  EXPECT_THROW(combine_members(at::zeros({2, 3, 3}), at::zeros({2, 3})), Error);
}

TEST(Snap, LegalOffsetsOfPairUav) {
  const auto& d = pairuav_offsets();
  EXPECT_EQ(d.size(), 211u);  // docs/pairuav.md §3.2
  EXPECT_EQ(d.front(), -264);
  EXPECT_EQ(d.back(), 264);
  EXPECT_TRUE(std::binary_search(d.begin(), d.end(), 0));
  EXPECT_TRUE(std::binary_search(d.begin(), d.end(), 4));   // frames 1 -> 2
  EXPECT_FALSE(std::binary_search(d.begin(), d.end(), 1));  // no two frames are one step apart
}

// σ of one step of D in each quantity (4° and 0.5 m)
const SnapOptions kSteps{4.0, 0.5};

TEST(Snap, RecoversTheOffsetFromNoisyPredictions) {
  // labels checked by hand in docs/pairuav.md §3.2: 20_14 -> D = -30 -> (-120°, +15 m); 01_30 -> (-144°, -72 m);
  // 13_01 -> (124°, 29.5 m); 02_01 -> (-16°, +2 m)
  struct Case {
    double h, r;
    int64_t d;
  };
  for (auto c : {Case{-120, 15, -30}, Case{-144, -72, 144}, Case{124, 29.5, -59}, Case{-16, 2, -4}}) {
    auto s = snap_pairuav(c.h + 1.3, c.r - 0.2, kSteps);
    EXPECT_EQ(s.offset, c.d);
    EXPECT_NEAR(s.heading, c.h, 1e-12);
    EXPECT_NEAR(s.range, c.r, 1e-12);
  }
  // heading alone is ambiguous every 90 steps; the range decides: D = 90 gives (0°, −45 m)
  auto s = snap_pairuav(359.0, -44.8, kSteps);
  EXPECT_EQ(s.offset, 90);
  EXPECT_EQ(s.heading, 0.0);
  EXPECT_EQ(s.range, -45.0);
  // the cost: (Δh/σ_h)² + (Δr/σ_r)²
  auto t = snap_pairuav(-118.0, 15.25, kSteps);
  EXPECT_EQ(t.offset, -30);
  EXPECT_NEAR(t.cost, (2.0 / 4.0) * (2.0 / 4.0) + (0.25 / 0.5) * (0.25 / 0.5), 1e-12);
  EXPECT_THROW(snap_pairuav(NAN, 0, kSteps), Error);
  EXPECT_THROW(snap_pairuav(0, 0, SnapOptions{}), Error);  // σ must be given
  // a precise heading and a rough range: the heading decides D modulo 90 and the range only picks among those
  auto u = snap_pairuav(-119.5, 14.0, SnapOptions{0.1, 5.0});
  EXPECT_EQ(u.offset, -30);
  auto v = snap_pairuav(-119.5, 14.0, SnapOptions{50.0, 0.1});  // the other way round: the range decides
  EXPECT_NE(v.offset, -30);
  EXPECT_EQ(v.offset, -29);  // range 14.5 m
}

}  // namespace
}  // namespace airalign::align
