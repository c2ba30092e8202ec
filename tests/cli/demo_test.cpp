// The README's main command in its quick form (what the test suite runs), and `align` agreeing with
// extract + predict on the pairs of a store.
#include <gtest/gtest.h>
#include <torch/cuda.h>

#include <ATen/ATen.h>

#include <fnmatch.h>
#include <sys/stat.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/config.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/features/store.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/metric.h"
#include "airalign/pipeline/aligner.h"
#include "test_paths.h"
#include "test_util.h"

namespace airalign {
namespace {

namespace fs = std::filesystem;
using test::shell_quote;

class DemoQuick : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new test::TempDir();
    out_ = tmp_->str("demo");
    result_ = new test::RunResult(
        test::run_cli("demo --quick --device " + test::device_flag() + " --out " + shell_quote(out_)));
  }
  static void TearDownTestSuite() {
    delete result_;
    delete tmp_;
  }
  static test::TempDir* tmp_;
  static std::string out_;
  static test::RunResult* result_;
};
test::TempDir* DemoQuick::tmp_ = nullptr;
std::string DemoQuick::out_;
test::RunResult* DemoQuick::result_ = nullptr;

TEST_F(DemoQuick, RunsToItsTableAndBeatsTheBaseline) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  const auto& o = result_->out;
  for (const char* s : {"fold 0 (best epoch", "fold 4 (best epoch", "ENSEMBLE, test split", "baseline (training mean)",
                        "RANDOM weights", "Report:"})
    EXPECT_NE(o.find(s), std::string::npos) << "missing '" << s << "' in:\n" << o;
  auto s = io::read_json_file(out_ + "/summary.json");
  for (const char* k : {"ensemble", "baseline"})
    for (const char* m : {"dist", "ang", "score"}) EXPECT_TRUE(s[k][m].is_number()) << k << "." << m;
  ASSERT_EQ(s["folds"].size(), 5u);
  for (const auto& f : s["folds"]) {
    EXPECT_GE(f["best_epoch"].get<int>(), 1);
    EXPECT_TRUE(f["score"].is_number());
  }
  EXPECT_LT(s["ensemble"]["score"].get<double>(), s["baseline"]["score"].get<double>());
  EXPECT_TRUE(fs::exists(fs::path(out_) / s["report"].get<std::string>()));
  EXPECT_TRUE(fs::exists(fs::path(out_) / "report" / "curves.svg"));
}

// The bytes of the demo's deterministic files equal the ones recorded before the code was reorganised into
// layers (tests/data/demo_quick_bytes.json, tests/tools/record_demo_bytes.py): the synthetic scenes on every
// machine; the features, the run and the predictions where this machine's kernels have a record.
TEST_F(DemoQuick, FilesEqualTheRecordedBytes) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  if (test::device_flag() != "cpu") GTEST_SKIP() << "the bytes are recorded for CPU runs";
  const auto rec = io::read_json_file(test::data_path("demo_quick_bytes.json"));
  std::vector<std::string> skipped = rec.at("skipped").get<std::vector<std::string>>();
  std::map<std::string, std::string> portable, machine;
  for (const auto& e : fs::recursive_directory_iterator(out_)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = fs::relative(e.path(), out_).string();
    bool skip = false;
    for (const auto& p : skipped) skip = skip || fnmatch(p.c_str(), rel.c_str(), 0) == 0;
    if (!skip) (rel.rfind("data/", 0) == 0 ? portable : machine)[rel] = sha256_file(e.path());
  }
  auto compare = [](const std::map<std::string, std::string>& got, const nlohmann::json& want, const char* what) {
    size_t differ = 0;
    for (const auto& [rel, h] : want.items()) {
      auto it = got.find(rel);
      if (it == got.end()) {
        ADD_FAILURE() << what << ": " << rel << " was not written";
      } else if (it->second != h.get<std::string>() && differ++ < 10) {
        ADD_FAILURE() << what << ": " << rel << " differs from the recorded bytes";
      }
    }
    for (const auto& [rel, h] : got)
      if (!want.contains(rel)) ADD_FAILURE() << what << ": " << rel << " is new (not recorded)";
    EXPECT_EQ(differ, 0u) << what << ": files that differ";
  };
  compare(portable, rec.at("portable"), "synthetic scenes");
  auto info = test::run_cli("info --json");
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const auto j = nlohmann::json::parse(info.out);
  const std::string core = j["blas"].value("openblas_core", "");
  const std::string key = fmt::format("libtorch {}, {}, openblas {}, sanitized {}", j["libtorch"].get<std::string>(),
                                      j["cpu"]["torch_capability"].get<std::string>(), core.empty() ? "none" : core,
                                      j["build"]["sanitized"].get<bool>() ? "true" : "false");
  if (!rec.at("machines").contains(key))
    GTEST_SKIP() << "no recorded bytes for \"" << key << "\": the synthetic scenes were compared, the "
                 << machine.size() << " machine-dependent files (features, run, predictions) were not";
  compare(machine, rec["machines"][key], key.c_str());
}

