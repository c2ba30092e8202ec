// `airalign ablate` end to end on synthetic stores: every row equals `train` with that row's switch (summary bit for
// bit) and its score equals what `predict` reports; the table's deltas and spreads; a run killed at random moments
// resumes to the uninterrupted table; more seeds extend a finished ablation; bad input is refused before DIR exists.
// A binary of its own (not test_align), so that the two longest suites run side by side under ctest -j.
#include <gtest/gtest.h>

#include <chrono>

#include <cmath>
#include <filesystem>
#include <map>
#include <string>

#include "airalign/align/config.h"
#include "airalign/common/fs.h"
#include "airalign/io/json.h"
#include "airalign/pipeline/ablation.h"
#include "airalign/pipeline/train.h"
#include "align/synthetic_store.h"
#include "crash_watch.h"
#include "test_paths.h"
#include "test_util.h"

namespace airalign::align {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using pipeline::train_from_store;
using test::shell_quote;

// 8 scenes (7 folds need 7), 24 pairs each with 2 self-pairs, f_cam 6, f_pts 5.
test::SynthOptions ablate_store_opts() {
  test::SynthOptions o;
  o.scenes = 8;
  o.pairs_per_scene = 24;
  o.self_per_scene = 2;
  o.cam_dim = 6;
  o.pts_dim = 5;
  return o;
}

// Also in EveryRowEqualsTrain... as config keys: change both together.
const char* kAblateArgs = "--epochs 3 --batch 64 --hidden 16 --lr 3e-3 --seed 3";

std::string ablate_cmd(const std::string& store, const std::string& out, const std::string& extra,
                       const std::string& args = kAblateArgs) {
  return "ablate --features " + shell_quote(store) + " --out " + shell_quote(out) + " --device " +
         test::device_flag() + " " + args + " " + extra;
}

class Ablate : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new test::TempDir();
    store_ = tmp_->str("store");
    test::write_synth_store(store_, ablate_store_opts());
    // A labelled test split: 3 other scenes, drawn with another seed, the same feature map.
    auto t = ablate_store_opts();
    t.scenes = 3;
    t.seed = 11;
    test_store_ = tmp_->str("test_store");
    test::write_synth_store(test_store_, t);
  }
  static void TearDownTestSuite() { delete tmp_; }
  static json table(const std::string& dir) { return io::read_json_file(dir + "/ablation.json"); }
  static test::TempDir* tmp_;
  static std::string store_, test_store_;
};
test::TempDir* Ablate::tmp_ = nullptr;
std::string Ablate::store_, Ablate::test_store_;

TEST_F(Ablate, EveryRowEqualsTrainWithItsSwitchAndIsScoredAsPredictScoresIt) {
  const auto dir = tmp_->str("all");
  auto r = test::run_cli(ablate_cmd(store_, dir, "--test " + shell_quote(test_store_)));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("| translation_no_pts |"), std::string::npos) << r.out;
  const json t = table(dir);
  EXPECT_TRUE(t.at("complete").get<bool>());
  EXPECT_EQ(t.at("scored_on").at("what"), "test");
  // The switches as `train --set` takes them, written here independently of the ablation's own row table.
  const std::vector<std::pair<std::string, std::string>> want = {
      {"main", ""},
      {"folds3", "folds=3"},
      {"folds7", "folds=7"},
      {"no_rel_ang", "rel_ang_loss=false"},
      {"no_rel_dist", "rel_dist_loss=false"},
      {"heading_cam_pts", "heading_input=cam+pts"},
      {"translation_no_cam", "translation_input=pts"},
      {"translation_no_pts", "translation_input=cam"}};
  ASSERT_EQ(t.at("rows").size(), want.size());
  const double main_score = t.at("rows")[0].at("score").at("mean").get<double>();
  std::set<double> scores;
  for (size_t i = 0; i < want.size(); ++i) {
    const auto& row = t.at("rows")[i];
    const auto& [name, flags] = want[i];
    SCOPED_TRACE(name);
    ASSERT_EQ(row.at("name"), name);
    ASSERT_EQ(row.at("runs").size(), 1u);
    const std::string rel = row.at("runs")[0].at("dir");
    EXPECT_EQ(rel, name + "/seed_3");
    // The same run through the function `train` calls (in this process: a CLI start per row costs more than the
    // run): summary, folds and held-out predictions bit for bit.
    const auto ref = tmp_->str("train_" + name);
    TrainConfig cfg;
    for (const char* kv : {"epochs=3", "batch=64", "hidden=16", "lr=3e-3", "seed=3"}) cfg.set(kv);
    cfg.set("device=" + test::device_flag());
    if (!flags.empty()) cfg.set(flags);
    (void)train_from_store(store_, ref, cfg);
    for (const char* f : {"summary.json", "folds.json", "config.json", "heldout_predictions.csv"})
      EXPECT_EQ(read_file(dir + "/" + rel + "/" + f), read_file(ref + "/" + f)) << f;
    // The score is what `predict` reports on the labelled test store (its own evaluate call, same rule).
    const auto pj = io::read_json_file(dir + "/predict/" + rel + "/predict.json");
    const double score = row.at("score").at("mean").get<double>();
    EXPECT_NEAR(score, pj.at("metrics").at("score").get<double>(), 1e-12 * std::max(1.0, score));
    EXPECT_NEAR(row.at("dist").at("mean").get<double>(), pj.at("metrics").at("dist").get<double>(), 1e-12);
    EXPECT_NEAR(row.at("ang").at("mean").get<double>(), pj.at("metrics").at("ang").get<double>(), 1e-12);
    EXPECT_EQ(row.at("delta_score").get<double>(), score - main_score);
    EXPECT_TRUE(row.at("score").at("sd").is_null());   // one seed: no spread
    EXPECT_TRUE(row.at("above_noise").is_null());
    EXPECT_GT(row.at("paper").at("score").get<double>(), 0.002);
    scores.insert(score);
  }
  EXPECT_GE(scores.size(), 6u) << "the switches should change the results";
  // The table for people: every row, the paper's values, the chart.
  const auto md = read_file(dir + "/ablation.md");
  for (const auto& [name, flags] : want) EXPECT_NE(md.find("| " + name + " |"), std::string::npos) << name;
  for (const char* paper : {"0.002790", "0.004239", "0.007252", "0.005090"})
    EXPECT_NE(md.find(paper), std::string::npos) << paper;
  EXPECT_NE(read_file(dir + "/ablation.html").find("<img src=\"ablation.svg\""), std::string::npos);
  const auto svg = read_file(dir + "/ablation.svg");
  size_t bars = 0;
  for (size_t p = svg.find("class=\"bar\""); p != std::string::npos; p = svg.find("class=\"bar\"", p + 1)) ++bars;
  EXPECT_EQ(bars, 16u);  // ours and the paper's for each of the 8 rows
  // Each row is an ordinary run folder: `predict` takes it.
  auto pr = test::run_cli("predict --features " + shell_quote(test_store_) + " --model " +
                          shell_quote(dir + "/folds7/seed_3") + " --out " + shell_quote(tmp_->str("p7")) +
                          " --device " + test::device_flag());
  EXPECT_EQ(pr.exit_code, 0) << pr.err;
}

