// The README's main command in its quick form (what the test suite runs), and `align` agreeing with
// extract + predict on the pairs of a store.
#include <gtest/gtest.h>
#include <torch/cuda.h>

#include <filesystem>
#include <fstream>

#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/features/store.h"
#include "airalign/io/json.h"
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
                    shell_quote(out_ + "/data/" + rows[0].image_a) + " " + shell_quote(out_ + "/data/" + rows[0].image_b));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find(expected), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(old), std::string::npos) << r.err;
}

}  // namespace
}  // namespace airalign
