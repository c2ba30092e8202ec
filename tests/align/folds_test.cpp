// Scene-disjoint folds: disjoint, covering, balanced, seeded, independent of row order.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>

#include "airalign/align/folds.h"
#include "airalign/common/error.h"

namespace airalign::align {
namespace {

std::vector<std::string> rows_for(int scenes, int seed_rows) {
  std::vector<std::string> r;
  for (int s = 0; s < scenes; ++s)
    for (int i = 0; i < 1 + (s * 7 + seed_rows) % 5; ++i) r.push_back("b" + std::to_string(1000 + s));
  return r;
}

TEST(SceneFolds, DisjointCoveringBalanced) {
  for (int k : {2, 3, 5, 7})
    for (int scenes : {k, k + 1, 13, 701}) {
      auto rows = rows_for(scenes, k);
      auto f = make_scene_folds(rows, k, 42);
      ASSERT_EQ(f.scenes.size(), static_cast<size_t>(k));
      std::set<std::string> all;
      size_t lo = SIZE_MAX, hi = 0;
      for (const auto& s : f.scenes) {
        lo = std::min(lo, s.size());
        hi = std::max(hi, s.size());
        for (const auto& x : s) EXPECT_TRUE(all.insert(x).second) << x << " in two folds";
      }
      EXPECT_EQ(all, std::set<std::string>(rows.begin(), rows.end()));
      EXPECT_LE(hi - lo, 1u) << "k=" << k << " scenes=" << scenes;
      // every row's fold is its scene's fold; train/held-out rows partition the table
      ASSERT_EQ(f.row_fold.size(), rows.size());
      for (size_t i = 0; i < rows.size(); ++i) EXPECT_EQ(f.row_fold[i], f.fold_of_scene(rows[i]));
      for (int fold = 0; fold < k; ++fold) {
        auto in = f.rows_in(fold), out = f.rows_not_in(fold);
        EXPECT_EQ(in.size() + out.size(), rows.size());
        std::set<std::string> held;
        for (auto i : in) held.insert(rows[static_cast<size_t>(i)]);
        for (auto i : out) EXPECT_EQ(held.count(rows[static_cast<size_t>(i)]), 0u);
      }
    }
}

TEST(SceneFolds, SeededAndIndependentOfRowOrder) {
  auto rows = rows_for(40, 3);
  auto a = make_scene_folds(rows, 5, 1), b = make_scene_folds(rows, 5, 1), c = make_scene_folds(rows, 5, 2);
  EXPECT_EQ(a.scenes, b.scenes);
  EXPECT_NE(a.scenes, c.scenes);
  auto rev = rows;
  std::reverse(rev.begin(), rev.end());
  EXPECT_EQ(make_scene_folds(rev, 5, 1).scenes, a.scenes);
  // the shuffle is not the identity: with 40 scenes, round-robin of the sorted list is very unlikely
  std::vector<std::string> sorted(rows.begin(), rows.end());
  std::sort(sorted.begin(), sorted.end());
  sorted.erase(std::unique(sorted.begin(), sorted.end()), sorted.end());
  std::vector<std::string> rr0;
  for (size_t i = 0; i < sorted.size(); i += 5) rr0.push_back(sorted[i]);
  EXPECT_NE(a.scenes[0], rr0);
}

TEST(SceneFolds, TooFewScenesIsAClearError) {
  try {
    make_scene_folds({"a", "a", "b"}, 3, 0);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("2 scene(s) cannot be split into 3"), std::string::npos) << e.what();
  }
}

TEST(SceneFolds, JsonListsScenesAndRows) {
  auto f = make_scene_folds({"x", "y", "y", "z"}, 3, 0);
  auto j = f.to_json();
  EXPECT_EQ(j["k"], 3);
  int64_t rows = 0;
  for (const auto& e : j["folds"]) rows += e["rows"].get<int64_t>();
  EXPECT_EQ(rows, 4);
}

}  // namespace
}  // namespace airalign::align
