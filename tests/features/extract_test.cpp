// The extraction engine on a small synthetic PairUAV tree with the tiny fixture weights: official order, features
// equal to direct pi3 runs (also of the swapped pair, by equivariance), resume after kill -9 (once, and at seeded
// random moments with a reader checking that no final-named file is ever partial), sharded runs merging
// into the store of a single run, bad images (error or skip), refusal to mix settings, rank from the environment.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <stdexcept>
#include <thread>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/data/pairuav.h"
#include "airalign/data/synth.h"
#include "airalign/features/extract.h"
#include "airalign/features/store.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/pi3/model.h"
#include "airalign/pipeline/extract.h"
#include "crash_watch.h"
#include "pairuav_tree.h"
#include "test_util.h"

namespace airalign::features {
namespace {

namespace fs = std::filesystem;
using namespace pipeline;  // the extraction controller under test with its engine
using test::data_path;
using test::shell_quote;

// One synthetic tree for the whole suite (3 train scenes x 4 frames = 48 train pairs, 1 test scene = 16 pairs).
class ExtractTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new test::TempDir();
    data::generate_synth(test::small_synth_options(tmp_->path() / "data", 3, 1, 4, 64, 3));
  }
  static void TearDownTestSuite() {
    delete tmp_;
    tmp_ = nullptr;
    ref_.clear();
  }
  // The store of an uninterrupted run with --shard-pairs 2 (many small shards), made once for the suite, and how
  // long that run took.
  static const std::string& ref_store() {
    if (ref_.empty()) {
      auto t0 = std::chrono::steady_clock::now();
      auto r = test::run_cli(extract_args(tmp_->str("ref"), "--shard-pairs 2"));
      if (r.exit_code != 0) throw std::runtime_error("the reference extraction failed: " + r.err);
      ref_seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      ref_ = tmp_->str("ref");
    }
    return ref_;
  }
  static std::string root() { return tmp_->str("data"); }
  static std::string weights() { return data_path("pi3_tiny/weights.safetensors"); }
  static std::string config() { return data_path("pi3_tiny/config.json"); }
  static std::string extract_args(const std::string& out, const std::string& extra = "") {
    return "extract --data " + shell_quote(root()) + " --weights " + shell_quote(weights()) + " --config " +
           shell_quote(config()) + " --out " + shell_quote(out) + " --image-size 56 --batch 3 --dtype f32 --device " +
           test::device_flag() + " " + extra;
  }
  static test::TempDir* tmp_;
  static std::string ref_;
  static double ref_seconds_;
};
test::TempDir* ExtractTest::tmp_ = nullptr;
std::string ExtractTest::ref_;
double ExtractTest::ref_seconds_ = 0;