TEST_F(DemoQuick, SummaryNumbersAreWhatEvalGivesOnTheWrittenFiles) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  auto s = io::read_json_file(out_ + "/summary.json");
  auto pred = (fs::path(out_) / s["result_txt"].get<std::string>()).string();
  auto truth = (fs::path(out_) / s["truth_txt"].get<std::string>()).string();
  auto r = test::run_cli("eval --pred " + shell_quote(pred) + " --truth " + shell_quote(truth) + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto e = io::parse_json_strict(r.out, "eval stdout");
  for (const char* m : {"dist", "ang", "score"}) EXPECT_EQ(e[m].get<double>(), s["ensemble"][m].get<double>()) << m;
  auto base = (fs::path(out_) / s["baseline_txt"].get<std::string>()).string();
  r = test::run_cli("eval --pred " + shell_quote(base) + " --truth " + shell_quote(truth) + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  e = io::parse_json_strict(r.out, "eval stdout");
  EXPECT_EQ(e["score"].get<double>(), s["baseline"]["score"].get<double>());
}

// Without a GPU, --device cuda is a clear error in every command that takes a device: exit 1, a message naming the
// device (a CUDA build says no GPU is visible, a CPU build that it has no CUDA), and nothing written.
TEST_F(DemoQuick, DeviceCudaWithoutAGpuIsAClearErrorInEveryCommand) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  if (torch::cuda::is_available()) GTEST_SKIP() << "a GPU is present: AIRALIGN_TEST_DEVICE=cuda runs the suite on it";
  const auto w = shell_quote(out_ + "/pi3-small-random.safetensors");
  std::vector<std::string> images;
  for (const auto& e : fs::recursive_directory_iterator(out_ + "/data/train_tour"))
    if (e.is_regular_file()) images.push_back(e.path().string());
  std::sort(images.begin(), images.end());
  ASSERT_GE(images.size(), 2u);
  const auto two = shell_quote(images[0]) + " " + shell_quote(images[1]);
  const auto o = tmp_->str("cuda-out");
  const std::vector<std::string> commands = {
      "pi3 --weights " + w + " --input " + shell_quote(test::data_path("pi3_tiny/outputs.safetensors")) + " --dump " +
          shell_quote(o + "/dump.safetensors"),
      "reconstruct --weights " + w + " --image-size 56 --out " + shell_quote(o + "/rec") + " --images " + two,
      "extract --data " + shell_quote(out_ + "/data") + " --weights " + w + " --image-size 56 --out " +
          shell_quote(o + "/feats"),
      "train --features " + shell_quote(out_ + "/features/train") + " --out " + shell_quote(o + "/run"),
      "predict --features " + shell_quote(out_ + "/features/test") + " --model " + shell_quote(out_ + "/run") +
          " --out " + shell_quote(o + "/pred"),
      "align --weights " + w + " --model " + shell_quote(out_ + "/run") + " " + two,
      "demo --quick --out " + shell_quote(o + "/demo"),
  };
  for (const auto& c : commands) {
    SCOPED_TRACE(c);
    auto r = test::run_cli(c + " --device cuda");
    EXPECT_EQ(r.exit_code, 1) << r.err;
    EXPECT_NE(r.err.find("--device cuda"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(AIRALIGN_HAVE_CUDA ? "no CUDA GPU is visible" : "without CUDA"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(o)) << "wrote " << o;
  }
}

TEST_F(DemoQuick, AlignAgreesWithExtractAndPredict) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  // a store of a few training pairs made as the training store was (f16 storage), predicted by the demo's ensemble
  auto weights = out_ + "/pi3-small-random.safetensors";
  auto store = tmp_->str("store"), pred = tmp_->str("pred");
  const std::string extract = "extract --data " + shell_quote(out_ + "/data") + " --weights " + shell_quote(weights) +
                              " --image-size 112 --scenes 0839 --pairs-per-scene 6 --seed 2 --out ";
  auto r = test::run_cli(extract + shell_quote(store));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run_cli("predict --features " + shell_quote(store) + " --model " + shell_quote(out_ + "/run") + " --out " +
                    shell_quote(pred));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // features stored in another dtype than the training store's are other numbers: predict refuses them
  auto f32 = tmp_->str("f32store");
  ASSERT_EQ(test::run_cli(extract + shell_quote(f32) + " --store-dtype f32").exit_code, 0);
  r = test::run_cli("predict --features " + shell_quote(f32) + " --model " + shell_quote(out_ + "/run") + " --out " +
                    shell_quote(tmp_->str("pred32")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("store_dtype (model: \"f16\", store: \"f32\")"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(tmp_->str("pred32")));
  auto preds = eval::read_predictions_csv(pred + "/predictions.csv");
  auto rows = features::read_pairs_tsv(store + "/pairs.tsv");
  ASSERT_EQ(preds.rows.size(), rows.size());
  int compared = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    if (rows[i].is_self()) continue;
    auto a = test::run_cli("align --weights " + shell_quote(weights) + " --model " + shell_quote(out_ + "/run") + " " +
                           shell_quote(out_ + "/data/" + rows[i].image_a) + " " +
                           shell_quote(out_ + "/data/" + rows[i].image_b) + " --json");
    ASSERT_EQ(a.exit_code, 0) << a.err;
    auto j = io::parse_json_strict(a.out, "align stdout");
    const auto& p = preds.rows[i];
    ASSERT_EQ(p.pair_index, rows[i].pair_index);
    double dh = std::fmod(std::abs(j["heading_deg"].get<double>() - p.heading) + 180.0, 360.0) - 180.0;
    EXPECT_LE(std::abs(dh), 1e-3) << rows[i].json_path;
    EXPECT_NEAR(j["range_m"].get<double>(), p.range, 1e-3) << rows[i].json_path;
    EXPECT_NEAR(j["range_std"].get<double>(), p.range_std, 1e-3) << rows[i].json_path;
    EXPECT_TRUE(j["timings"].contains("encoder_ms"));
    if (++compared == 3) break;
  }
  EXPECT_EQ(compared, 3);
}

// The stream form of the Aligner (a goal image set once, frames from memory) gives the two-image form's numbers,
// bit for bit, whatever the frame comes as: a file, an RGB or BGR buffer with padded rows, a tensor.
TEST_F(DemoQuick, AlignerStreamFormGivesTheTwoImageNumbers) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  std::vector<std::string> images;
  for (const auto& e : fs::directory_iterator(out_ + "/data/train_tour/0839"))
    if (e.is_regular_file() && e.path().extension() != ".json") images.push_back(e.path().string());
  std::sort(images.begin(), images.end());
  ASSERT_GE(images.size(), 2u);
  pipeline::AlignerOptions o;
  o.weights = out_ + "/pi3-small-random.safetensors";
  o.model = out_ + "/run";
  o.device = Device::parse(test::device_flag());
  auto aligner = pipeline::Aligner::load(o);
  const pipeline::Aligner untargeted = aligner;  // copies share the model; each has its own target
  const std::string& goal = images[0];
  auto pair = aligner.align(images[1], goal);
  EXPECT_FALSE(pair.self_pair);
  EXPECT_FALSE(aligner.has_target()) << "the two-image form changed this Aligner's target";

  auto t = aligner.set_target(goal);
  EXPECT_TRUE(t.contains("encoder_ms")) << t.dump();
  auto same = [&](const pipeline::AlignResult& r, const std::string& how) {
    EXPECT_EQ(r.prediction.heading_deg, pair.prediction.heading_deg) << how;
    EXPECT_EQ(r.prediction.range_m, pair.prediction.range_m) << how;
    EXPECT_EQ(r.prediction.heading_spread_deg, pair.prediction.heading_spread_deg) << how;
    EXPECT_EQ(r.prediction.range_std, pair.prediction.range_std) << how;
    for (const char* k : {"decode_resize_ms", "encoder_ms", "decoder_features_ms", "heads_ms"})
      EXPECT_TRUE(r.timings.contains(k)) << how << ": " << k;
    EXPECT_GT(r.total_ms, 0) << how;
  };
  same(aligner.align(images[1]), "frame file");

  // The frame's pixels as a camera would hand them over: 8-bit, packed RGB, then BGR with padded rows.
  const at::Tensor native = io::load_image(images[1], {0, 0});
  const at::Tensor rgb8 = (native * 255.0).round().to(at::kByte).permute({1, 2, 0}).contiguous();
  const int64_t h = rgb8.size(0), w = rgb8.size(1);
  io::PixelView px{rgb8.data_ptr<uint8_t>(), w, h, 0, io::ChannelOrder::RGB};
  same(aligner.align(px), "RGB buffer");
  const int64_t stride = w * 3 + 7;
  std::vector<uint8_t> bgr(static_cast<size_t>(stride * h), 0xAB);
  const uint8_t* src = rgb8.data_ptr<uint8_t>();
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) bgr[static_cast<size_t>(y * stride + 3 * x + c)] = src[(y * w + x) * 3 + (2 - c)];
  same(aligner.align(io::PixelView{bgr.data(), w, h, stride, io::ChannelOrder::BGR}), "BGR buffer, padded rows");
  // A tensor at the store's size is taken as it is.
  auto info = io::read_json_file(out_ + "/run/fold_0/config.json");
  const io::ImageSize size{info["store"]["image_size"][0].get<int64_t>(),
                           info["store"]["image_size"][1].get<int64_t>()};
  same(aligner.align(io::load_image(images[1], size)), "tensor at the store's size");

  // The goal given as pixels is the same goal.
  auto other = aligner;
  const at::Tensor goal8 = (io::load_image(goal, {0, 0}) * 255.0).round().to(at::kByte).permute({1, 2, 0}).contiguous();
  other.set_target(io::PixelView{goal8.data_ptr<uint8_t>(), goal8.size(1), goal8.size(0), 0, io::ChannelOrder::RGB});
  same(other.align(images[1]), "goal as a buffer");

  // The goal file as a frame is a self-pair; a frame that is not the goal is not.
  auto self = aligner.align(goal);
  EXPECT_TRUE(self.self_pair);
  EXPECT_EQ(self.prediction.heading_deg, 0.0);
  EXPECT_EQ(self.prediction.range_m, 0.0);

  // Bad input: a clear error, and the target stays.
  test::expect_error([&] { (void)untargeted.align(images[1]); }, "align: no target set");
  test::expect_error(
      [&] {
        aligner.set_target(io::PixelView{nullptr, w, h, 0, io::ChannelOrder::RGB});
      },
      "", {"goal image", "null"});
  test::expect_error(
      [&] {
        (void)aligner.align(io::PixelView{src, w, h, w * 3 - 1, io::ChannelOrder::RGB});
      },
      "", {"frame", "stride"});
  test::expect_error(
      [&] {
        (void)aligner.align(io::PixelView{nullptr, 0, 0, 0, io::ChannelOrder::RGB});
      },
      "", {"frame", "0x0 is empty"});
  test::expect_error(  // a size whose pixel count overflows int64: refused by size, the buffer never read
      [&] {
        (void)aligner.align(io::PixelView{src, int64_t{1} << 40, int64_t{1} << 40, 0, io::ChannelOrder::RGB});
      },
      "", {"frame", "more than the"});
  test::expect_error([&] { (void)aligner.align(at::zeros({4, 8, 8})); }, "", {"frame", "[3, H, W]"});
  test::expect_error([&] { (void)aligner.align(at::zeros({3, 0, 8})); }, "", {"frame", "8x0 is empty"});
  test::expect_error([&] { (void)aligner.align(at::full({3, 8, 8}, std::nan(""))); }, "", {"frame", "NaN or infinite"});
  // 8-bit values as floats were clamped to a white frame and aligned; a frame in [-1, 1] likewise to a dark one
  test::expect_error(
      [&] {
        (void)aligner.align(at::full({3, 8, 8}, 200.0));
      },
      "", {"frame", "spans [200, 200]", "divide by 255"});
  test::expect_error([&] { (void)aligner.align(at::full({3, 8, 8}, -1.0)); }, "", {"frame", "spans [-1, -1]"});
  (void)aligner.align(at::full({3, 8, 8}, 1.01));  // a resampler's overshoot is clamped, as a file's would be
  same(aligner.align(px), "after the refused calls");

  // Memory stays flat over a run of frames (allocator caches settle within the first few).
  if (AIRALIGN_SANITIZED) return;  // ASan's quarantine holds freed memory by design
  for (int i = 0; i < 10; ++i) (void)aligner.align(px);
  const long long before = rss_bytes();
  for (int i = 0; i < 60; ++i) (void)aligner.align(px);
  const long long grown = rss_bytes() - before;
  EXPECT_LT(grown, 8ll << 20) << "resident memory grew by " << grown << " bytes over 60 frames";
}

