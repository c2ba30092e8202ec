// `airalign train` and `airalign predict` end to end on synthetic stores: learning, model selection, the run folder,
// resume after kill -9 (at fixed points, at timed moments, at seeded random moments under a reader that checks no
// final-named file is ever partial), the ensemble, result.txt / submission.zip, and refusals of bad input without
// partial output.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <random>
#include <regex>
#include <set>
#include <sstream>

#include "airalign/align/config.h"
#include "airalign/align/ensemble.h"
#include "airalign/align/snap.h"
#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "airalign/data/labels.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/features/store.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/metric.h"
#include "crash_watch.h"
#include "synthetic_store.h"
#include "test_util.h"
#include "train_runs.h"

#if AIRALIGN_HAVE_LIBZIP
#include <zip.h>
#endif

namespace airalign::align {
namespace {

namespace fs = std::filesystem;
using test::shell_quote;

// The heads here are tiny: on a shared 2-core machine OpenMP's spinning between two threads costs more than it
// gives (3x slower). The runs these tests compare all use the same thread count. A user's setting is kept.
const bool kOneThread = [] { return setenv("AIRALIGN_THREADS", "1", 0) == 0; }();

// The learnable run, trained once (ctest runs each TEST in its own process, so the checks that use this run are
// parts of one TEST).
struct Trained {
  test::TempDir tmp;
  std::string store, run;
  std::vector<test::SynthRow> rows;
  test::RunResult result;
};
Trained* g = nullptr;

test::SynthOptions opts() {
  test::SynthOptions o;
  o.scenes = 6;
  o.pairs_per_scene = 400;
  return o;
}

void LearnsASmoothFunctionToAHeldOutScoreBelow002() {
  auto s = io::read_json_file(g->run + "/summary.json");
  const double cv = s["cv"]["score"].get<double>();
  EXPECT_LT(cv, 0.02) << s.dump(1);
  ASSERT_EQ(s["folds"].size(), 3u);
  for (const auto& f : s["folds"]) EXPECT_LT(f["score"].get<double>(), 0.03) << f.dump();
  // the pooled score is the metric of the out-of-fold predictions against the labels
  auto oof = eval::read_predictions_csv(g->run + "/heldout_predictions.csv");
  ASSERT_EQ(oof.rows.size(), g->rows.size());
  std::vector<double> ph, pr, th, tr;
  for (const auto& r : oof.rows) {
    ph.push_back(r.heading);
    pr.push_back(r.range);
    th.push_back(g->rows[static_cast<size_t>(r.pair_index)].heading);
    tr.push_back(g->rows[static_cast<size_t>(r.pair_index)].range);
  }
  auto m = eval::evaluate(ph, pr, th, tr, eval::Rule::Default);
  EXPECT_NEAR(m.score, cv, 1e-9);
  EXPECT_GT(m.skipped_ang, 0u);  // self-pairs and the heading-zero rows are left out, as the metric says
  // progress with a rate and an ETA went to stderr
  EXPECT_NE(g->result.err.find("pairs/s"), std::string::npos) << g->result.err;
  EXPECT_NE(g->result.err.find("ETA"), std::string::npos) << g->result.err;
  EXPECT_NE(g->result.err.find("leaves out"), std::string::npos) << g->result.err;
}

void RunFolderHoldsFoldsLogPlotsAndTheSelectedEpochs() {
  // folds.json: scene-disjoint, covering, balanced
  auto folds = io::read_json_file(g->run + "/folds.json");
  std::set<std::string> seen;
  for (const auto& f : folds["folds"]) {
    EXPECT_EQ(f["scenes"].size(), 2u);
    for (const auto& sc : f["scenes"]) EXPECT_TRUE(seen.insert(sc.get<std::string>()).second);
  }
  EXPECT_EQ(seen.size(), 6u);
  // log.csv: one row per fold and epoch; the selected epoch of every fold is the first argmin of its score
  auto log = csv(g->run + "/log.csv");
  ASSERT_EQ(log.size(), 1u + 3 * 40);
  const auto& head = log[0];
  auto col = [&](const std::string& name) {
    auto it = std::find(head.begin(), head.end(), name);
    EXPECT_NE(it, head.end()) << name;
    return static_cast<size_t>(it - head.begin());
  };
  auto summary = io::read_json_file(g->run + "/summary.json");
  for (int k = 0; k < 3; ++k) {
    double best = INFINITY;
    int64_t best_epoch = 0;
    for (size_t i = 1; i < log.size(); ++i)
      if (std::stoi(log[i][col("fold")]) == k) {
        double v = std::stod(log[i][col("val_score")]);
        EXPECT_TRUE(std::isfinite(std::stod(log[i][col("l_rel_ang")])));
        if (v < best) best = v, best_epoch = std::stoll(log[i][col("epoch")]);
      }
    EXPECT_EQ(summary["folds"][k]["best_epoch"].get<int64_t>(), best_epoch);
    EXPECT_NEAR(summary["folds"][k]["score"].get<double>(), best, 1e-8 * std::max(1.0, best));
    auto cfg = io::read_json_file(g->run + "/fold_" + std::to_string(k) + "/config.json");
    EXPECT_EQ(cfg["epoch"].get<int64_t>(), best_epoch);
    EXPECT_TRUE(fs::exists(g->run + "/fold_" + std::to_string(k) + "/best.safetensors"));
    auto st = io::SafetensorsFile::open(g->run + "/fold_" + std::to_string(k) + "/best.safetensors");
    EXPECT_TRUE(st->contains("norm.cam_mean"));  // standardisation travels with the weights
    EXPECT_TRUE(st->contains("heading_head.0.weight"));
  }
  for (const char* f : {"curves.svg", "fold_0/curves.svg", "config.json", "run.json"})
    EXPECT_TRUE(fs::exists(g->run + "/" + f)) << f;
  auto svg = read_file(g->run + "/curves.svg");
  EXPECT_NE(svg.find("<svg"), std::string::npos);
  EXPECT_NE(svg.find("fold 2"), std::string::npos);
  // RUN/config.json is a complete config usable as --config
  auto c = io::read_json_file(g->run + "/config.json");
  EXPECT_EQ(c["hidden"], 64);
  EXPECT_EQ(c["folds"], 3);
  EXPECT_EQ(c["standardize"], true);
}

void RerunningAFinishedRunRetrainsNothing() {
  auto before = read_file(g->run + "/fold_0/last.safetensors");
  auto r = test::run_cli(train_cmd(g->store, g->run,
                                   "--folds 3 --epochs 40 --batch 128 --hidden 64 --lr 3e-3 --seed 5 --set "
                                   "standardize=true"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("already finished"), std::string::npos) << r.err;
  EXPECT_EQ(read_file(g->run + "/fold_0/last.safetensors"), before);
  // another config on the same RUN is refused, naming what differs
  auto o =
      test::run_cli(train_cmd(g->store, g->run, "--folds 3 --epochs 41 --batch 128 --hidden 64 --lr 3e-3 --seed 5"));
  EXPECT_NE(o.exit_code, 0);
  EXPECT_NE(o.err.find("epochs"), std::string::npos) << o.err;
  EXPECT_EQ(read_file(g->run + "/fold_0/last.safetensors"), before);
}

void PredictOnATestStoreWritesResultTxtInOfficialOrder() {
  auto o = opts();
  o.labels = false;
  o.shards_per_scene = 3;
  auto store = g->tmp.str("test_store");
  auto rows = test::write_synth_store(store, o);
  auto out = g->tmp.str("pred_test");
  auto r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(store) + " --model " +
                         shell_quote(g->run) + " --out " + shell_quote(out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto res = lines_of(out + "/result.txt");
  ASSERT_EQ(res.size(), rows.size());
  auto pred = eval::read_predictions_csv(out + "/predictions.csv");
  ASSERT_EQ(pred.rows.size(), rows.size());
  const std::regex line(R"(^-?[0-9]+\.[0-9]{6} -?[0-9]+\.[0-9]{6}$)");
  auto f6 = [](double v) {  // "%.6f", a value that prints as -0.000000 is zero
    auto s = fmt::format("{:.6f}", v);
    return s == "-0.000000" ? std::string("0.000000") : s;
  };
  size_t self = 0;
  std::vector<double> herr, rerr;
  for (size_t i = 0; i < rows.size(); ++i) {
    EXPECT_EQ(pred.rows[i].pair_index, static_cast<int64_t>(i));  // sorted by pair_index
    EXPECT_TRUE(std::regex_match(res[i], line)) << i << ": " << res[i];
    EXPECT_EQ(res[i], f6(pred.rows[i].heading) + " " + f6(pred.rows[i].range)) << i;
    if (rows[i].fa == rows[i].fb) {
      ++self;
      EXPECT_EQ(res[i], "0.000000 0.000000") << i;
      EXPECT_EQ(pred.rows[i].heading, 0.0);
      EXPECT_EQ(pred.rows[i].range, 0.0);
      EXPECT_EQ(pred.rows[i].heading_spread_deg, 0.0);
    } else {
      herr.push_back(
          angles::circular_distance(angles::floor_mod360(pred.rows[i].heading), angles::floor_mod360(rows[i].heading)));
      rerr.push_back(std::abs(pred.rows[i].range - rows[i].range));
    }
  }
  // learnt: typical errors are small (the test store has the training store's feature function). The extremes
  // near ±132 m sit at the sigmoid's asymptotes (t_min/t_max, docs/method.md §3) and are learnt last, hence medians.
  std::sort(herr.begin(), herr.end());
  std::sort(rerr.begin(), rerr.end());
  EXPECT_LT(herr[herr.size() / 2], 2.0);
  EXPECT_LT(rerr[rerr.size() / 2], 1.5);
  EXPECT_EQ(self, 6u * 8u);
  // the ensemble called directly on one pair's features gives the same numbers as predict
  auto t = features::load_store(store);
  auto ens = Ensemble::load(g->run);
  EXPECT_EQ(ens.size(), 3u);
  for (int64_t i : {9, 250, 2399}) {
    auto p = ens.predict(t.f_cam[i], t.f_pts[i]);
    // float32 GEMMs of one row and of a chunk differ in the last bits
    EXPECT_NEAR(p.heading_deg, pred.rows[static_cast<size_t>(i)].heading, 1e-3);
    EXPECT_NEAR(p.range_m, pred.rows[static_cast<size_t>(i)].range, 1e-3);
    EXPECT_NEAR(p.range_std, pred.rows[static_cast<size_t>(i)].range_std, 1e-3);
    EXPECT_NEAR(p.heading_spread_deg, pred.rows[static_cast<size_t>(i)].heading_spread_deg, 1e-3);
    EXPECT_GE(p.heading_spread_deg, 0.0);
  }
#if AIRALIGN_HAVE_LIBZIP
  int err = 0;
  zip_t* z = zip_open((out + "/submission.zip").c_str(), ZIP_RDONLY, &err);
  ASSERT_NE(z, nullptr);
  ASSERT_EQ(zip_get_num_entries(z, 0), 1);
  EXPECT_STREQ(zip_get_name(z, 0, 0), "result.txt");
  zip_close(z);
#else
  EXPECT_TRUE(fs::exists(out + "/submission.zip"));
#endif
}

void PredictOnALabelledStoreScoresAndWritesNoResultTxt() {
  auto out = g->tmp.str("pred_train");
  fs::create_directories(out);
  write_file_atomic(out + "/result.txt", "stale\n");
  auto r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(g->store) +
                         " --model " + shell_quote(g->run) + " --out " + shell_quote(out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(out + "/predictions.csv"));
  EXPECT_FALSE(fs::exists(out + "/result.txt"));  // a stale one of an earlier run is removed
  EXPECT_NE(r.err.find("score"), std::string::npos);
  auto info = io::read_json_file(out + "/predict.json");
  EXPECT_TRUE(info.contains("metrics"));
}

void SnapPairUavPutsEveryPredictionOnTheLegalGrid() {
  auto out = g->tmp.str("pred_snap");
  auto r = test::run_cli("predict --device " + test::device_flag() + " --snap pairuav --features " +
                         shell_quote(g->store) + " --model " + shell_quote(g->run) + " --out " + shell_quote(out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto cont = io::read_json_file(g->tmp.str("pred_train") + "/predict.json");
  auto info = io::read_json_file(out + "/predict.json");
  auto pred = eval::read_predictions_csv(out + "/predictions.csv");
  const auto& legal = pairuav_offsets();
  for (const auto& p : pred.rows) {
    const double d = -2.0 * p.range;
    ASSERT_EQ(d, std::round(d));
    EXPECT_TRUE(std::binary_search(legal.begin(), legal.end(), static_cast<int64_t>(d))) << d;
    EXPECT_EQ(p.heading, data::closed_form_heading(static_cast<int64_t>(d)));
  }
  if (cont.contains("metrics")) {  // snapping the learnt predictions can only help on this grid-valued data
    EXPECT_LE(info["metrics"]["score"].get<double>(), cont["metrics"]["score"].get<double>());
  }
  // A σ that is infinite (or NaN) would drop its term from the cost without a word: refused, nothing written.
  for (const char* bad : {"--snap-sigma-heading inf", "--snap-sigma-range nan", "--snap-sigma-range -1"}) {
    r = test::run_cli("predict --device " + test::device_flag() + " --snap pairuav " + bad + " --features " +
                      shell_quote(g->store) + " --model " + shell_quote(g->run) + " --out " +
                      shell_quote(out + "_bad"));
    EXPECT_EQ(r.exit_code, 2) << bad;
    EXPECT_NE(r.err.find("must be finite and >= 0"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out + "_bad"));
  }
}

void PredictRefusesAStoreWithGaps() {
  auto o = opts();
  o.labels = false;
  o.drop = {5};
  auto store = g->tmp.str("gap_store");
  test::write_synth_store(store, o);
  auto out = g->tmp.str("pred_gap");
  auto r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(store) + " --model " +
                         shell_quote(g->run) + " --out " + shell_quote(out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("pair 5 is missing"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("no result.txt"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  // a store that starts after pair 0
  o.drop = {0};
  auto store0 = g->tmp.str("gap0_store");
  test::write_synth_store(store0, o);
  r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(store0) + " --model " +
                    shell_quote(g->run) + " --out " + shell_quote(out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("pair 0 is missing"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
}

void PredictRefusesMismatchedDimsAndIncompleteRuns() {
  auto o = opts();
  o.scenes = 3;
  o.pairs_per_scene = 20;
  o.cam_dim = 8;
  auto store = g->tmp.str("dims_store");
  test::write_synth_store(store, o);
  auto out = g->tmp.str("pred_bad");
  auto r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(store) + " --model " +
                         shell_quote(g->run) + " --out " + shell_quote(out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("widths f_cam 8"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  // a store with a missing shard, and one with NaN features
  auto o3 = opts();
  o3.scenes = 3;
  o3.pairs_per_scene = 20;
  o3.labels = false;
  auto holed = g->tmp.str("holed_store");
  test::write_synth_store(holed, o3);
  fs::remove(holed + "/shards/s101_0.safetensors");
  r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(holed) + " --model " +
                    shell_quote(g->run) + " --out " + shell_quote(out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("shard s101_0 is missing"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  o3.nan_feature = true;
  auto nan = g->tmp.str("nan_store");
  test::write_synth_store(nan, o3);
  r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(nan) + " --model " +
                    shell_quote(g->run) + " --out " + shell_quote(out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("NaN"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  // other feature recipe, same dims
  auto o2 = opts();
  o2.scenes = 3;
  o2.pairs_per_scene = 20;
  o2.recipe = "another-recipe";
  auto store2 = g->tmp.str("recipe_store");
  test::write_synth_store(store2, o2);
  r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(store2) + " --model " +
                    shell_quote(g->run) + " --out " + shell_quote(out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("feature_recipe"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  // incomplete RUN folders
  auto broken = g->tmp.str("broken_run");
  for (const char* missing : {"fold_1/best.safetensors", "summary.json", "fold_2/config.json"}) {
    fs::remove_all(broken);
    fs::copy(g->run, broken, fs::copy_options::recursive);
    fs::remove(broken + "/" + missing);
    r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(g->store) + " --model " +
                      shell_quote(broken) + " --out " + shell_quote(out));
    EXPECT_NE(r.exit_code, 0) << missing;
    EXPECT_NE(r.err.find(missing == std::string("summary.json") ? "incomplete" : missing), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out)) << missing;
  }
  // replaced weights
  fs::remove_all(broken);
  fs::copy(g->run, broken, fs::copy_options::recursive);
  fs::copy_file(broken + "/fold_0/best.safetensors", broken + "/fold_1/best.safetensors",
                fs::copy_options::overwrite_existing);
  r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(g->store) + " --model " +
                    shell_quote(broken) + " --out " + shell_quote(out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("SHA-256"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  // a fold config naming weights outside its folder (its hash edited to match): refused by name, not opened
  for (const std::string name : {"../fold_0/best.safetensors", "/etc/hostname", ""}) {
    SCOPED_TRACE(name);
    fs::remove_all(broken);
    fs::copy(g->run, broken, fs::copy_options::recursive);
    auto cfg = io::read_json_file(broken + "/fold_1/config.json");
    cfg["weights"] = name;
    write_file_atomic(broken + "/fold_1/config.json", cfg.dump(2));
    r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(g->store) + " --model " +
                      shell_quote(broken) + " --out " + shell_quote(out));
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_NE(r.err.find("fold_1/config.json: weights \"" + name + "\" is not a file name in the fold's folder"),
              std::string::npos)
        << r.err;
    EXPECT_FALSE(fs::exists(out));
  }
  // staging folders beside OUT: a killed run's of this host is removed, another host's (a shared filesystem) and a
  // live run's are kept (a pid alone decided, whatever the host)
  const fs::path parent = fs::path(out).parent_path();
  const std::string stem = "." + fs::path(out).filename().string() + ".tmp.";
  const fs::path dead = parent / (stem + "4194303.staging." + temp_host_tag());
  const fs::path other = parent / (stem + "4194303.staging.node17");
  const fs::path live = parent / (stem + std::to_string(::getpid()) + ".staging." + temp_host_tag());
  const fs::path old_form = parent / (stem + "4194303");  // what earlier versions named it: still removed
  for (const auto& d : {dead, other, live, old_form}) fs::create_directories(d / "x");
  r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(g->store) + " --model " +
                    shell_quote(g->run) + " --out " + shell_quote(out));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_FALSE(fs::exists(dead));
  EXPECT_FALSE(fs::exists(old_form));
  EXPECT_TRUE(fs::exists(other)) << "another host's staging folder was removed";
  EXPECT_TRUE(fs::exists(live)) << "a live run's staging folder was removed";
  for (const auto& d : {other, live}) fs::remove_all(d);
  for (const auto& e : fs::directory_iterator(parent))
    EXPECT_EQ(e.path().filename().string().rfind(stem, 0), std::string::npos) << "left: " << e.path();
}

TEST(TrainPredict, EndToEndOnALearnableStore) {
  Trained t;
  g = &t;
  t.store = t.tmp.str("train_store");
  t.rows = test::write_synth_store(t.store, opts());
  t.run = t.tmp.str("run");
  setenv("AIRALIGN_PROGRESS", "bar", 1);  // the bar shows rate and ETA even on a short run
  t.result = test::run_cli(train_cmd(t.store, t.run,
                                     "--folds 3 --epochs 40 --batch 128 --hidden 64 --lr 3e-3 --seed 5 --set "
                                     "standardize=true"));
  unsetenv("AIRALIGN_PROGRESS");
  ASSERT_EQ(t.result.exit_code, 0) << t.result.err;
  {
    SCOPED_TRACE("LearnsASmoothFunctionToAHeldOutScoreBelow002");
    LearnsASmoothFunctionToAHeldOutScoreBelow002();
  }
  {
    SCOPED_TRACE("RunFolderHoldsFoldsLogPlotsAndTheSelectedEpochs");
    RunFolderHoldsFoldsLogPlotsAndTheSelectedEpochs();
  }
  {
    SCOPED_TRACE("RerunningAFinishedRunRetrainsNothing");
    RerunningAFinishedRunRetrainsNothing();
  }
  {
    SCOPED_TRACE("PredictOnATestStoreWritesResultTxtInOfficialOrder");
    PredictOnATestStoreWritesResultTxtInOfficialOrder();
  }
  {
    SCOPED_TRACE("PredictOnALabelledStoreScoresAndWritesNoResultTxt");
    PredictOnALabelledStoreScoresAndWritesNoResultTxt();
  }
  {
    SCOPED_TRACE("SnapPairUavPutsEveryPredictionOnTheLegalGrid");
    SnapPairUavPutsEveryPredictionOnTheLegalGrid();
  }
  {
    SCOPED_TRACE("PredictRefusesAStoreWithGaps");
    PredictRefusesAStoreWithGaps();
  }
  {
    SCOPED_TRACE("PredictRefusesMismatchedDimsAndIncompleteRuns");
    PredictRefusesMismatchedDimsAndIncompleteRuns();
  }
  g = nullptr;
}

// ---- resume -------------------------------------------------------------------------------------------------------

const char* kSmallArgs = "--folds 3 --epochs 4 --batch 32 --hidden 16 --lr 3e-3 --seed 3";

class Resume : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new test::TempDir();
    store_ = tmp_->str("store");
    test::write_synth_store(store_, small_opts());
    auto t0 = std::chrono::steady_clock::now();
    auto r = test::run_cli(train_cmd(store_, tmp_->str("ref"), kSmallArgs));
    ref_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    ASSERT_EQ(r.exit_code, 0) << r.err;
    ref_ = new RunFiles(read_run(tmp_->str("ref")));
  }
  static void TearDownTestSuite() {
    delete ref_;
    delete tmp_;
  }
  static test::TempDir* tmp_;
  static std::string store_;
  static RunFiles* ref_;
  static double ref_seconds_;  // the uninterrupted reference run's wall time
};
test::TempDir* Resume::tmp_ = nullptr;
std::string Resume::store_;
RunFiles* Resume::ref_ = nullptr;
double Resume::ref_seconds_ = 0;

TEST_F(Resume, SameSeedSameResult) {
  auto run = tmp_->str("again");
  auto r = test::run_cli(train_cmd(store_, run, kSmallArgs));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expect_same_run(*ref_, read_run(run), "second uninterrupted run");
  // and another seed gives other folds / models (the comparison above is not vacuous)
  auto other = tmp_->str("other_seed");
  r = test::run_cli(train_cmd(store_, other, "--folds 3 --epochs 4 --batch 32 --hidden 16 --lr 3e-3 --seed 4"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(read_run(other).summary, ref_->summary);
}

TEST_F(Resume, KilledAtEveryStageResumesToTheSameResult) {
  // fold:epoch:point, see align/crash_hook.h
  for (const char* at : {"0:1:batch", "0:2:eval", "0:3:checkpoint", "0:4:finalize", "1:1:batch", "1:4:checkpoint",
                         "2:2:eval", "2:4:finalize"}) {
    auto run = tmp_->str(std::string("crash_") + at);
    setenv("AIRALIGN_TRAIN_CRASH", at, 1);
    auto r = test::run_cli(train_cmd(store_, run, kSmallArgs));
    unsetenv("AIRALIGN_TRAIN_CRASH");
    ASSERT_NE(r.exit_code, 0) << at << " did not crash";
    EXPECT_NE(r.err.find("test crash hook is armed"), std::string::npos) << at << ": " << r.err;
    EXPECT_FALSE(fs::exists(run + "/summary.json")) << at;
    r = test::run_cli(train_cmd(store_, run, kSmallArgs));
    ASSERT_EQ(r.exit_code, 0) << at << ": " << r.err;
    EXPECT_NE(r.err.find("resuming"), std::string::npos) << at << ": " << r.err;
    expect_same_run(*ref_, read_run(run), at);
  }
}

// The CPU thread count is recorded when a run starts, and a resume under another count runs on the recorded one (the
// reductions' order, so the numbers, depend on it: a run resumed beside other work gave another score).
TEST_F(Resume, AResumeRunsOnTheThreadCountTheRunStartedWith) {
  auto run = tmp_->str("threads");
  setenv("AIRALIGN_TRAIN_CRASH", "1:2:eval", 1);
  auto r = test::run_cli(train_cmd(store_, run, kSmallArgs), "AIRALIGN_THREADS=1");
  unsetenv("AIRALIGN_TRAIN_CRASH");
  ASSERT_NE(r.exit_code, 0);
  EXPECT_EQ(io::read_json_file(run + "/run.json")["cpu_threads"], 1);
  r = test::run_cli(train_cmd(store_, run, kSmallArgs), "AIRALIGN_THREADS=2");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("was started on 1 CPU threads: resuming on 1 too, not 2"), std::string::npos) << r.err;
  expect_same_run(*ref_, read_run(run), "resumed on another thread count");
  EXPECT_EQ(io::read_json_file(run + "/run.json")["cpu_threads"], 1);  // the record stays the start's
}

// A store re-extracted with the same settings (same fingerprint) but other features is refused by a resume, which
// would otherwise go on training the checkpoints of the old features on the new ones; the same features again
// resume to the reference run, and a run.json without the record (an earlier airalign's) resumes as before.
TEST_F(Resume, AStoreWithOtherFeaturesUnderTheSameSettingsIsRefused) {
  const auto store = tmp_->str("store_reextracted"), run = tmp_->str("reextracted");
  test::write_synth_store(store, small_opts());
  setenv("AIRALIGN_TRAIN_CRASH", "1:2:eval", 1);
  auto r = test::run_cli(train_cmd(store, run, kSmallArgs));
  unsetenv("AIRALIGN_TRAIN_CRASH");
  ASSERT_NE(r.exit_code, 0);
  const auto recorded = io::read_json_file(run + "/run.json")["store"]["content_sha256"];
  ASSERT_TRUE(recorded.is_string());
  EXPECT_EQ(recorded.get<std::string>().size(), 64u);

  auto other = small_opts();
  other.feature_offset = 0.25;
  fs::remove_all(store);
  test::write_synth_store(store, other);
  r = test::run_cli(train_cmd(store, run, kSmallArgs));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("holds other features than this run was started on"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(recorded.get<std::string>().substr(0, 12)), std::string::npos) << r.err;

  // Without the record (a run.json written before it existed) the same store resumes, unchecked, as it did then.
  const auto saved = tmp_->str("run.json.saved");
  fs::copy_file(run + "/run.json", saved);
  auto j = io::read_json_file(run + "/run.json");
  j["store"].erase("content_sha256");
  write_file_atomic(run + "/run.json", j.dump(2) + "\n");
  const auto legacy = tmp_->str("reextracted_legacy");
  fs::copy(run, legacy, fs::copy_options::recursive);
  r = test::run_cli(train_cmd(store, legacy, kSmallArgs));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("records no checksum of its store's features"), std::string::npos) << r.err;

  fs::remove_all(store);
  test::write_synth_store(store, small_opts());
  fs::copy_file(saved, run + "/run.json", fs::copy_options::overwrite_existing);
  r = test::run_cli(train_cmd(store, run, kSmallArgs));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expect_same_run(*ref_, read_run(run), "resumed on the features it started on");
}

// A fold's config.json edited after training (t_max, the activation) no longer fits the weights beside it, which
// record what they were trained as: predict refuses it (it loaded and gave other numbers: 0.448 became 0.506).
TEST_F(Resume, AnEditedFoldConfigIsRefused) {
  for (const auto& [field, edit] : std::vector<std::pair<std::string, std::function<void(io::json&)>>>{
           {"t_max", [](io::json& c) { c["t_max"] = 100.0; }},
           {"heads", [](io::json& c) { c["heads"]["activation"] = "relu"; }}}) {
    SCOPED_TRACE(field);
    const auto run = tmp_->str("edited_" + field);
    fs::copy(tmp_->str("ref"), run, fs::copy_options::recursive);
    const auto cfg_path = run + "/fold_1/config.json";
    auto cfg = io::read_json_file(cfg_path);
    edit(cfg);
    write_file_atomic(cfg_path, cfg.dump(2));
    auto r = test::run_cli("predict --device " + test::device_flag() + " --features " + shell_quote(store_) +
                           " --model " + shell_quote(run) + " --out " + shell_quote(run + "_pred"));
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_NE(r.err.find("fold_1/config.json: field \"" + field + "\" is "), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("was trained with"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(run + "_pred"));
  }
}

TEST_F(Resume, KillNineAtRandomMomentsResumesToTheSameResult) {
  auto run = tmp_->str("kill9");
  const std::string cmd = std::string(AIRALIGN_CLI) + " " + train_cmd(store_, run, kSmallArgs) + " >/dev/null 2>&1";
  // 1. A kill in mid-training for certain: start a run, watch for its first epoch checkpoint, kill -9 at once.
  pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  bool caught = false;
  for (int i = 0; i < 60000 && !caught; ++i) {
    for (int k = 0; k < 3; ++k) caught |= fs::exists(run + "/fold_" + std::to_string(k) + "/last.safetensors");
    if (!caught) usleep(1000);
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(caught) << "the run wrote no checkpoint within 60 s";
  EXPECT_FALSE(fs::exists(run + "/summary.json")) << "killed after the end: the watch was too slow";
  // 2. Kills after 0.5 s, 0.6 s, 0.8 s, ... (x1.25 each time) until a run gets to finish: they land at whatever
  // the trainer is doing then (loading, mid-epoch, checkpointing, finalising).
  int kills = 1;
  for (double t = 0.5; t < 90.0 && !fs::exists(run + "/summary.json"); t *= 1.25) {
    int rc = std::system(("timeout -s KILL " + std::to_string(t) + " " + cmd).c_str());
    if (rc == 0) break;
    ++kills;
  }
  auto r = test::run_cli(train_cmd(store_, run, kSmallArgs));
  ASSERT_EQ(r.exit_code, 0) << r.err << " after " << kills << " kills";
  expect_same_run(*ref_, read_run(run), "kill -9");
}

// Every final-named file of a folder: relative path -> bytes.
std::map<std::string, std::string> final_files(const std::string& dir) {
  std::map<std::string, std::string> out;
  for (const auto& rel : test::list_outputs(dir).finals) out[rel] = read_file(fs::path(dir) / rel);
  return out;
}

// A log.csv row without its last field (seconds, which legitimately differs between runs).
std::string without_seconds(const std::string& row) {
  return row.substr(0, row.rfind(','));
}

// kill -9 at seeded random moments across folds and epochs: in start-up, in mid-checkpoint-write, right after a
// checkpoint, inside an epoch, while a fold is finalised (best.safetensors, held-out predictions, log.csv), while
// summary.json is written. Each kill is followed by a rerun (killed in turn). A reader thread polls RUN all along and
// checks what the design promises: every final-named file is complete; the files written once (run.json, config.json,
// folds.json, a fold's best.safetensors / heldout_predictions.csv / config.json, summary.json, the pooled held-out
// predictions) already hold the uninterrupted run's bytes when first seen; log.csv only ever holds rows of the
// uninterrupted run (seconds aside), each (fold, epoch) once; summary.json appears only after every fold's files,
// a fold's config.json only after its best.safetensors and predictions. The final rerun equals the reference run.
TEST_F(Resume, KilledAtRandomMomentsResumesToTheSameResultAndNoReaderSeesAPartialFile) {
  test::KillPlanRandom dice;

  const auto want = final_files(tmp_->str("ref"));
  std::set<std::string> want_rows;
  {
    std::stringstream ss(want.at("log.csv"));
    for (std::string l; std::getline(ss, l);) want_rows.insert(without_seconds(l));
  }
  std::set<std::string> written_once = {"run.json", "config.json", "folds.json", "summary.json",
                                        "heldout_predictions.csv"};
  for (int k = 0; k < 3; ++k)
    for (const char* f : {"best.safetensors", "heldout_predictions.csv", "config.json"})
      written_once.insert("fold_" + std::to_string(k) + "/" + f);
  auto file_rule = [&](const std::string& rel, const std::string& bytes) -> std::string {
    if (written_once.count(rel)) return bytes == want.at(rel) ? "" : "differs from the uninterrupted run's file";
    if (rel == "log.csv") {
      std::stringstream ss(bytes);
      std::set<std::string> keys;
      for (std::string l; std::getline(ss, l);) {
        if (!want_rows.count(without_seconds(l))) return "a row the uninterrupted run does not have: " + l;
        if (!keys.insert(l.substr(0, l.find(',', l.find(',') + 1))).second) return "a (fold, epoch) twice: " + l;
      }
      return "";
    }
    if (!want.count(rel)) return "a file the uninterrupted run does not write";
    return "";  // last.safetensors and the plots change as training goes on
  };
  auto order_rule = [](const fs::path& run) -> std::string {
    // checked in reverse order of writing: the files a later one relies on are never removed
    if (fs::exists(run / "summary.json"))
      for (int k = 0; k < 3; ++k)
        if (!fs::exists(run / ("fold_" + std::to_string(k)) / "config.json"))
          return "summary.json before fold_" + std::to_string(k) + "/config.json";
    for (int k = 0; k < 3; ++k) {
      const auto fold = run / ("fold_" + std::to_string(k));
      if (fs::exists(fold / "config.json"))
        for (const char* f : {"best.safetensors", "heldout_predictions.csv"})
          if (!fs::exists(fold / f)) return fmt::format("fold_{}/config.json before fold_{}/{}", k, k, f);
    }
    auto l = test::list_outputs(run);
    if (!l.finals.empty() && !fs::exists(run / "run.json")) return "outputs before run.json: " + l.finals[0];
    return "";
  };

  using K = test::KillAt;
  // start-up (libtorch, the store); at the n-th checkpoint write, right after it, inside the epoch after it (at most
  // 9 of the 12 epochs are done by then); then in the finalisation; in the summary write
  std::vector<K> plan = {K::after(dice.uniform(0.02, 0.3) * ref_seconds_)};
  std::vector<K> mid = {K::writing(".last.safetensors.tmp", dice.pick(1, 3)),
                        K::finished("last.safetensors", dice.pick(1, 3)),
                        K::finished("last.safetensors", dice.pick(2, 3), dice.uniform(0.05, 0.95))};
  std::shuffle(mid.begin(), mid.end(), dice.rng);
  plan.insert(plan.end(), mid.begin(), mid.end());
  const char* finalising[] = {".best.safetensors.tmp", ".heldout_predictions.csv.tmp", ".log.csv.tmp"};
  plan.push_back(K::writing(finalising[dice.pick(0, 2)], dice.pick(1, 2)));
  plan.push_back(K::writing(".summary.json.tmp"));

  auto run = tmp_->str("random_kills");
  const std::string cmd = std::string(AIRALIGN_CLI) + " " + train_cmd(store_, run, kSmallArgs) + " >>" +
                          shell_quote(tmp_->str("random_kills.log")) + " 2>&1";
  fs::create_directories(run);  // for the reader; an empty folder is a fine RUN
  test::OutputWatch watch(run, file_rule, order_rule);
  int kills = 0, mid_write = 0;
  const auto t0 = std::chrono::steady_clock::now();
  // a killed run takes at most one run's time: the budget only stops a pathologically slow machine
  const auto budget = std::chrono::duration<double>(std::max(60.0, 20 * ref_seconds_));
  std::cout << "the uninterrupted run took " << ref_seconds_ << " s\n";
  for (size_t i = 0; i < plan.size(); ++i) {
    auto res = test::run_and_kill(cmd, run, plan[i], 120);
    std::cout << "run " << i + 1 << ", kill " << plan[i].describe() << ": "
              << (res.killed ? "killed at " : "finished at ") << res.seconds << " s; " << res.moment << "\n";
    ASSERT_NE(res.exit_code, -1) << res.moment;
    if (!res.killed) {
      EXPECT_EQ(res.exit_code, 0) << read_file(tmp_->str("random_kills.log"));
      break;  // it finished before the moment came
    }
    ++kills;
    mid_write += res.mid_write;
    // summary.json is the last file a run writes: a kill aimed at its write can land just after the rename (the
    // watcher stops the process on the temp file's creation, the write may finish first), and then the run was done
    const bool after_summary = plan[i].kind == K::kWriting && plan[i].pattern == ".summary.json.tmp" && !res.mid_write;
    if (!after_summary) {
      EXPECT_FALSE(fs::exists(run + "/summary.json")) << "a killed run wrote summary.json";
    }
    auto problems = test::output_problems(run, file_rule, order_rule);
    EXPECT_TRUE(problems.empty()) << "after kill " << kills << " (" << res.moment << "):" << test::joined(problems);
    if (std::chrono::steady_clock::now() - t0 > budget) break;
  }
  auto r = test::run_cli(train_cmd(store_, run, kSmallArgs));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto seen = watch.stop();
  std::cout << kills << " kills (" << mid_write << " with a write in flight); the reader read " << watch.reads()
            << " file versions in " << watch.sweeps() << " sweeps\n";
  EXPECT_EQ(kills, static_cast<int>(plan.size())) << "a run finished before its kill moment came";
  EXPECT_TRUE(seen.empty()) << test::joined(seen);
  EXPECT_GT(watch.reads(), 0);
  expect_same_run(*ref_, read_run(run), "random kill -9");
  auto l = test::list_outputs(run);
  EXPECT_TRUE(l.temps.empty()) << "temp files left by the killed runs:" << test::joined(l.temps);
  std::set<std::string> got(l.finals.begin(), l.finals.end()), names;
  for (const auto& [rel, bytes] : want) names.insert(rel);
  EXPECT_EQ(got, names);
}

TEST_F(Resume, AblationSwitchesAndTheCosineScheduleReachTheRun) {
  auto run = tmp_->str("ablation");
  auto r = test::run_cli(train_cmd(store_, run,
                                   std::string(kSmallArgs) +
                                       " --set schedule=cosine --set lr_min=1e-4 --set rel_ang_loss=false --set "
                                       "heading_input=cam+pts --set translation_input=pts --set activation=relu"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto log = csv(run + "/log.csv");
  ASSERT_EQ(log.size(), 1u + 3 * 4);
  for (size_t i = 1; i < log.size(); ++i) {
    const double e = std::stod(log[i][1]) - 1;                                        // epochs are 1-based in the log
    const double want = 1e-4 + 0.5 * (3e-3 - 1e-4) * (1 + std::cos(M_PI * e / 4.0));  // cosine from lr to lr_min
    EXPECT_NEAR(std::stod(log[i][2]), want, 1e-8 * want) << i;  // log.csv keeps 9 significant digits
    EXPECT_EQ(std::stod(log[i][5]), 0.0) << "l_rel_ang is off";
    EXPECT_GT(std::stod(log[i][7]), 0.0) << "l_rel_dist is on";
  }
  auto cfg = io::read_json_file(run + "/fold_1/config.json");
  EXPECT_EQ(cfg["heads"]["heading_input"], "cam+pts");
  EXPECT_EQ(cfg["heads"]["translation_input"], "pts");
  EXPECT_EQ(cfg["heads"]["activation"], "relu");
  auto st = io::SafetensorsFile::open(run + "/fold_1/best.safetensors");
  EXPECT_EQ(st->entry("heading_head.0.weight").shape, (std::vector<int64_t>{16, 11}));     // f_cam 6 + f_pts 5
  EXPECT_EQ(st->entry("translation_head.0.weight").shape, (std::vector<int64_t>{16, 5}));  // f_pts only
  // and the ensemble runs the ablated heads
  auto t = features::load_store(store_);
  auto p = Ensemble::load(run).predict(t.f_cam[3], t.f_pts[3]);
  EXPECT_TRUE(std::isfinite(p.heading_deg) && std::isfinite(p.range_m));
}

TEST(TrainCli, HelpShowsTheConfigsDefaults) {
  auto r = test::run_cli("train --help");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const TrainConfig d;
  const std::vector<std::string> wanted = {fmt::format("--folds INT={}", d.folds),
                                           fmt::format("--epochs INT={}", d.epochs),
                                           fmt::format("--batch INT={}", d.batch),
                                           fmt::format("--hidden INT={}", d.heads.hidden),
                                           fmt::format("--seed UINT:0..2^64-1={}", d.seed),
                                           "--device TEXT=" + d.device,
                                           "--lr FLOAT=0.002",
                                           "--fold-batched"};
  for (const auto& want : wanted) EXPECT_NE(r.out.find(want), std::string::npos) << want << " in\n" << r.out;
}

// ---- bad input ----------------------------------------------------------------------------------------------------

TEST(TrainBadInput, RefusedWithAClearErrorAndNoRunFolder) {
  test::TempDir tmp;
  auto good = tmp.str("good");
  test::write_synth_store(good, small_opts());
  struct Case {
    std::string name, store, extra, expect;
  };
  // missing shard
  auto missing = tmp.str("missing");
  test::write_synth_store(missing, small_opts());
  for (const auto& e : fs::directory_iterator(missing + "/shards")) {
    fs::remove(e.path());
    break;
  }
  // NaN features
  auto nan = tmp.str("nan");
  auto no = small_opts();
  no.nan_feature = true;
  test::write_synth_store(nan, no);
  // no labels
  auto unl = tmp.str("unlabelled");
  auto uo = small_opts();
  uo.labels = false;
  test::write_synth_store(unl, uo);
  // a config with an unknown key
  auto cfg = tmp.str("c.json");
  write_file_atomic(cfg, R"({"epochs": 2, "lamda_ang": 0.3})");
  std::vector<Case> cases = {
      {"missing shard", missing, "--epochs 1", "missing"},
      {"NaN features", nan, "--epochs 1", "NaN"},
      {"no labels", unl, "--epochs 1", "no labels"},
      {"unknown key", good, "--config " + cfg, "unknown key \"lamda_ang\""},
      {"unknown --set key", good, "--set foo=1", "unknown key \"foo\""},
      {"bad value", good, "--set heading_input=pts", "heading_input"},
      {"too few scenes", good, "--folds 5 --epochs 1", "4 scene(s) cannot be split into 5"},
      {"no store", tmp.str("nowhere"), "--epochs 1", "not a feature store"},
  };
  for (const auto& c : cases) {
    auto run = tmp.str("run_" + std::to_string(&c - &cases[0]));
    auto r = test::run_cli(train_cmd(c.store, run, c.extra));
    EXPECT_NE(r.exit_code, 0) << c.name;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.name << ": " << r.err;
    EXPECT_FALSE(fs::exists(run)) << c.name << ": left a run folder";
  }
  // a non-empty folder that is not a run is not trained into
  auto busy = tmp.str("busy");
  fs::create_directories(busy);
  write_file_atomic(busy + "/notes.txt", "mine\n");
  auto r = test::run_cli(train_cmd(good, busy, "--epochs 1 --folds 2"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("not empty"), std::string::npos) << r.err;
  EXPECT_EQ(fs::directory_iterator(busy) != fs::directory_iterator(), true);
  EXPECT_FALSE(fs::exists(busy + "/run.json"));
  // A bad --set value is a usage error, exit 2, as an unknown key is (it was 1), and so is a named flag's value out of
  // range (it was 1 where --set said 2); a bad config file stays 1.
  for (const auto& [set, fragment] :
       std::vector<std::pair<std::string, std::string>>{{"--set foo=1", "unknown key"},
                                                        {"--set heading_input=pts", "heading_input"},
                                                        {"--set hidden=abc", "must be an integer"},
                                                        {"--set hidden=99999", "must be at most 16384"},
                                                        {"--hidden 99999", "must be at most 16384"},
                                                        {"--epochs 1000001", "must be at most"},
                                                        {"--folds 1001", "must be at most 1000"}}) {
    r = test::run_cli(train_cmd(good, tmp.str("run_set"), set));
    EXPECT_EQ(r.exit_code, 2) << set << ": " << r.err;
    EXPECT_NE(r.err.find(fragment), std::string::npos) << set << ": " << r.err;
    EXPECT_FALSE(fs::exists(tmp.str("run_set"))) << set;
  }
  write_file_atomic(cfg, R"({"hidden": 99999})");
  r = test::run_cli(train_cmd(good, tmp.str("run_set"), "--config " + cfg));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("c.json: field \"hidden\" must be at most 16384"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace airalign::align