TEST_F(ExtractTest, StoreFollowsTheOfficialOrderAndHoldsEveryPair) {
  test::TempDir out;
  auto r = test::run_cli(extract_args(out.str("s"), "--store-dtype f32"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto index = data::load_pair_index(root(), data::Split::Train);
  auto t = load_store(out.str("s"));
  ASSERT_EQ(t.size(), static_cast<int64_t>(index.pairs.size()));
  EXPECT_EQ(t.size(), 3 * 16);
  for (int64_t i = 0; i < t.size(); ++i) {
    const auto& p = index.pairs[static_cast<size_t>(i)];
    EXPECT_EQ(t.rows[i].pair_index, p.index);
    EXPECT_EQ(t.rows[i].json_path, p.json_path);
    EXPECT_EQ(t.rows[i].image_a, p.image_a);
    EXPECT_DOUBLE_EQ(t.heading[i].item<double>(), p.heading);
    EXPECT_DOUBLE_EQ(t.range[i].item<double>(), p.range);
  }
  EXPECT_EQ(t.f_cam.size(1), 2 * 32);
  EXPECT_EQ(t.f_pts.size(1), 2 * 40);
  EXPECT_EQ(t.spec.resize_method, "area");
  EXPECT_EQ(t.spec.backbone_sha256, sha256_file(weights()));
  auto c = test::run_cli("features check " + shell_quote(out.str("s")));
  EXPECT_EQ(c.exit_code, 0) << c.out << c.err;
  EXPECT_NE(c.out.find("store is complete and consistent"), std::string::npos) << c.out;
}

TEST_F(ExtractTest, FeaturesEqualDirectPi3RunsOfBothOrders) {
  test::TempDir out;
  ASSERT_EQ(test::run_cli(extract_args(out.str("s"), "--store-dtype f32")).exit_code, 0);
  auto t = load_store(out.str("s"));
  auto model = pi3::load_pi3(weights(), config(), pi3::Precision::make(at::kFloat, test::device())).model;
  at::NoGradGuard ng;
  int checked = 0;
  for (int64_t i = 0; i < t.size(); i += 7) {
    const auto& row = t.rows[i];
    auto a = io::load_image(fs::path(root()) / row.image_a, {56, 56});
    auto b = io::load_image(fs::path(root()) / row.image_b, {56, 56});
    for (bool swapped : {false, true}) {
      // a direct pi3 run of (b, a) must give the swapped features of (a, b): pi3 is permutation-equivariant
      auto imgs = swapped ? at::stack({b, a}).unsqueeze(0) : at::stack({a, b}).unsqueeze(0);
      pi3::Taps taps;
      model->forward(imgs.to(test::device()), &taps);
      auto cam = taps.at("cam_more_mlps"), pts = taps.at("point_dec_patch_mean");
      int s = swapped ? 1 : 0, d = swapped ? 0 : 1;
      auto want_cam = at::cat({cam[s], cam[d]}), want_pts = at::cat({pts[s], pts[d]});
      EXPECT_LE(test::scaled_diff(t.f_cam[i], want_cam), 2e-5) << row.json_path << " swapped=" << swapped;
      EXPECT_LE(test::scaled_diff(t.f_pts[i], want_pts), 2e-5) << row.json_path << " swapped=" << swapped;
    }
    ++checked;
  }
  EXPECT_GE(checked, 5);
  // and through the CLI, as a user would check it: `airalign pi3 --images A B --dump`
  const auto& row = t.rows[5];
  auto dump = out.str("d.safetensors");
  auto r = test::run_cli("pi3 --weights " + shell_quote(weights()) + " --config " + shell_quote(config()) +
                         " --image-size 56 --dtype f32 --device " + test::device_flag() + " --images " +
                         shell_quote(root() + "/" + row.image_a) + " " + shell_quote(root() + "/" + row.image_b) +
                         " --dump " + shell_quote(dump));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto d = io::SafetensorsFile::open(dump);
  auto cam = io::tensor(*d, "cam_more_mlps");
  EXPECT_LE(test::scaled_diff(t.f_cam[5], at::cat({cam[0], cam[1]})), 2e-5);
}

TEST_F(ExtractTest, EncoderOncePerImageAndDecoderOncePerUnorderedPair) {
  pipeline::ExtractOptions o;
  test::TempDir out;
  o.data_root = root();
  o.weights = weights();
  o.config = config();
  o.out = out.str("s");
  o.image_size = 56;
  auto s = run_extract(o);
  EXPECT_EQ(s.encoder_images, 3 * 4);      // 4 frames per scene
  EXPECT_EQ(s.decoder_runs, 3 * (6 + 4));  // 6 unordered pairs + 4 self-pairs per scene
  EXPECT_EQ(s.pairs_written, 3 * 16);
  auto again = run_extract(o);  // nothing left to do
  EXPECT_EQ(again.shards_written, 0);
  EXPECT_EQ(again.shards_already, 3);
}

TEST_F(ExtractTest, KilledRunResumesToTheSameStore) {
  test::TempDir out;
  const auto& ref = ref_store();
  auto cut = out.str("cut");
  // kill -9 a run once it has written some but not all shards
  pid_t pid = fork();
  if (pid == 0) {
    std::string cmd = std::string(AIRALIGN_CLI) + " " + extract_args(cut, "--shard-pairs 2") + " >/dev/null 2>&1";
    execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  bool killed = false;
  auto t0 = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60)) {
    int n = 0;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(fs::path(cut) / "shards", ec))
      n += e.path().extension() == ".safetensors" && e.path().filename().string()[0] != '.';
    if (n >= 3) {
      kill(pid, SIGKILL);
      killed = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(killed) << "the run never wrote 3 shards";
  auto partial = check_store(cut);
  // (the run may have finished between the check and the kill on a fast machine; normally it is incomplete)
  std::cout << "killed with " << partial.shards_complete << "/" << partial.shards_planned << " shards complete\n";
  // a stale temp file as a kill in mid-write leaves it (for the last shard of the plan)
  auto last = read_manifest(cut).shards.back().name;
  fs::remove(shard_path(cut, last));
  // (named as this host's writer names it, with a pid above Linux's limit: a process that is gone)
  write_file_atomic(fs::path(cut) / "shards" / ("." + last + ".safetensors.tmp.4194303.2.3." + temp_host_tag()),
                    "half a shard");
  auto r = test::run_cli(extract_args(cut, "--shard-pairs 2"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(test::snapshot_files(cut), test::snapshot_files(ref));
}

// Final-named and temp-named files of a folder, apart.
std::pair<std::map<std::string, std::string>, std::vector<std::string>> finals_and_temps(const std::string& dir) {
  std::map<std::string, std::string> finals;
  std::vector<std::string> temps;
  for (auto& [rel, bytes] : test::snapshot_files(dir)) {
    if (test::is_temp_name(fs::path(rel).filename().string()))
      temps.push_back(rel);
    else
      finals[rel] = bytes;
  }
  return {finals, temps};
}

// The names of the files that differ between two folders' final files (bytes can be binary: names only).
std::vector<std::string> differing_files(const std::map<std::string, std::string>& got,
                                         const std::map<std::string, std::string>& want) {
  std::vector<std::string> out;
  for (const auto& [rel, bytes] : want) {
    auto it = got.find(rel);
    if (it == got.end())
      out.push_back(rel + " is missing");
    else if (it->second != bytes)
      out.push_back(rel + " differs");
  }
  for (const auto& [rel, bytes] : got)
    if (!want.count(rel)) out.push_back(rel + " is extra");
  return out;
}

// The crash tests' reader is not vacuous: it flags truncated files of every kind, and a file written in place
// (not temp + rename) while it watches.
TEST_F(ExtractTest, TheCrashReaderFlagsPartialFiles) {
  const auto ref = test::snapshot_files(ref_store());
  int shards = 0;
  for (const auto& [rel, bytes] : ref) {
    EXPECT_EQ(test::file_problem(rel, bytes), "") << rel;
    shards += rel.rfind("shards/", 0) == 0;
    for (size_t cut : {size_t{0}, size_t{7}, bytes.size() / 2, bytes.size() - 1})
      EXPECT_NE(test::file_problem(rel, bytes.substr(0, cut)), "") << rel << " cut at " << cut;
  }
  EXPECT_GT(shards, 20);
  EXPECT_NE(test::file_problem("log.csv", "a,b\n1,2\n3"), "");
  EXPECT_NE(test::file_problem("log.csv", "a,b\n1,2\n3\n"), "");
  EXPECT_EQ(test::file_problem("log.csv", "a,b\n1,2\n3,4\n"), "");
  EXPECT_NE(test::file_problem("curves.svg", "<?xml version=\"1.0\"?>\n<svg>"), "");
  EXPECT_NE(test::file_problem("notes.txt", "hello\n"), "");

  test::TempDir dir;
  const auto& shard = ref.rbegin()->second;  // shards/... sort after manifest.json and pairs.tsv
  test::OutputWatch watch(dir.path());
  {
    std::ofstream out(dir.path() / "in_place.safetensors", std::ios::binary);
    out.write(shard.data(), static_cast<std::streamsize>(shard.size() / 2));
    out.flush();
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    out.write(shard.data() + shard.size() / 2, static_cast<std::streamsize>(shard.size() - shard.size() / 2));
  }
  write_file_atomic(dir.path() / "atomic.safetensors", shard);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  auto seen = watch.stop();
  ASSERT_FALSE(seen.empty());  // the half-written file (perhaps also its empty start), never the atomic one
  for (const auto& p : seen) EXPECT_NE(p.find("in_place.safetensors"), std::string::npos) << p;
  EXPECT_GE(watch.reads(), 3);  // the half file, the whole one, the atomic one
  EXPECT_TRUE(test::output_problems(dir.path()).empty());
}

// kill -9 at seeded random moments, each followed by a rerun that may be killed in turn: in start-up, while
// pairs.tsv / manifest.json are written, in mid-shard-write, right after a shard, inside the pi3 work between
// two shards. A reader thread polls the
// store all along: every final-named file it ever sees must be complete and already hold the uninterrupted run's
// bytes (the design: a shard is complete or absent, reruns compute bit-identical features). The last rerun must
// complete the store to the reference's bytes, with no temp file left and `features check` passing.
TEST_F(ExtractTest, KilledAtRandomMomentsResumesToTheSameStoreAndNoReaderSeesAPartialFile) {
  test::KillPlanRandom dice;

  const auto want = test::snapshot_files(ref_store());
  const double ref_seconds = ref_seconds_;
  test::TempDir out;
  const auto cut = out.str("cut");
  const std::string cmd = std::string(AIRALIGN_CLI) + " " + extract_args(cut, "--shard-pairs 2") + " >>" +
                          shell_quote(out.str("log")) + " 2>&1";
  auto same_as_ref = [&](const std::string& rel, const std::string& bytes) -> std::string {
    auto it = want.find(rel);
    if (it == want.end()) return "a file the uninterrupted run does not write";
    return it->second == bytes ? "" : "differs from the uninterrupted run's file";
  };
  auto manifest_has_pairs = [](const fs::path& root) -> std::string {
    if (fs::exists(root / "manifest.json") && !fs::exists(root / "pairs.tsv"))  // pairs.tsv is written first
      return "manifest.json without pairs.tsv";
    return "";
  };

  using K = test::KillAt;
  // start-up (libtorch, the model, hashing the weights) is a good part of a run of this tiny store
  std::vector<K> plan = {K::after(dice.uniform(0.02, 0.3) * ref_seconds),
                         K::writing(dice.pick(0, 1) ? ".manifest.json.tmp" : ".pairs.tsv.tmp")};
  std::shuffle(plan.begin(), plan.end(), dice.rng);
  // at shard writes, right after one, inside the pi3 work between two (at most 18 of the 30 shards are done by then)
  std::vector<K> later = {K::writing(".safetensors.tmp", dice.pick(1, 6)), K::finished("shards/", dice.pick(1, 6)),
                          K::finished("shards/", dice.pick(2, 6), dice.uniform(0.05, 0.95))};
  std::shuffle(later.begin(), later.end(), dice.rng);
  plan.insert(plan.end(), later.begin(), later.end());

  fs::create_directories(cut);  // for the reader and the killer's inotify; extract takes an empty folder
  test::OutputWatch watch(cut, same_as_ref, manifest_has_pairs);
  int kills = 0, mid_write = 0;
  const auto t0 = std::chrono::steady_clock::now();
  // a killed run takes at most one run's time: the budget only stops a pathologically slow machine
  const auto budget = std::chrono::duration<double>(std::max(60.0, 20 * ref_seconds));
  std::cout << "the uninterrupted run took " << ref_seconds << " s\n";
  for (size_t i = 0; i < plan.size(); ++i) {
    auto at = plan[i];
    // pairs.tsv and manifest.json are written once, by the first run that gets that far
    const bool manifest_write =
        at.kind == K::kWriting && (at.pattern == ".manifest.json.tmp" || at.pattern == ".pairs.tsv.tmp");
    // (a resumed run skips the start-up's hashing and the finished shards, so a kill moment in seconds could come
    // after it ends: the next shard it writes marks a moment that is always in the work)
    if (manifest_write && fs::exists(fs::path(cut) / "manifest.json")) at = K::writing(".safetensors.tmp", 1);
    auto res = test::run_and_kill(cmd, cut, at, 120);
    std::cout << "run " << i + 1 << ", kill " << at.describe() << ": " << (res.killed ? "killed at " : "finished at ")
              << res.seconds << " s; " << res.moment << "\n";
    ASSERT_NE(res.exit_code, -1) << res.moment;
    if (!res.killed) {
      EXPECT_EQ(res.exit_code, 0) << read_file(out.str("log"));
      break;  // it finished before the moment came: the store is complete
    }
    ++kills;
    mid_write += res.mid_write;
    auto problems = test::output_problems(cut, same_as_ref, manifest_has_pairs);
    EXPECT_TRUE(problems.empty()) << "after kill " << kills << " (" << res.moment << "):" << test::joined(problems);
    if (std::chrono::steady_clock::now() - t0 > budget) break;
  }
  auto r = test::run_cli(extract_args(cut, "--shard-pairs 2"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto seen = watch.stop();
  std::cout << kills << " kills (" << mid_write << " with a write in flight); the reader read " << watch.reads()
            << " file versions in " << watch.sweeps() << " sweeps\n";
  EXPECT_EQ(kills, static_cast<int>(plan.size())) << "a run finished before its kill moment came";
  EXPECT_TRUE(seen.empty()) << test::joined(seen);
  EXPECT_GT(watch.reads(), 0);
  auto [finals, temps] = finals_and_temps(cut);
  auto diff = differing_files(finals, want);
  EXPECT_TRUE(diff.empty()) << "the resumed store differs from the uninterrupted run's:" << test::joined(diff);
  EXPECT_TRUE(temps.empty()) << "temp files left by the killed runs:" << test::joined(temps);
  auto c = test::run_cli("features check " + shell_quote(cut));
  EXPECT_EQ(c.exit_code, 0) << c.out << c.err;
  EXPECT_NE(c.out.find("store is complete and consistent"), std::string::npos) << c.out;
}

TEST_F(ExtractTest, ShardedWorkersMergeIntoTheSingleRunStore) {
  test::TempDir out;
  auto one = out.str("one"), many = out.str("many");
  ASSERT_EQ(test::run_cli(extract_args(one)).exit_code, 0);
  auto r0 = test::run_cli(extract_args(many, "--shard 1/2"));
  ASSERT_EQ(r0.exit_code, 0) << r0.err;
  auto partial = check_store(many);
  EXPECT_EQ(partial.shards_complete, 1);  // scenes 1 of 3 (round robin: worker 1 gets the second scene)
  // the other worker through the environment, as under srun
  setenv("SLURM_PROCID", "0", 1);  // inherited by the CLI run_cli starts
  setenv("SLURM_NTASKS", "2", 1);
  auto r1 = test::run_cli(extract_args(many));
  unsetenv("SLURM_PROCID");
  unsetenv("SLURM_NTASKS");
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  EXPECT_EQ(test::snapshot_files(many), test::snapshot_files(one));
}

// A scene named like another scene's split shard ("S-000" beside a scene S of several shards) gets a name of its
// own: both were called S-000, so every run failed ("was not written consistently") and the manifest listed the name
// twice. Found by reading the code after a static analysis.
TEST_F(ExtractTest, ASceneNamedLikeAnotherScenesShardGetsItsOwnShard) {
  test::TempDir out;
  const fs::path data = out.path() / "data";
  fs::copy(root(), data, fs::copy_options::recursive);
  fs::remove(data / ".airalign-index-train.bin");
  auto index = data::load_pair_index(data.string(), data::Split::Train);
  ASSERT_GE(index.scenes.size(), 2u);
  const std::string big = index.scenes[0], renamed = index.scenes[1], clash = big + "-000";
  // The second scene becomes "<first>-000" (its images and its labels' image names too), with 2 of its pairs.
  fs::rename(data / "train" / renamed, data / "train" / clash);
  fs::rename(data / "train_tour" / renamed, data / "train_tour" / clash);
  int kept = 0;
  std::vector<fs::path> labels;
  for (const auto& e : fs::directory_iterator(data / "train" / clash)) labels.push_back(e.path());
  std::sort(labels.begin(), labels.end());
  for (const auto& label : labels) {
    if (kept == 2) {
      fs::remove(label);
      continue;
    }
    auto j = io::read_json_file(label.string());
    for (const char* k : {"image_a", "image_b"}) {
      std::string v = j[k];
      ASSERT_EQ(v.rfind(renamed + "/", 0), 0u) << v;
      j[k] = clash + v.substr(renamed.size());
    }
    write_file_atomic(label.string(), j.dump());
    ++kept;
  }
  const std::string store = out.str("store");
  auto args = extract_args(store, "--shard-pairs 8");
  args.replace(args.find(shell_quote(root())), shell_quote(root()).size(), shell_quote(data.string()));
  auto r = test::run_cli(args);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto m = io::read_json_file((fs::path(store) / "manifest.json").string());
  std::set<std::string> names;
  for (const auto& sh : m["shards"]) EXPECT_TRUE(names.insert(sh["name"].get<std::string>()).second) << sh.dump();
  EXPECT_TRUE(names.count(big + "-000") && names.count(big + "-001")) << m["shards"].dump();
  EXPECT_FALSE(names.count(clash + "-000"));  // the 2-pair scene is one shard, under a name of its own
  auto c = test::run_cli("features check " + shell_quote(store));
  EXPECT_EQ(c.exit_code, 0) << c.out << c.err;
  auto t = load_store(store);
  EXPECT_EQ(t.size(), static_cast<int64_t>(16 + 2 + 16));
}

// The loader and writer threads change when work happens, not what is written: the store is the same bytes with
// the overlap off and with several loader threads; the summary accounts for the time either way.
TEST_F(ExtractTest, OverlapAndLoaderThreadsLeaveTheStoreByteIdentical) {
  test::TempDir out;
  const auto want = test::snapshot_files(ref_store());  // overlapped, one loader thread (the CPU default)
  auto serial = test::run_cli(extract_args(out.str("serial"), "--shard-pairs 2 --no-overlap"));
  ASSERT_EQ(serial.exit_code, 0) << serial.err;
  EXPECT_NE(serial.err.find("in line with it (--no-overlap)"), std::string::npos) << serial.err;
  EXPECT_EQ(differing_files(test::snapshot_files(out.str("serial")), want), std::vector<std::string>{});
  auto three = test::run_cli(extract_args(out.str("three"), "--shard-pairs 2 --loader-threads 3"));
  ASSERT_EQ(three.exit_code, 0) << three.err;
  EXPECT_NE(three.err.find("beside it (loader and writer threads)"), std::string::npos) << three.err;
  EXPECT_EQ(differing_files(test::snapshot_files(out.str("three")), want), std::vector<std::string>{});

  pipeline::ExtractOptions o;
  o.data_root = root();
  o.weights = weights();
  o.config = config();
  o.image_size = 56;
  o.dtype = ComputeDtype::F32;
  o.device = Device::parse(test::device_flag());
  for (bool overlap : {false, true}) {
    o.overlap = overlap;
    o.out = out.str(overlap ? "api_overlap" : "api_serial");
    auto s = run_extract(o);
    SCOPED_TRACE(overlap ? "overlap" : "serial");
    EXPECT_GT(s.compute_seconds, 0);
    EXPECT_GT(s.decode_seconds, 0);
    EXPECT_GT(s.write_seconds, 0);
    EXPECT_LE(s.compute_seconds + s.image_wait_seconds + s.store_wait_seconds, s.seconds);
    if (!overlap) {  // in line: the backbone waits for every decode and every write
      EXPECT_GE(s.image_wait_seconds, s.decode_seconds);
      EXPECT_GE(s.store_wait_seconds, s.write_seconds);
    }
  }
  EXPECT_EQ(test::snapshot_files(out.str("api_overlap")), test::snapshot_files(out.str("api_serial")));
}

TEST_F(ExtractTest, BatchAutoPicksABatchSizeAndSaysWhich) {
  test::TempDir out;
  std::string args = extract_args(out.str("auto"));
  const auto at = args.find("--batch 3");
  ASSERT_NE(at, std::string::npos);
  auto r = test::run_cli(std::string(args).replace(at, 9, "--batch auto"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("--batch auto on "), std::string::npos) << r.err;
  if (!test::device().is_cuda()) {
    // On the CPU auto means 4 pairs: the same store as an explicit --batch 4, byte for byte.
    EXPECT_NE(r.err.find("in batches of 4"), std::string::npos) << r.err;
    std::string four = extract_args(out.str("four"));
    ASSERT_EQ(test::run_cli(four.replace(four.find("--batch 3"), 9, "--batch 4")).exit_code, 0);
    EXPECT_EQ(test::snapshot_files(out.str("auto")), test::snapshot_files(out.str("four")));
  } else {
    auto a = load_store(out.str("auto")), ref = load_store(ref_store());
    EXPECT_LE(test::scaled_diff(a.f_cam, ref.f_cam), 1e-5);
    EXPECT_LE(test::scaled_diff(a.f_pts, ref.f_pts), 1e-5);
  }
  for (const char* bad : {"0", "x", "-2", "4x"}) {
    auto b = test::run_cli(std::string(args).replace(at, 9, std::string("--batch ") + bad));
    EXPECT_EQ(b.exit_code, 2) << bad;
    EXPECT_NE(b.err.find("--batch"), std::string::npos) << b.err;
    EXPECT_NE(b.err.find("auto"), std::string::npos) << b.err;
  }
}

TEST(ExtractBatch, TheLargestBatchThatFitsWithAReserve) {
  const int64_t GB = 1000000000;
  EXPECT_EQ(batch_that_fits(10 * GB, GB, GB / 2, 64), 15);      // (8.5 - 1) / 0.5
  EXPECT_EQ(batch_that_fits(80 * GB, 2 * GB, GB / 4, 64), 64);  // capped
  EXPECT_EQ(batch_that_fits(GB, 2 * GB, GB, 64), 1);            // never below one pair
  EXPECT_EQ(batch_that_fits(10 * GB, 0, 0, 16), 16);
}

TEST_F(ExtractTest, OtherSettingsAreRefused) {
  test::TempDir out;
  ASSERT_EQ(test::run_cli(extract_args(out.str("s"))).exit_code, 0);
  auto r =
      test::run_cli("extract --data " + shell_quote(root()) + " --weights " + shell_quote(weights()) + " --config " +
                    shell_quote(config()) + " --out " + shell_quote(out.str("s")) + " --image-size 70");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("other settings"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("image_size"), std::string::npos) << r.err;
  // A selection that differs names its field and both values (it said "selection differ").
  std::vector<std::string> scenes;
  for (const auto& e : fs::directory_iterator(fs::path(root()) / "train"))
    if (e.is_directory()) scenes.push_back(e.path().filename().string());
  std::sort(scenes.begin(), scenes.end());
  ASSERT_GE(scenes.size(), 2u);
  ASSERT_EQ(test::run_cli(extract_args(out.str("sel"), "--scenes " + scenes[0] + " " + scenes[1])).exit_code, 0);
  r = test::run_cli(extract_args(out.str("sel"), "--scenes " + scenes[1] + " " + scenes[0]));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("selection.scenes (store [\"" + scenes[0] + "\",\"" + scenes[1] + "\"], now [\"" + scenes[1] +
                       "\",\"" + scenes[0] + "\"])"),
            std::string::npos)
      << r.err;
}

// A backbone that gives NaN (here one NaN in the encoder's final norm weight: a damaged checkpoint, or a dtype it
// overflows in) is found at the first shard, before anything is written: every reader would refuse such a store,
// after hours of extraction.
TEST_F(ExtractTest, NonFiniteFeaturesStopTheRunAtTheFirstShard) {
  test::TempDir work;
  auto f = io::SafetensorsFile::open(weights());
  io::NamedTensors ts;
  for (const auto& e : f->tensors()) ts.emplace_back(e.name, io::tensor(*f, e.name).clone());
  bool poisoned = false;
  for (auto& [name, t] : ts)
    if (name == "encoder.norm.weight") {
      t.view(-1)[0] = std::nan("");
      poisoned = true;
    }
  ASSERT_TRUE(poisoned);
  const auto bad = work.str("nan.safetensors");
  io::write_safetensors(bad, ts, f->metadata());
  auto r = test::run_cli("extract --data " + shell_quote(root()) + " --weights " + shell_quote(bad) + " --config " +
                         shell_quote(config()) + " --image-size 56 --dtype f32 --out " + shell_quote(work.str("s")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("the backbone gave NaN or infinite"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(work.path() / "s" / "shards") && !fs::is_empty(work.path() / "s" / "shards"))
      << "a shard was written";
  // pi3's own pose path says so too (libtorch's SVD failed "to converge", naming nothing).
  std::string image;
  for (const auto& e : fs::recursive_directory_iterator(root()))
    if (e.path().extension() != ".json" && e.is_regular_file() && e.path().filename().string()[0] != '.') {
      image = e.path().string();
      break;
    }
  ASSERT_FALSE(image.empty());
  r = test::run_cli("pi3 --weights " + shell_quote(bad) + " --config " + shell_quote(config()) + " --images " +
                    shell_quote(image) + " --image-size 56 --dtype f32 --dump " +
                    shell_quote(work.str("d.safetensors")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("pi3 camera head: the rotation it predicts is NaN or infinite"), std::string::npos) << r.err;
}

// --out naming someone's folder (files, no manifest.json): refused, nothing in it touched. A first run killed before
// its manifest (its pairs.tsv and an empty shards/) is taken up again.
// The input size is a multiple of the checkpoint's own patch size, not of π³'s 14: a model with patch 8 extracts at
// 40 (which 14 does not divide) and refuses 42 (which it does), naming the weights.
TEST_F(ExtractTest, TheImageSizeFollowsTheCheckpointsPatchSize) {
  test::TempDir work;
  auto cfg = io::read_json_file(config());
  cfg["patch_size"] = 8;
  cfg["point_head"]["patch_size"] = 8;
  cfg["conf_head"]["patch_size"] = 8;
  cfg["encoder"]["img_size"] = 8 * cfg["encoder"]["pos_embed_grid"].get<int64_t>();
  test::write_file(work.path() / "c8.json", cfg.dump());
  auto r = test::run_cli("make-weights --config " + shell_quote(work.str("c8.json")) + " --out " +
                         shell_quote(work.str("w8.safetensors")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto args = [&](int size, const std::string& out) {
    return "extract --data " + shell_quote(root()) + " --weights " + shell_quote(work.str("w8.safetensors")) +
           " --config " + shell_quote(work.str("c8.json")) + " --out " + shell_quote(work.str(out)) + " --image-size " +
           std::to_string(size) + " --dtype f32 --device " + test::device_flag();
  };
  r = test::run_cli(args(40, "s40"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(io::read_json_file(work.str("s40/manifest.json"))["image_size"], io::json::array({40, 40}));
  r = test::run_cli(args(42, "s42"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--image-size 42 is not a multiple of the patch size 8 of " + work.str("w8.safetensors")),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(work.path() / "s42"));
}

// Two workers started at the same moment into one new folder with other settings: one makes the store, the other is
// refused with "other settings", never both (the last manifest rename won, about 1 start in 4, and the first one's
// shards were then written for another store).
TEST_F(ExtractTest, WorkersStartedAtOnceWithOtherSettingsNeverBothWrite) {
  test::TempDir work;
  for (int round = 0; round < 2; ++round) {  // each worker pauses where the two used to race
    const auto out = work.str("s" + std::to_string(round));
    const auto one = [&](const std::string& size, const std::string& log) {
      std::string args = extract_args(out, "--shard 0/2");
      args.replace(args.find("--image-size 56"), 15, "--image-size " + size);
      return "AIRALIGN_TEST_STORE_CREATE_PAUSE_MS=800 " + std::string(AIRALIGN_CLI) + " " + args + " >/dev/null 2>" +
             shell_quote(work.str(log)) + "; echo $? > " + shell_quote(work.str(log + ".rc"));
    };
    const std::string cmd = "(" + one("56", "a") + ") & (" + one("42", "b") + ") & wait";
    ASSERT_EQ(std::system(cmd.c_str()), 0);
    const int a = std::stoi(test::slurp(work.path() / "a.rc")), b = std::stoi(test::slurp(work.path() / "b.rc"));
    EXPECT_EQ((a == 0) + (b == 0), 1) << "round " << round << ": exits " << a << " and " << b;
    const std::string loser = test::slurp(work.path() / (a == 0 ? "b" : "a"));
    EXPECT_NE(loser.find("this store was made with other settings (image_size"), std::string::npos) << loser;
    const auto c = test::run_cli("features check " + shell_quote(out));
    EXPECT_EQ(c.err.find("written for another store"), std::string::npos) << c.out << c.err;
  }
}

// Shard temp files: a killed writer's (this host, its process gone) is removed by the next run even beside a shard
// that is complete (it was left, and `features check` failed however often the job was rerun); a live writer's
// (another worker of the same shard: removing it made that worker fail to move it into place) and another host's
// are kept.
TEST_F(ExtractTest, OnlyAKilledWritersShardTempsAreRemoved) {
  test::TempDir work;
  const auto out = work.str("s");
  auto r = test::run_cli(extract_args(out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto shards = fs::path(out) / "shards";
  std::string first;
  for (const auto& e : fs::directory_iterator(shards))
    first = std::min(first.empty() ? e.path().filename().string() : first, e.path().filename().string());
  const std::string host = temp_host_tag();
  const auto dead = shards / ("." + first + ".tmp.4194303.0.77." + host);  // above Linux's pid limit: no process
  const auto live = shards / ("." + first + ".tmp." + std::to_string(::getpid()) + ".0.78." + host);
  const auto other = shards / ("." + first + ".tmp.4194303.0.79.node17");
  for (const auto& p : {dead, live, other}) test::write_file(p, "partial");
  r = test::run_cli(extract_args(out));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_FALSE(fs::exists(dead)) << r.err;
  EXPECT_TRUE(fs::exists(live)) << "a live writer's temp was removed";
  EXPECT_TRUE(fs::exists(other)) << "another host's temp was removed";
  fs::remove(live);
  fs::remove(other);
  const auto c = test::run_cli("features check " + shell_quote(out));
  EXPECT_EQ(c.exit_code, 0) << c.out << c.err;
}

TEST_F(ExtractTest, AFolderThatIsNoStoreIsLeftUntouched) {
  test::TempDir work;
  const auto mine = work.path() / "mine";
  fs::create_directories(mine);
  test::write_file(mine / "pairs.tsv", "my own table\n");
  test::write_file(mine / "notes.txt", "keep me");
  auto r = test::run_cli(extract_args(mine.string()));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("not a feature store (no manifest.json) and not empty"), std::string::npos) << r.err;
  EXPECT_EQ(test::slurp(mine / "pairs.tsv"), "my own table\n");
  EXPECT_EQ(test::slurp(mine / "notes.txt"), "keep me");
  EXPECT_FALSE(fs::exists(mine / "shards"));
  // What a run killed between its pairs.tsv and its manifest leaves: resumed to the reference store.
  const auto killed = work.path() / "killed";
  fs::create_directories(killed / "shards");
  fs::copy_file(fs::path(ref_store()) / "pairs.tsv", killed / "pairs.tsv");
  r = test::run_cli(extract_args(killed.string(), "--shard-pairs 2"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(test::slurp(killed / "manifest.json"), test::slurp(fs::path(ref_store()) / "manifest.json"));
}

TEST_F(ExtractTest, BadImageFailsOrIsSkippedAndRecorded) {
  test::TempDir work;
  fs::copy(root(), work.str("data"), fs::copy_options::recursive);
  auto bad = work.str("data/train_tour/0840/image-02.jpeg");
  write_file_atomic(bad, "not a jpeg");
  auto args = "extract --data " + shell_quote(work.str("data")) + " --weights " + shell_quote(weights()) +
              " --config " + shell_quote(config()) + " --image-size 56 --out ";
  auto r = test::run_cli(args + shell_quote(work.str("s1")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find(bad), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("cannot decode"), std::string::npos) << r.err;
  // The message says what to do next, and doing it works (below): the image replaced, the same command finishes the
  // store and keeps the shards the failed run wrote (scene 0839 comes first).
  EXPECT_NE(r.err.find("replace or remove the image and rerun the same command"), std::string::npos) << r.err;
  std::map<std::string, fs::file_time_type> written;
  for (const auto& e : fs::directory_iterator(work.path() / "s1" / "shards"))
    written[e.path().filename().string()] = fs::last_write_time(e.path());
  EXPECT_FALSE(written.empty()) << "the failed run wrote no shard before the bad image";
  r = test::run_cli(args + shell_quote(work.str("s2")) + " --on-bad-image skip");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto t = load_store(work.str("s2"));
  EXPECT_EQ(t.size(), 48 - 7);  // the 7 ordered pairs of scene 0840 that hold frame 2
  EXPECT_EQ(t.skipped.size(), 7u);
  for (const auto& s : t.skipped) EXPECT_NE(s.reason.find("cannot decode"), std::string::npos);
  auto c = test::run_cli("features check " + shell_quote(work.str("s2")));
  EXPECT_EQ(c.exit_code, 0);
  EXPECT_NE(c.out.find("7 skipped"), std::string::npos) << c.out;
  // The failed store, its image replaced, finished by the same command.
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  fs::copy_file(fs::path(root()) / "train_tour/0840/image-02.jpeg", bad, fs::copy_options::overwrite_existing);
  r = test::run_cli(args + shell_quote(work.str("s1")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const auto& [name, time] : written)
    EXPECT_EQ(fs::last_write_time(work.path() / "s1" / "shards" / name), time) << name << " was rewritten";
  EXPECT_EQ(load_store(work.str("s1")).size(), 48);
}

TEST(ExtractRank, FromFlagOrEnvironment) {
  EXPECT_EQ(resolve_rank(parse_shard("3/8")), std::make_pair(3, 8));
  EXPECT_THROW(parse_shard("8/8"), UsageError);
  EXPECT_THROW(parse_shard("x/2"), UsageError);
  EXPECT_THROW(parse_shard("3"), UsageError);
  EXPECT_THROW(resolve_rank(std::make_pair(8, 8)), UsageError);  // the public API's typed share is checked too
  setenv("OMPI_COMM_WORLD_RANK", "2", 1);
  setenv("OMPI_COMM_WORLD_SIZE", "4", 1);
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(2, 4));
  EXPECT_EQ(resolve_rank(parse_shard("0/1")), std::make_pair(0, 1));  // the flag wins
  unsetenv("OMPI_COMM_WORLD_RANK");
  unsetenv("OMPI_COMM_WORLD_SIZE");
  setenv("SLURM_ARRAY_TASK_ID", "5", 1);
  setenv("SLURM_ARRAY_TASK_MIN", "4", 1);
  setenv("SLURM_ARRAY_TASK_COUNT", "3", 1);
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(1, 3));
  // A stepped array (--array=0-6:2: tasks 0, 2, 4, 6): task 6 is the fourth of four workers (was rank 6 of 4).
  setenv("SLURM_ARRAY_TASK_ID", "6", 1);
  setenv("SLURM_ARRAY_TASK_MIN", "0", 1);
  setenv("SLURM_ARRAY_TASK_STEP", "2", 1);
  setenv("SLURM_ARRAY_TASK_COUNT", "4", 1);
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(3, 4));
  setenv("SLURM_ARRAY_TASK_ID", "3", 1);  // not a task of this array
  EXPECT_THROW(resolve_rank(std::nullopt), UsageError);
  setenv("SLURM_ARRAY_TASK_ID", "8", 1);  // the fifth task of four: the ID as set, and its position (it said "4")
  test::expect_error([] { resolve_rank(std::nullopt); }, "",
                     {"SLURM_ARRAY_TASK_ID 8 is task 4 of the array (MIN 0, STEP 2), not in 0..3"});
  unsetenv("SLURM_ARRAY_TASK_STEP");
  unsetenv("SLURM_ARRAY_TASK_ID");
  unsetenv("SLURM_ARRAY_TASK_MIN");
  unsetenv("SLURM_ARRAY_TASK_COUNT");
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(0, 1));
  setenv("RANK", "3", 1);  // torchrun
  setenv("WORLD_SIZE", "6", 1);
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(3, 6));
  unsetenv("RANK");
  unsetenv("WORLD_SIZE");
  setenv("JOB_COMPLETION_INDEX", "7", 1);  // a Kubernetes Indexed Job: the count must be given
  try {
    resolve_rank(std::nullopt);
    ADD_FAILURE() << "JOB_COMPLETION_INDEX without JOB_COMPLETIONS was accepted";
  } catch (const UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("JOB_COMPLETIONS"), std::string::npos) << e.what();
  }
  setenv("JOB_COMPLETIONS", "10", 1);
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(7, 10));
  setenv("JOB_COMPLETIONS", "7", 1);  // index 7 of 7 workers: the message names both variables
  test::expect_error([] { resolve_rank(std::nullopt); }, "",
                     {"JOB_COMPLETION_INDEX 7 is not in 0..6 (JOB_COMPLETIONS 7)"});
  setenv("JOB_COMPLETIONS", "0", 1);
  test::expect_error([] { resolve_rank(std::nullopt); }, "", {"JOB_COMPLETIONS is 0: must be at least 1"});
  unsetenv("JOB_COMPLETION_INDEX");
  unsetenv("JOB_COMPLETIONS");
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(0, 1));
  // Two launchers' pairs: the first in docs/cluster.md's order is used (the job array before torchrun; torchrun's
  // was taken without a word), and a count of 0 or a rank outside its count is an error naming the variables (it ran
  // alone over every shard). --shard 0/0 says the count is the problem.
  setenv("RANK", "1", 1);
  setenv("WORLD_SIZE", "2", 1);
  setenv("SLURM_ARRAY_TASK_ID", "0", 1);
  setenv("SLURM_ARRAY_TASK_COUNT", "3", 1);
  EXPECT_EQ(resolve_rank(std::nullopt), std::make_pair(0, 3));
  unsetenv("SLURM_ARRAY_TASK_ID");
  unsetenv("SLURM_ARRAY_TASK_COUNT");
  setenv("WORLD_SIZE", "0", 1);
  test::expect_error([] { resolve_rank(std::nullopt); }, "", {"WORLD_SIZE is 0: must be at least 1"});
  setenv("WORLD_SIZE", "1", 1);
  test::expect_error([] { resolve_rank(std::nullopt); }, "", {"RANK 1 is not in 0..0 (WORLD_SIZE 1)"});
  unsetenv("RANK");
  unsetenv("WORLD_SIZE");
  test::expect_error([] { parse_shard("0/0"); }, "", {"--shard N is 0: must be at least 1"});
}

TEST(ExtractRank, OneGpuPerWorkerFromTheLocalRank) {
  EXPECT_EQ(worker_device(Device::parse("cuda"), 4).str(), "cuda");  // no local rank: as given
  setenv("SLURM_LOCALID", "2", 1);
  EXPECT_EQ(worker_device(Device::parse("cuda"), 4).str(), "cuda:2");
  EXPECT_EQ(worker_device(Device::parse("cuda:1"), 4).str(), "cuda:1");  // an explicit index wins
  EXPECT_EQ(worker_device(Device::parse("cpu"), 4).str(), "cpu");
  EXPECT_EQ(worker_device(Device::parse("cuda"), 1).str(), "cuda:0");  // each worker sees its own GPU
  EXPECT_EQ(worker_device(Device::parse("cuda"), 0).str(), "cuda");    // no GPU: the device check says so later
  EXPECT_THROW(worker_device(Device::parse("cuda"), 2), UsageError);
  setenv("LOCAL_RANK", "1", 1);  // torchrun's comes first
  EXPECT_EQ(worker_device(Device::parse("cuda"), 4).str(), "cuda:1");
  setenv("LOCAL_RANK", "x", 1);
  EXPECT_THROW(worker_device(Device::parse("cuda"), 4), UsageError);
  unsetenv("LOCAL_RANK");
  unsetenv("SLURM_LOCALID");
}

}  // namespace
}  // namespace airalign::features