TEST_F(Ablate, KilledAtRandomMomentsResumesToTheSameTableAndMoreSeedsExtendIt) {
  const std::string extra = "--rows no_rel_dist --seeds 2";
  const auto ref = tmp_->str("ref");
  const auto t_ref0 = std::chrono::steady_clock::now();
  auto r = test::run_cli(ablate_cmd(store_, ref, extra));
  // The kills below are timed against this uninterrupted run, so that a fast machine still sees several.
  const double t_ref = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_ref0).count();
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("the main row runs too"), std::string::npos) << r.err;
  const json t = table(ref);
  ASSERT_EQ(t.at("rows").size(), 2u);
  EXPECT_EQ(t.at("scored_on").at("what"), "cross_validated");
  // Two seeds: spreads and a noise verdict; the scores are the runs' cross-validated scores.
  for (const auto& row : t.at("rows")) {
    ASSERT_EQ(row.at("runs").size(), 2u);
    EXPECT_GT(row.at("score").at("sd").get<double>(), 0.0);
    for (const auto& run : row.at("runs")) {
      const auto s = io::read_json_file(ref + "/" + run.at("dir").get<std::string>() + "/summary.json");
      EXPECT_EQ(run.at("score").get<double>(), s.at("cv").at("score").get<double>());
    }
    const double a = row.at("runs")[0].at("score"), b = row.at("runs")[1].at("score");
    EXPECT_NEAR(row.at("score").at("mean").get<double>(), (a + b) / 2, 1e-15);
    EXPECT_NEAR(row.at("score").at("sd").get<double>(), std::abs(a - b) / std::sqrt(2.0), 1e-12);
  }
  EXPECT_TRUE(t.at("rows")[0].at("above_noise").is_null());  // main against itself
  EXPECT_TRUE(t.at("rows")[1].at("above_noise").is_boolean());
  const double se = t.at("rows")[1].at("delta_se");
  const double sd_m = t.at("rows")[0].at("score").at("sd"), sd_r = t.at("rows")[1].at("score").at("sd");
  EXPECT_NEAR(se, std::sqrt(sd_m * sd_m / 2 + sd_r * sd_r / 2), 1e-15);
  EXPECT_NE(read_file(ref + "/ablation.md").find(" ± "), std::string::npos);

  // kill -9 at random moments (start-up, mid-epoch, between runs, while the table is written), rerun after each.
  const auto run = tmp_->str("killed");
  const std::string cmd = std::string(AIRALIGN_CLI) + " " + ablate_cmd(store_, run, extra) + " >/dev/null 2>&1";
  test::KillPlanRandom dice;
  int kills = 0;
  for (double at = dice.uniform(0.1, 0.35) * t_ref; kills < 40; at *= dice.uniform(1.2, 1.8)) {
    auto k = test::run_and_kill(cmd, run, test::KillAt::after(at), 120);
    if (!k.killed) {
      ASSERT_EQ(k.exit_code, 0) << "after " << kills << " kills";
      break;
    }
    ++kills;
  }
  EXPECT_GE(kills, 2) << "the uninterrupted run took " << t_ref << " s";
  r = test::run_cli(ablate_cmd(store_, run, extra));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(read_file(run + "/ablation.json"), read_file(ref + "/ablation.json")) << kills << " kills";
  EXPECT_EQ(read_file(run + "/ablation.md"), read_file(ref + "/ablation.md"));
  for (const char* rel : {"main/seed_3", "main/seed_4", "no_rel_dist/seed_3", "no_rel_dist/seed_4"})
    EXPECT_EQ(read_file(run + "/" + rel + "/summary.json"), read_file(ref + "/" + rel + "/summary.json")) << rel;

  // A third seed: the two finished seeds are read back as they are, one new run per row.
  r = test::run_cli(ablate_cmd(store_, ref, "--rows no_rel_dist --seeds 3"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("resuming"), std::string::npos);
  const json t3 = table(ref);
  for (size_t i = 0; i < 2; ++i) {
    ASSERT_EQ(t3.at("rows")[i].at("runs").size(), 3u);
    EXPECT_EQ(t3.at("rows")[i].at("runs")[0], t.at("rows")[i].at("runs")[0]);
    EXPECT_EQ(t3.at("rows")[i].at("runs")[1], t.at("rows")[i].at("runs")[1]);
    EXPECT_EQ(t3.at("rows")[i].at("runs")[2].at("seed"), 5);
  }
}

