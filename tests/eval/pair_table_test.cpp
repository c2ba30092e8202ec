// Loading eval inputs (result.txt or predictions.csv, told apart by the header) and matching them by pair index.
#include "airalign/eval/pair_table.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "airalign/features/store.h"

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "test_util.h"

namespace airalign::eval {
namespace {

const std::string kHeader = "pair_index,heading,range,heading_spread_deg,range_std\n";

using test::error_of;

class PairTableTest : public ::testing::Test {
 protected:
  std::string put(const std::string& name, const std::string& text) {
    std::string p = dir_.str(name);
    write_file_atomic(p, text);
    return p;
  }
  test::TempDir dir_;
};

TEST_F(PairTableTest, DetectsKinds) {
  auto t = load_pair_table(put("a.txt", "1 2\n3 4\n"));
  EXPECT_EQ(t.kind, TableKind::ResultTxt);
  EXPECT_EQ(t.pair_index, (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(t.heading, (std::vector<double>{1, 3}));
  auto c = load_pair_table(put("a.csv", kHeader + "1,5,6,0,0\n0,7,8,0,0\n"));
  EXPECT_EQ(c.kind, TableKind::PredictionsCsv);
  EXPECT_EQ(c.pair_index, (std::vector<int64_t>{1, 0}));
  EXPECT_EQ(c.line, (std::vector<size_t>{2, 3}));
  // The extension does not matter; the header does.
  EXPECT_EQ(load_pair_table(put("b.csv", "1,2\n")).kind, TableKind::ResultTxt);
  EXPECT_EQ(load_pair_table(put("b.txt", kHeader)).kind, TableKind::PredictionsCsv);
}

TEST_F(PairTableTest, DirectoryThatIsNoStoreIsRefused) {
  std::string msg = error_of([&] { load_pair_table(dir_.path()); });
  EXPECT_NE(msg.find("not a feature store"), std::string::npos) << msg;
}

TEST_F(PairTableTest, LabelledFeatureStoreGivesItsLabels) {
  features::StoreSpec s;
  s.split = "train";
  s.feature_recipe = "r";
  s.backbone_file = "w";
  s.cam_dim = 2;
  s.pts_dim = 2;
  s.labels = true;
  for (int i = 0; i < 3; ++i) s.pairs.push_back({i, "A", "j", "a", i == 0 ? "a" : "b"});
  s.shards = {{"A", "A", {2, 0, 1}}};
  auto dir = dir_.str("store");
  features::StoreWriter w(dir, s);
  features::ShardData d;
  d.name = "A";
  d.device = "cpu";
  d.pair_index = at::tensor(std::vector<int64_t>{2, 0, 1}, at::kLong);
  d.f_cam = at::zeros({3, 2});
  d.f_pts = at::zeros({3, 2});
  d.heading = at::tensor(std::vector<double>{-20.0, 0.0, 140.0}, at::kDouble);
  d.range = at::tensor(std::vector<double>{2.5, 0.0, -17.5}, at::kDouble);
  w.write_shard(d);
  auto t = load_pair_table(dir);
  EXPECT_EQ(t.kind, TableKind::FeatureStore);
  EXPECT_EQ(t.pair_index, (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(t.heading, (std::vector<double>{0.0, 140.0, -20.0}));
  EXPECT_EQ(t.range, (std::vector<double>{0.0, -17.5, 2.5}));
  auto p = load_pair_table(put("p.txt", "0 0\n140 -17.5\n-20 2.5\n"));
  auto m = match_pairs(p, t);
  EXPECT_EQ(m.size(), 3u);
  EXPECT_EQ(m.true_heading[2], -20.0);
  auto p4 = load_pair_table(put("p4.txt", "0 0\n140 -17.5\n-20 2.5\n1 1\n"));
  std::string msg = error_of([&] { match_pairs(p4, t); });
  EXPECT_NE(msg.find("row count mismatch"), std::string::npos) << msg;
}

TEST_F(PairTableTest, MatchTwoResultTxt) {
  auto p = load_pair_table(put("p.txt", "1 2\n3 4\n")), t = load_pair_table(put("t.txt", "5 6\n7 8\n"));
  auto m = match_pairs(p, t);
  EXPECT_EQ(m.pair_index, (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(m.pred_heading, (std::vector<double>{1, 3}));
  EXPECT_EQ(m.true_range, (std::vector<double>{6, 8}));
  auto t3 = load_pair_table(put("t3.txt", "5 6\n7 8\n9 10\n"));
  std::string msg = error_of([&] { match_pairs(p, t3); });
  EXPECT_NE(msg.find("p.txt (result.txt) has 2 rows"), std::string::npos) << msg;
  EXPECT_NE(msg.find("t3.txt (result.txt) has 3 rows"), std::string::npos) << msg;
}

TEST_F(PairTableTest, MatchTwoCsvJoinsOnIndex) {
  auto p = load_pair_table(put("p.csv", kHeader + "2,20,-2,0,0\n0,0,0,0,0\n1,10,-1,0,0\n"));
  auto t = load_pair_table(put("t.csv", kHeader + "1,11,-1.5,0,0\n2,21,-2.5,0,0\n0,1,0.5,0,0\n"));
  auto m = match_pairs(p, t);
  EXPECT_EQ(m.pair_index, (std::vector<int64_t>{0, 1, 2}));
  EXPECT_EQ(m.pred_heading, (std::vector<double>{0, 10, 20}));
  EXPECT_EQ(m.true_heading, (std::vector<double>{1, 11, 21}));
  EXPECT_EQ(m.true_range, (std::vector<double>{0.5, -1.5, -2.5}));
  // Sparse indices are fine when both have the same set.
  auto ps = load_pair_table(put("ps.csv", kHeader + "100,1,1,0,0\n7,2,2,0,0\n"));
  auto ts = load_pair_table(put("ts.csv", kHeader + "7,3,3,0,0\n100,4,4,0,0\n"));
  EXPECT_EQ(match_pairs(ps, ts).pair_index, (std::vector<int64_t>{7, 100}));
  // A missing index is named, with the file that has it and the one that lacks it.
  auto t2 = load_pair_table(put("t2.csv", kHeader + "0,1,0.5,0,0\n2,21,-2.5,0,0\n"));
  std::string msg = error_of([&] { match_pairs(p, t2); });
  EXPECT_NE(msg.find("pair_index 1 (line 4 of"), std::string::npos) << msg;
  EXPECT_NE(msg.find("p.csv (predictions.csv)) is missing from"), std::string::npos) << msg;
  EXPECT_NE(msg.find("t2.csv"), std::string::npos) << msg;
  auto t4 = load_pair_table(put("t4.csv", kHeader + "0,1,0.5,0,0\n1,1,0.5,0,0\n2,21,-2.5,0,0\n3,1,1,0,0\n"));
  msg = error_of([&] { match_pairs(p, t4); });
  EXPECT_NE(msg.find("pair_index 3"), std::string::npos) << msg;
  EXPECT_NE(msg.find("missing from " + dir_.str("p.csv")), std::string::npos) << msg;
}

TEST_F(PairTableTest, MatchCsvWithResultTxt) {
  auto txt = load_pair_table(put("t.txt", "1 2\n3 4\n5 6\n"));
  auto csv = load_pair_table(put("p.csv", kHeader + "2,50,60,0,0\n0,10,20,0,0\n1,30,40,0,0\n"));
  auto m = match_pairs(csv, txt);
  EXPECT_EQ(m.pred_heading, (std::vector<double>{10, 30, 50}));
  EXPECT_EQ(m.true_heading, (std::vector<double>{1, 3, 5}));
  auto m2 = match_pairs(txt, csv);  // either side may be the CSV
  EXPECT_EQ(m2.true_range, (std::vector<double>{20, 40, 60}));
  // Indices must be exactly 0..n-1.
  auto off = load_pair_table(put("off.csv", kHeader + "1,0,0,0,0\n2,0,0,0,0\n3,0,0,0,0\n"));
  std::string msg = error_of([&] { match_pairs(off, txt); });
  EXPECT_NE(msg.find("pair_index 0"), std::string::npos) << msg;
  EXPECT_NE(msg.find("holds pairs 0..2"), std::string::npos) << msg;
  auto two = load_pair_table(put("two.csv", kHeader + "0,0,0,0,0\n1,0,0,0,0\n"));
  msg = error_of([&] { match_pairs(two, txt); });
  EXPECT_NE(msg.find("two.csv (predictions.csv) has 2 rows"), std::string::npos) << msg;
  EXPECT_NE(msg.find("t.txt (result.txt) has 3 rows"), std::string::npos) << msg;
}

}  // namespace
}  // namespace airalign::eval