// `follow` on a folder, on standard input and as a live source: one JSON line per aligned frame with the numbers of
// `align` for that frame, bad frames skipped and counted, drops counted, a clean stop on SIGTERM.
// follow's stdout: one JSON object per line.
std::vector<io::json> lines_of(const std::string& text) {
  std::vector<io::json> v;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) v.push_back(io::parse_json_strict(l, "follow stdout line"));
  return v;
}

TEST_F(DemoQuick, FollowAlignsAStreamOfFrames) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  std::vector<std::string> images;
  for (const auto& e : fs::directory_iterator(out_ + "/data/train_tour/0839"))
    if (e.is_regular_file() && e.path().extension() != ".json") images.push_back(e.path().string());
  std::sort(images.begin(), images.end());
  ASSERT_GE(images.size(), 4u);
  const std::string goal = images[0];
  const auto frames = tmp_->path() / "frames";
  fs::create_directories(frames);
  const int n = 4;
  for (int i = 0; i < n; ++i)
    fs::copy_file(images[static_cast<size_t>(i)],
                  frames / fmt::format("f{:02d}{}", i, fs::path(images[0]).extension().string()));
  test::write_file(frames / "f02b.jpg", "not a jpeg");            // sorts between f02 and f03: frame index 3
  test::write_file(frames / "._f00.jpg", "macOS resource fork");  // hidden: not a frame at all
  const std::string base = "follow --weights " + shell_quote(out_ + "/pi3-small-random.safetensors") + " --model " +
                           shell_quote(out_ + "/run") + " --target " + shell_quote(goal) + " ";
  auto r = test::run_cli(base + shell_quote(frames.string()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto v = lines_of(r.out);
  ASSERT_EQ(v.size(), static_cast<size_t>(n + 1)) << r.out;
  const auto& sum = v.back();
  EXPECT_TRUE(sum["summary"].get<bool>());
  EXPECT_EQ(sum["frames"].get<int>(), n);
  EXPECT_EQ(sum["skipped"].get<int>(), 1);
  EXPECT_EQ(sum["dropped"].get<int>(), 0) << "a folder at the aligner's pace drops nothing";
  EXPECT_FALSE(sum["interrupted"].get<bool>());
  EXPECT_NE(r.err.find("f02b.jpg"), std::string::npos) << r.err;
  // Frame 1's numbers are those of `align` on that frame and the goal.
  auto a =
      test::run_cli("align --weights " + shell_quote(out_ + "/pi3-small-random.safetensors") + " --model " +
                    shell_quote(out_ + "/run") + " " +
                    shell_quote((frames / fmt::format("f01{}", fs::path(images[0]).extension().string())).string()) +
                    " " + shell_quote(goal) + " --json");
  ASSERT_EQ(a.exit_code, 0) << a.err;
  auto j = io::parse_json_strict(a.out, "align stdout");
  EXPECT_EQ(v[1]["frame"].get<int>(), 1);
  EXPECT_EQ(v[1]["heading_deg"].get<double>(), j["heading_deg"].get<double>());
  EXPECT_EQ(v[1]["range_m"].get<double>(), j["range_m"].get<double>());
  for (const char* k : {"decode_resize_ms", "encoder_ms", "decoder_features_ms", "heads_ms", "total_ms"})
    EXPECT_TRUE(v[1]["latency_ms"].contains(k)) << k;
  EXPECT_EQ(v[3]["frame"].get<int>(), 4) << "the bad frame keeps its index";

  // --on-bad-frame stop: exit 1 naming the frame, after the summary line (which names it too).
  r = test::run_cli(base + shell_quote(frames.string()) + " --on-bad-frame stop");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("f02b.jpg"), std::string::npos) << r.err;
  v = lines_of(r.out);
  ASSERT_EQ(v.size(), 4u) << r.out;
  EXPECT_TRUE(v.back()["summary"].get<bool>());
  EXPECT_NE(v.back()["stopped_on_bad_frame"].get<std::string>().find("frame 3"), std::string::npos) << r.out;

  // A folder of odd entries: a name that is not UTF-8 (its JSON line carries U+FFFD), a broken and a looping link
  // with image names (frames that fail to read: skipped and counted, not left out).
  const auto odd = tmp_->path() / "odd";
  fs::create_directories(odd);
  const std::string ext = fs::path(images[0]).extension().string();
  fs::copy_file(images[1], odd / ("a\xff\xfe" + ext));
  fs::create_symlink(odd / "gone.jpg", odd / "b-dangling.jpg");
  fs::create_symlink(odd / "c-loop.jpg", odd / "c-loop.jpg");
  r = test::run_cli(base + shell_quote(odd.string()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v = lines_of(r.out);
  ASSERT_EQ(v.size(), 2u) << r.out;
  EXPECT_NE(v[0]["source"].get<std::string>().find("a\xef\xbf\xbd\xef\xbf\xbd"), std::string::npos) << r.out;
  EXPECT_EQ(v[1]["frames"].get<int>(), 1);
  EXPECT_EQ(v[1]["skipped"].get<int>(), 2) << r.err;
  EXPECT_NE(r.err.find("b-dangling.jpg"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("c-loop.jpg"), std::string::npos) << r.err;

  // An output that cannot be written: exit 1 with a message, not a loop aligning into nothing.
  {
    const std::string full_err = tmp_->str("full.err");
    const int rc = std::system((std::string(AIRALIGN_CLI) + " " + base + shell_quote(frames.string()) +
                                " >/dev/full 2>" + shell_quote(full_err))
                                   .c_str());
    EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 1) << rc;
    EXPECT_NE(test::slurp(full_err).find("cannot write to the output"), std::string::npos) << test::slurp(full_err);
  }
  for (const char* rate : {"nan", "inf", "1e-300"}) {
    r = test::run_cli(base + shell_quote(frames.string()) + " --rate " + rate);
    EXPECT_EQ(r.exit_code, 2) << rate;
    EXPECT_NE(r.err.find("--rate"), std::string::npos) << r.err;
  }

  // Standard input, --every and --max-frames.
  std::string list;
  for (int i = 0; i < n; ++i) list += images[static_cast<size_t>(i)] + "\n";
  test::write_file(tmp_->path() / "list.txt", list + "\n");
  r = test::run_cli(base + "- --every 2 --no-drop < " + shell_quote(tmp_->str("list.txt")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v = lines_of(r.out);
  ASSERT_EQ(v.size(), 3u) << r.out;
  EXPECT_EQ(v[0]["frame"].get<int>(), 0);
  EXPECT_EQ(v[1]["frame"].get<int>(), 2);
  EXPECT_EQ(v[2]["passed_over"].get<int>(), 2);
  // The goal file itself as a frame is a self-pair, exactly 0 0, as `align goal goal` gives.
  test::write_file(tmp_->path() / "goal.txt", goal + "\n" + images[1] + "\n");
  r = test::run_cli(base + "- --no-drop < " + shell_quote(tmp_->str("goal.txt")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v = lines_of(r.out);
  ASSERT_EQ(v.size(), 3u) << r.out;
  EXPECT_TRUE(v[0]["self_pair"].get<bool>());
  EXPECT_EQ(v[0]["heading_deg"].get<double>(), 0.0);
  EXPECT_EQ(v[0]["range_m"].get<double>(), 0.0);
  EXPECT_FALSE(v[1]["self_pair"].get<bool>());
  r = test::run_cli(base + "- --max-frames 1 < " + shell_quote(tmp_->str("list.txt")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(lines_of(r.out).size(), 2u) << r.out;
  r = test::run_cli(base + "- --no-drop < " + shell_quote(tmp_->str("list.txt")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v = lines_of(r.out);
  ASSERT_EQ(v.size(), static_cast<size_t>(n + 1)) << "--no-drop dropped frames: " << r.out;
  EXPECT_EQ(v.back()["dropped"].get<int>(), 0);

  // Played as a live source far faster than it is aligned: every frame is aligned, dropped or skipped.
  r = test::run_cli(base + shell_quote(frames.string()) + " --rate 1000");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v = lines_of(r.out);
  const auto& live = v.back();
  EXPECT_EQ(live["frames"].get<int>() + live["dropped"].get<int>() + live["skipped"].get<int>(), n + 1) << r.out;
  EXPECT_GE(live["dropped"].get<int>(), 1) << "5 frames within 5 ms, none dropped: " << r.out;

  // SIGTERM ends the loop with the summary line, exit 0: sent once the first frame is out (frames come every 2 s).
  const std::string out = tmp_->str("term.out"), err = tmp_->str("term.err");
  // Each run below starts from no output file: the wait for "a first line" saw the run before's file, and the
  // signal then came before follow had its handler (a shell's background job starts with SIGINT ignored).
  const std::string cmd = "rm -f " + shell_quote(out) + "; " + std::string(AIRALIGN_CLI) + " " + base +
                          shell_quote(frames.string()) + " --rate 0.5 >" + shell_quote(out) + " 2>" + shell_quote(err) +
                          " & p=$!; for i in $(seq 1200); do [ -s " + shell_quote(out) +
                          " ] && break; sleep 0.1; done; kill -TERM $p; wait $p";
  const int rc = std::system(("bash -c " + shell_quote(cmd)).c_str());
  EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 0) << rc << test::slurp(err);
  v = lines_of(test::slurp(out));
  ASSERT_FALSE(v.empty()) << test::slurp(err);
  EXPECT_TRUE(v.back()["summary"].get<bool>());
  EXPECT_TRUE(v.back()["interrupted"].get<bool>()) << test::slurp(out);
  EXPECT_LT(v.back()["frames"].get<int>(), n);

  // SIGINT while paths still arrive on standard input, fast (blank-looking lines among them): the loop ends with
  // its summary and exit 0. The reader is left running in the process's exit, so it must not touch the libraries
  // then (before, it went on decoding the lines that kept coming, and half of such runs ended in SIGSEGV after the
  // summary line).
  for (int run = 0; run < 2; ++run) {
    SCOPED_TRACE(run);
    // The feed outlasts any start-up (it ended on its own once under a loaded ctest -j2, before the signal: the
    // summary then said not interrupted); it stops at the first write after follow has gone.
    std::string feed = "for i in $(seq 200000); do echo " + shell_quote(images[static_cast<size_t>(run)]) +
                       " || exit; echo ' ' || exit; sleep 0.005; done";
    const std::string c2 = "rm -f " + shell_quote(out) + "; (" + feed + ") | " + std::string(AIRALIGN_CLI) + " " +
                           base + "- >" + shell_quote(out) + " 2>" + shell_quote(err) +
                           " & p=$!; for i in $(seq 1200); do [ -s " + shell_quote(out) +
                           " ] && break; sleep 0.1; done; sleep 0.5; kill -INT $p; wait $p";
    const int rc2 = std::system(("bash -c " + shell_quote(c2)).c_str());
    EXPECT_TRUE(WIFEXITED(rc2) && WEXITSTATUS(rc2) == 0) << rc2 << test::slurp(err);
    v = lines_of(test::slurp(out));
    ASSERT_FALSE(v.empty()) << test::slurp(err);
    EXPECT_TRUE(v.back()["summary"].get<bool>());
    EXPECT_TRUE(v.back()["interrupted"].get<bool>()) << test::slurp(err);
    EXPECT_EQ(v.back()["skipped"].get<int>(), 0) << "a blank-looking line was taken for a path: " << test::slurp(err);
  }

  // SIGINT while standard input is open with nothing coming: one signal ends the process once the summary is out
  // (the exit flushed every stdio stream, standard input's too, whose lock the blocked reader holds: the process
  // stayed until the feed closed its end, here 40 s later).
  const std::string fifo = tmp_->str("idle.fifo"), took = tmp_->str("idle.took");
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const std::string c3 = "rm -f " + shell_quote(out) + "; (echo " + shell_quote(images[0]) + "; exec sleep 40) >" +
                         shell_quote(fifo) + " & f=$!; " + std::string(AIRALIGN_CLI) + " " + base + "- <" +
                         shell_quote(fifo) + " >" + shell_quote(out) + " 2>" + shell_quote(err) +
                         " & p=$!; for i in $(seq 1200); do [ -s " + shell_quote(out) +
                         " ] && break; sleep 0.1; done; sleep 0.5; kill -INT $p; t0=$(date +%s%N); wait $p; rc=$?; " +
                         "echo $(( ($(date +%s%N) - t0) / 1000000 )) >" + shell_quote(took) + "; kill $f; exit $rc";
  const int rc3 = std::system(("bash -c " + shell_quote(c3)).c_str());
  EXPECT_TRUE(WIFEXITED(rc3) && WEXITSTATUS(rc3) == 0) << rc3 << test::slurp(err);
  EXPECT_LT(std::stol(test::slurp(took)), 10000) << "ms from the signal to the end: " << test::slurp(err);
  v = lines_of(test::slurp(out));
  ASSERT_FALSE(v.empty()) << test::slurp(err);
  EXPECT_TRUE(v.back()["summary"].get<bool>());
  EXPECT_TRUE(v.back()["interrupted"].get<bool>()) << test::slurp(out);

  // SIGINT while follow is blocked writing a line to a reader that has stopped reading (a full pipe): the write goes
  // on once the reader reads again, and the loop ends with its summary, exit 0, every aligned frame's line out. The
  // signal used to fail that write (EINTR): the line was lost, no summary, exit 1.
  const std::string out_fifo = tmp_->str("blocked.fifo"), got = tmp_->str("blocked.out");
  ASSERT_EQ(::mkfifo(out_fifo.c_str(), 0600), 0);
  const std::string feed4 = "for i in $(seq 100000); do echo " + shell_quote(images[0]) + " || exit; done";
  const std::string c4 =
      "(" + feed4 + ") | " + std::string(AIRALIGN_CLI) + " " + base + "- --no-drop >" + shell_quote(out_fifo) + " 2>" +
      shell_quote(err) + " & p=$!; exec 3<" + shell_quote(out_fifo) +
      "; w=none; k=0; for i in $(seq 600); do w=$(cat /proc/$p/wchan 2>/dev/null); case $w in "
      "*pipe_write*|*poll*) k=$((k+1)); [ $k -ge 5 ] && break;; *) k=0;; esac; sleep 0.1; done; echo \"wchan $w\" >" +
      shell_quote(took) + "; kill -INT $p; cat <&3 >" + shell_quote(got) + "; wait $p";
  const int rc4 = std::system(("bash -c " + shell_quote(c4)).c_str());
  // Blocked on its output: in the write, or in the poll() before it (cli/follow_cmd.cpp), by the kernel's wchan.
  const auto blocked = [&] {
    const std::string t = test::slurp(took);
    return t.find("pipe_write") != std::string::npos || t.find("poll") != std::string::npos;
  };
  ASSERT_TRUE(blocked()) << "follow never blocked writing its output (" << test::slurp(took)
                         << "): " << test::slurp(err);
  EXPECT_TRUE(WIFEXITED(rc4) && WEXITSTATUS(rc4) == 0) << rc4 << test::slurp(err);
  v = lines_of(test::slurp(got));
  ASSERT_GE(v.size(), 2u) << test::slurp(err);
  EXPECT_TRUE(v.back()["summary"].get<bool>()) << test::slurp(err);
  EXPECT_TRUE(v.back()["interrupted"].get<bool>());
  EXPECT_EQ(v.back()["frames"].get<size_t>(), v.size() - 1) << "a frame's line was lost";
  // ... and a reader that takes nothing more after the signal: follow ends by itself, exit 1, saying why, within
  // seconds (the restarted write waited for the reader for ever; only a second signal ended it).
  const std::string c5 = "(" + feed4 + ") | " + std::string(AIRALIGN_CLI) + " " + base + "- --no-drop >" +
                         shell_quote(out_fifo) + " 2>" + shell_quote(err) + " & p=$!; exec 3<" + shell_quote(out_fifo) +
                         "; w=none; k=0; for i in $(seq 600); do w=$(cat /proc/$p/wchan 2>/dev/null); case $w in "
                         "*pipe_write*|*poll*) k=$((k+1)); [ $k -ge 5 ] && break;; *) k=0;; esac; sleep 0.1; done; "
                         "kill -TERM $p; t0=$(date +%s%N); wait $p; "
                         "rc=$?; echo \"$(( ($(date +%s%N) - t0) / 1000000 )) $w\" >" +
                         shell_quote(took) + "; cat <&3 >/dev/null; exit $rc";
  const int rc5 = std::system(("bash -c " + shell_quote(c5)).c_str());
  ASSERT_TRUE(blocked()) << test::slurp(took) << test::slurp(err);
  EXPECT_TRUE(WIFEXITED(rc5) && WEXITSTATUS(rc5) == 1) << rc5 << test::slurp(err);
  EXPECT_LT(std::stol(test::slurp(took)), 10000) << "ms from the signal to the end: " << test::slurp(err);
  EXPECT_NE(test::slurp(err).find("stopped by a signal while its output was blocked"), std::string::npos)
      << test::slurp(err);
}

// One image file as INPUT is one frame read as a folder's file is: the goal file itself is a self-pair, a JPEG cut
// short a bad frame (FFmpeg took both as a one-frame video: it concealed the damage and aligned the result).
TEST_F(DemoQuick, FollowTakesOneImageFileAsOneFrame) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  const std::string goal = out_ + "/approach/goal.jpeg";
  const std::string base = "follow --weights " + shell_quote(out_ + "/pi3-small-random.safetensors") + " --model " +
                           shell_quote(out_ + "/run") + " --target " + shell_quote(goal) + " ";
  auto r = test::run_cli(base + shell_quote(goal));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto v = lines_of(r.out);
  ASSERT_EQ(v.size(), 2u) << r.out;
  EXPECT_TRUE(v[0].at("self_pair").get<bool>()) << r.out;
  EXPECT_EQ(v[0].at("source").get<std::string>(), goal);
  EXPECT_EQ(v[1].at("frames").get<int>(), 1);
  const std::string whole = test::slurp(goal);
  const std::string cut = tmp_->str("cut.jpeg");
  test::write_file(cut, whole.substr(0, whole.size() / 2));
  r = test::run_cli(base + shell_quote(cut));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  v = lines_of(r.out);
  ASSERT_EQ(v.size(), 1u) << r.out;  // the summary alone
  EXPECT_EQ(v[0].at("frames").get<int>(), 0);
  EXPECT_EQ(v[0].at("skipped").get<int>(), 1) << r.out;
  EXPECT_NE(r.err.find("cut.jpeg: JPEG data truncated or corrupt"), std::string::npos) << r.err;
}

// The demo's approach flight (docs/synth.md, "Approach flights"): `follow` on its video reproduces the demo's own
// loop frame for frame, tracks the truth better than the training mean, and reads the same flight from its folder.
TEST_F(DemoQuick, FollowTracksTheApproachFlightFromItsVideoAndItsFrames) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  const auto s = io::read_json_file(out_ + "/summary.json");
  const auto& a = s.at("approach");
  EXPECT_EQ(a.at("frames").get<int>(), 20);
  EXPECT_EQ(a.at("dropped").get<int>(), 0);
  EXPECT_TRUE(a.at("beats_baseline").get<bool>()) << a.dump();
  for (const auto& p : a.at("plots")) EXPECT_TRUE(fs::exists(out_ + "/" + p.get<std::string>())) << p;
  EXPECT_NE(result_->out.find("approach flight (follow)"), std::string::npos);
  const auto truth = test::slurp(out_ + "/approach/truth.csv");
  std::vector<double> th, tr;
  {
    std::istringstream in(truth);
    std::string l;
    std::getline(in, l);  // header
    while (std::getline(in, l)) {
      std::vector<std::string> f;
      std::stringstream ss(l);
      for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
      ASSERT_EQ(f.size(), 7u) << l;
      th.push_back(std::stod(f[5]));
      tr.push_back(std::stod(f[6]));
    }
  }
  ASSERT_EQ(th.size(), 20u);
  const std::string base = "follow --weights " + shell_quote(out_ + "/pi3-small-random.safetensors") + " --model " +
                           shell_quote(out_ + "/run") + " --target " + shell_quote(out_ + "/approach/goal.jpeg") + " ";
  auto frames_of = [](const std::string& text) {
    std::vector<io::json> v;
    std::istringstream in(text);
    for (std::string l; std::getline(in, l);) {
      auto j = io::parse_json_strict(l, "follow stdout line");
      if (!j.contains("summary")) v.push_back(j);
    }
    return v;
  };
  const std::string input = a.at("input");
  auto r = test::run_cli(base + shell_quote(out_ + "/" + input));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto video = frames_of(r.out);
  const auto demo = frames_of(test::slurp(out_ + "/approach/follow.jsonl"));
  ASSERT_EQ(video.size(), 20u);
  ASSERT_EQ(demo.size(), 20u);
  for (size_t i = 0; i < video.size(); ++i) {
    EXPECT_EQ(video[i].at("frame").get<size_t>(), i);
    EXPECT_EQ(video[i].at("heading_deg").get<double>(), demo[i].at("heading_deg").get<double>()) << i;
    EXPECT_EQ(video[i].at("range_m").get<double>(), demo[i].at("range_m").get<double>()) << i;
  }
  // The frames folder: the same flight before video compression. Both track the truth better than the baseline.
  r = test::run_cli(base + shell_quote(out_ + "/approach/frames"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto folder = frames_of(r.out);
  ASSERT_EQ(folder.size(), 20u);
  auto score = [&](const std::vector<io::json>& v) {
    std::vector<double> ph, pr;
    for (const auto& j : v) ph.push_back(j.at("heading_deg")), pr.push_back(j.at("range_m"));
    return eval::evaluate(ph, pr, th, tr).score;
  };
  const double baseline = s.at("approach").at("baseline").at("score").get<double>();
  EXPECT_LT(score(video), baseline);
  EXPECT_LT(score(folder), baseline);
  EXPECT_NEAR(score(video), a.at("follow").at("score").get<double>(), 1e-12);
  if (input.find(".avi") != std::string::npos) {
    EXPECT_NE(video[0].at("source").get<std::string>().find("approach.avi#0"), std::string::npos);
    // A video file at --rate is a live source; a camera or URL is live already and refuses --rate.
    r = test::run_cli(base + "--rate 1000 " + shell_quote(out_ + "/" + input));
    EXPECT_EQ(r.exit_code, 0) << r.err;
    r = test::run_cli(base + "--rate 5 /dev/video0");
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_NE(r.err.find("is live already"), std::string::npos) << r.err;
  }
  r = test::run_cli(base + shell_quote(out_ + "/approach/none.avi"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("none.avi: no such file"), std::string::npos) << r.err;
  test::write_file(tmp_->path() / "junk.avi", std::string(2048, 'j'));
  r = test::run_cli(base + shell_quote((tmp_->path() / "junk.avi").string()));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("junk.avi"), std::string::npos) << r.err;
}

TEST_F(DemoQuick, AlignRefusesWhatPredictRefusesARunRecordWithoutThePi3Config) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  // The demo's run as an older airalign would have written it: the training store record has no backbone.config.
  auto old = tmp_->str("run-without-config");
  fs::copy(out_ + "/run", old, fs::copy_options::recursive);
  int edited = 0;
  for (const auto& e : fs::directory_iterator(old)) {
    auto cfg = e.path() / "config.json";
    if (!fs::exists(cfg)) continue;
    auto j = io::read_json_file(cfg.string());
    ASSERT_TRUE(j["store"]["backbone"].contains("config")) << cfg;
    j["store"]["backbone"].erase("config");
    std::ofstream(cfg) << j.dump(1);
    ++edited;
  }
  ASSERT_EQ(edited, 5);
  auto weights = out_ + "/pi3-small-random.safetensors";
  auto store = tmp_->str("store-old-run");
  auto r = test::run_cli("extract --data " + shell_quote(out_ + "/data") + " --weights " + shell_quote(weights) +
                         " --image-size 112 --scenes 0839 --pairs-per-scene 2 --seed 2 --out " + shell_quote(store));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto rows = features::read_pairs_tsv(store + "/pairs.tsv");
  ASSERT_FALSE(rows.empty());
  const std::string expected = "lacks backbone_config: it was made by an older airalign";
  r = test::run_cli("predict --features " + shell_quote(store) + " --model " + shell_quote(old) + " --out " +
                    shell_quote(tmp_->str("pred-old-run")));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find(expected), std::string::npos) << r.err;
  r = test::run_cli("align --weights " + shell_quote(weights) + " --model " + shell_quote(old) + " " +
                    shell_quote(out_ + "/data/" + rows[0].image_a) + " " +
                    shell_quote(out_ + "/data/" + rows[0].image_b));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find(expected), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(old), std::string::npos) << r.err;
}

// A damaged run folder: each damage a message naming the file and the problem, exit 1, in seconds (a fold's weights
// replaced by /dev/zero hung the start; sizes read from a record were allocated unchecked; a fold number past int
// range was truncated to fold 0; a fold listed twice counted twice).
TEST_F(DemoQuick, AlignRefusesADamagedRunNamingTheFile) {
  ASSERT_EQ(result_->exit_code, 0) << result_->err;
  const auto weights = out_ + "/pi3-small-random.safetensors";
  const auto frame = out_ + "/approach/goal.jpeg";
  struct Damage {
    const char* name;
    std::function<void(const fs::path&)> apply;
    std::vector<std::string> fragments;
  };
  const auto edit = [](const fs::path& file, const std::function<void(io::json&)>& f) {
    auto j = io::read_json_file(file.string());
    f(j);
    std::ofstream(file) << j.dump(1);
  };
  const std::vector<Damage> damages = {
      {"weights-dev-zero",
       [](const fs::path& run) {
         fs::remove(run / "fold_0" / "best.safetensors");
         fs::create_symlink("/dev/zero", run / "fold_0" / "best.safetensors");
       },
       {"fold_0/best.safetensors: not a regular file"}},
      {"fold-past-int",
       [&](const fs::path& run) { edit(run / "summary.json", [](io::json& j) { j["folds"][0]["fold"] = 1ll << 40; }); },
       {"summary.json: fold 1099511627776 is outside"}},
      {"fold-twice",
       [&](const fs::path& run) {
         edit(run / "summary.json", [](io::json& j) { j["folds"][1]["fold"] = j["folds"][0]["fold"]; });
       },
       {"summary.json: fold 0 is listed twice"}},
      {"fold-missing",
       [&](const fs::path& run) { edit(run / "summary.json", [](io::json& j) { j["folds"].erase(4); }); },
       {"summary.json: lists 4 folds, but the run has k = 5"}},
      {"hidden-huge",
       [&](const fs::path& run) {
         edit(run / "fold_0" / "config.json", [](io::json& j) { j["heads"]["hidden"] = 1000000000; });
       },
       {"fold_0/config.json heads: field \"hidden\" must be at most 16384"}},
      {"hidden-other",  // a plausible width that is not the weights file's
       [&](const fs::path& run) {
         edit(run / "fold_0" / "config.json",
              [](io::json& j) { j["heads"]["hidden"] = 2 * j["heads"]["hidden"].get<int64_t>(); });
       },
       {"fold_0/config.json: its heads", "parameters, but"}},
      {"image-size-huge",
       [&](const fs::path& run) {
         edit(run / "fold_0" / "config.json", [](io::json& j) { j["store"]["image_size"] = {98000, 98000}; });
       },
       {"field \"image_size\" must be [height, width]"}},
      {"backbone-size-text",
       [&](const fs::path& run) {
         edit(run / "fold_0" / "config.json", [](io::json& j) { j["store"]["backbone"]["size"] = "big"; });
       },
       {"backbone: field \"size\" must be an integer"}},
      {"t-range-empty",
       [&](const fs::path& run) { edit(run / "fold_0" / "config.json", [](io::json& j) { j["t_min"] = j["t_max"]; }); },
       {"fold_0/config.json: t_min", "must be below t_max"}},
  };
  for (const auto& d : damages) {
    SCOPED_TRACE(d.name);
    const fs::path run = tmp_->path() / (std::string("damaged-") + d.name);
    fs::copy(out_ + "/run", run, fs::copy_options::recursive);
    d.apply(run);
    auto r = test::run_cli("align --weights " + shell_quote(weights) + " --model " + shell_quote(run.string()) + " " +
                               shell_quote(frame) + " " + shell_quote(frame),
                           "timeout 120");
    EXPECT_EQ(r.exit_code, 1) << r.err;
    for (const auto& f : d.fragments) EXPECT_NE(r.err.find(f), std::string::npos) << f << "\n" << r.err;
    EXPECT_EQ(r.err.find("json.exception"), std::string::npos) << r.err;
  }
}

}  // namespace
}  // namespace airalign