TEST_F(Ablate, BadInputIsRefusedBeforeAnythingIsWritten) {
  struct Case {
    std::string name, cmd;
    int exit_code;
    std::vector<std::string> says;
  };
  const auto unlabelled = tmp_->str("unlabelled");
  auto u = ablate_store_opts();
  u.labels = false;
  test::write_synth_store(unlabelled, u);
  const auto few = tmp_->str("six_scenes");
  auto f = ablate_store_opts();
  f.scenes = 6;
  test::write_synth_store(few, f);
  const auto wide = tmp_->str("wide");
  auto w = ablate_store_opts();
  w.cam_dim = 7;
  test::write_synth_store(wide, w);
  auto out = [&](const std::string& n) { return tmp_->str("bad_" + n); };
  const std::vector<Case> cases = {
      {"unknown row", ablate_cmd(store_, out("row"), "--rows main,folds4"), 2, {"--rows folds4", "translation_no_pts"}},
      {"varied key", ablate_cmd(store_, out("key"), "--set folds=3"), 2, {"folds=3", "the rows set this key"}},
      {"truth alone", ablate_cmd(store_, out("truth"), "--truth " + shell_quote(store_)), 2, {"needs --test"}},
      {"seeds", ablate_cmd(store_, out("seeds"), "--seeds 0"), 2, {"--seeds 0"}},
      {"no labels", ablate_cmd(unlabelled, out("labels"), ""), 1, {unlabelled, "no labels"}},
      {"test without labels", ablate_cmd(store_, out("test"), "--test " + shell_quote(unlabelled)), 1,
       {unlabelled, "--truth"}},
      {"too few scenes", ablate_cmd(few, out("scenes"), ""), 1, {few, "row folds7"}},
      {"other features", ablate_cmd(store_, out("wide"), "--test " + shell_quote(wide)), 1, {wide, "f_cam width"}},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    auto r = test::run_cli(c.cmd);
    EXPECT_EQ(r.exit_code, c.exit_code) << r.err;
    for (const auto& s : c.says) EXPECT_NE(r.err.find(s), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("ablate: run "), std::string::npos) << "training started: " << r.err;
  }
  for (const char* n : {"row", "key", "truth", "seeds", "labels", "test", "scenes", "wide"})
    EXPECT_FALSE(fs::exists(out(n))) << n;

  // A folder that holds another ablation (other epochs), or something else, is refused and left as it is.
  const auto other = out("other");
  auto r = test::run_cli(ablate_cmd(store_, other, "--rows main", "--epochs 1 --batch 64 --hidden 16 --lr 3e-3 --seed 3"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto before = test::snapshot_files(other);
  r = test::run_cli(ablate_cmd(store_, other, "--rows main"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("holds another ablation's rows: epochs (this folder: 1, now: 3)"), std::string::npos) << r.err;
  EXPECT_EQ(test::snapshot_files(other), before);
  const auto busy = out("busy");
  test::write_file(busy + "/notes.txt", "mine\n");
  r = test::run_cli(ablate_cmd(store_, busy, ""));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("not an airalign ablation"), std::string::npos) << r.err;
  EXPECT_EQ(test::list_names(busy), std::vector<std::string>{"notes.txt"});
}

}  // namespace
}  // namespace airalign::align
