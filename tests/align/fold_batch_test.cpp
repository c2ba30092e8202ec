// Fold-batched training (`fold_batched = true`, align/fold_batch_training.h) against the rounds run one after
// another: the same best epoch per fold, the same held-out scores and losses every epoch and the same weights within
// float tolerance, on folds of different sizes whose batches are ragged; a killed fold-batched run resumes to the
// same result bit for bit; a run is not resumed with the other setting.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "airalign/align/fold_training.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "synthetic_store.h"
#include "test_util.h"
#include "train_runs.h"

namespace airalign::align {
namespace {

namespace fs = std::filesystem;

// The compared runs use one thread each (see train_test.cpp); a user's setting is kept.
const bool kOneThread = [] { return setenv("AIRALIGN_THREADS", "1", 0) == 0; }();

// 4 scenes in 3 folds: one fold holds two scenes, so the rounds train on about 120 and 180 rows, and the dropped
// pairs make the counts uneven: with batch 32 no fold's last batch is full and the folds differ in batch count.
test::SynthOptions imbalanced_opts() {
  test::SynthOptions o = small_opts();
  o.pairs_per_scene = 61;
  o.drop = {3, 70, 71, 140, 141, 142, 200};
  return o;
}

std::string train_args(const std::string& lr = "3e-3") {
  return "--folds 3 --epochs 6 --batch 32 --hidden 16 --lr " + lr +
         " --seed 3 --set standardize=true --set schedule=cosine --set lr_min=1e-4";
}
const std::string kArgs = train_args();

// Relative tolerance on every per-epoch number of log.csv (losses and held-out metrics, 9 significant digits
// there); and on the tensors of the checkpoints after 6 epochs (weights, AdamW moments, the selected model): the
// largest difference relative to the largest magnitude of the tensor.
constexpr double kLogRelTol = 1e-5;
constexpr double kTensorRelTol = 1e-5;
// The AdamW moments follow the gradients, whose smallest entries carry the largest relative rounding.
constexpr double kAdamRelTol = 1e-4;

// The largest relative difference of the numeric columns of two log.csv files (identical otherwise: same rows,
// same fold and epoch columns), the seconds column left out.
double log_difference(const std::string& a, const std::string& b) {
  auto la = csv(a), lb = csv(b);
  EXPECT_EQ(la.size(), lb.size());
  if (la.size() != lb.size() || la.empty()) return INFINITY;
  EXPECT_EQ(la[0], lb[0]);
  double worst = 0;
  for (size_t i = 1; i < la.size(); ++i)
    for (size_t c = 0; c + 1 < la[0].size(); ++c) {  // the last column is the seconds
      const auto& name = la[0][c];
      if (name == "fold" || name == "epoch" || name == "best_epoch" || name.rfind("val_skipped", 0) == 0) {
        EXPECT_EQ(la[i][c], lb[i][c]) << name << " row " << i;
        continue;
      }
      const double x = std::stod(la[i][c]), y = std::stod(lb[i][c]);
      worst = std::max(worst, std::abs(x - y) / std::max(std::abs(x), 1e-6));
    }
  return worst;
}

// The largest difference of the tensors of two safetensors files with the same names and shapes, relative to the
// largest magnitude in the tensor (`prefix`: only the tensors whose name starts with it).
double tensor_difference(const std::string& a, const std::string& b, const std::string& prefix = "") {
  auto fa = io::SafetensorsFile::open(a), fb = io::SafetensorsFile::open(b);
  double worst = 0;
  size_t n = 0;
  for (const auto& e : fa->tensors()) {
    if (e.name.rfind(prefix, 0) != 0) continue;
    auto x = io::tensor(*fa, e.name).to(at::kDouble), y = io::tensor(*fb, e.name).to(at::kDouble);
    EXPECT_EQ(x.sizes(), y.sizes()) << e.name;
    const double scale = std::max(x.abs().max().item<double>(), 1e-30);
    worst = std::max(worst, (x - y).abs().max().item<double>() / scale);
    ++n;
  }
  EXPECT_GT(n, 0u) << a << " holds no tensor named " << prefix << "*";
  return worst;
}

struct Differences {
  double log = 0, last_model = 0, last_adam = 0, best = 0;
};

// How far run b is from run a (K = 3 folds); the best epochs must agree.
Differences compare_runs(const std::string& a, const std::string& b, bool same_best_epochs = true) {
  Differences d;
  d.log = log_difference(a + "/log.csv", b + "/log.csv");
  auto sa = io::read_json_file(a + "/summary.json"), sb = io::read_json_file(b + "/summary.json");
  for (int k = 0; k < 3; ++k) {
    const auto dir = "/fold_" + std::to_string(k);
    if (same_best_epochs) {
      EXPECT_EQ(sa["folds"][k]["best_epoch"], sb["folds"][k]["best_epoch"]) << "fold " << k;
    }
    d.last_model = std::max(d.last_model,
                            tensor_difference(a + dir + "/last.safetensors", b + dir + "/last.safetensors", "model."));
    d.last_adam =
        std::max(d.last_adam, tensor_difference(a + dir + "/last.safetensors", b + dir + "/last.safetensors", "adam."));
    d.best = std::max(d.best, tensor_difference(a + dir + "/best.safetensors", b + dir + "/best.safetensors"));
  }
  return d;
}

class FoldBatched : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new test::TempDir();
    store_ = tmp_->str("store");
    test::write_synth_store(store_, imbalanced_opts());
    auto r = test::run_cli(train_cmd(store_, tmp_->str("sequential"), kArgs));
    ASSERT_EQ(r.exit_code, 0) << r.err;
    r = test::run_cli(train_cmd(store_, tmp_->str("batched"), kArgs + " --fold-batched"));
    ASSERT_EQ(r.exit_code, 0) << r.err;
    batched_err_ = r.err;
  }
  static void TearDownTestSuite() { delete tmp_; }
  static test::TempDir* tmp_;
  static std::string store_, batched_err_;
};
test::TempDir* FoldBatched::tmp_ = nullptr;
std::string FoldBatched::store_, FoldBatched::batched_err_;

TEST_F(FoldBatched, SameResultsAsTheFoldsOneAfterAnother) {
  const auto seq = tmp_->str("sequential"), bat = tmp_->str("batched");
  // the batched run is one: its config says so, and it is another run than the sequential one
  EXPECT_EQ(io::read_json_file(bat + "/config.json")["fold_batched"], true);
  EXPECT_EQ(io::read_json_file(seq + "/config.json")["fold_batched"], false);
  EXPECT_NE(io::read_json_file(bat + "/run.json")["identity"], io::read_json_file(seq + "/run.json")["identity"]);
  EXPECT_NE(batched_err_.find("fold-batched"), std::string::npos) << batched_err_;
  // the folds really are ragged: different batch counts, no full last batch
  auto folds = io::read_json_file(seq + "/folds.json");
  std::vector<int64_t> n_train;
  int64_t total = 0;
  for (const auto& f : folds["folds"]) total += f["rows"].get<int64_t>();
  for (const auto& f : folds["folds"]) n_train.push_back(total - f["rows"].get<int64_t>());
  std::sort(n_train.begin(), n_train.end());
  EXPECT_NE((n_train.front() + 31) / 32, (n_train.back() + 31) / 32) << total;
  for (auto n : n_train) EXPECT_NE(n % 32, 0) << n;

  const auto d = compare_runs(seq, bat);
  std::printf(
      "fold-batched vs sequential: log.csv worst relative difference %.3g, last weights %.3g, AdamW moments "
      "%.3g, best weights %.3g (relative to each tensor's largest magnitude)\n",
      d.log, d.last_model, d.last_adam, d.best);
  EXPECT_LT(d.log, kLogRelTol);
  EXPECT_LT(d.last_model, kTensorRelTol);
  EXPECT_LT(d.best, kTensorRelTol);
  EXPECT_LT(d.last_adam, kAdamRelTol);
  // The same AdamW step counts (a fold with no batch left took no step): every fold stepped once per batch.
  for (int k = 0; k < 3; ++k) {
    auto ms = io::SafetensorsFile::open(seq + "/fold_" + std::to_string(k) + "/last.safetensors")->metadata();
    auto mb = io::SafetensorsFile::open(bat + "/fold_" + std::to_string(k) + "/last.safetensors")->metadata();
    EXPECT_EQ(ms.at("adam_steps"), mb.at("adam_steps")) << k;
    EXPECT_EQ(ms.at("best_epoch"), mb.at("best_epoch")) << k;
  }
}

TEST_F(FoldBatched, TheToleranceSeparatesARealDifference) {
  // The comparison can fail: a learning rate 1% off, trained the sequential way, is far outside the tolerances.
  const auto off = tmp_->str("lr_off");
  auto r = test::run_cli(train_cmd(store_, off, train_args("3.03e-3")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto d = compare_runs(tmp_->str("sequential"), off, /*same_best_epochs=*/false);
  std::printf("lr 1%% off vs sequential: log.csv %.3g, last weights %.3g, best weights %.3g\n", d.log, d.last_model,
              d.best);
  EXPECT_GT(d.log, 100 * kLogRelTol);
  EXPECT_GT(d.last_model, 100 * kTensorRelTol);
  EXPECT_GT(d.best, 100 * kTensorRelTol);
}

TEST_F(FoldBatched, KilledRunsResumeToTheSameResultBitForBit) {
  const auto ref = read_run(tmp_->str("batched"));
  // fold:epoch:point (align/crash_hook.h); 1:3:checkpoint and 2:4:eval leave the folds at different epochs
  for (const char* at : {"0:1:batch", "1:3:checkpoint", "2:4:eval", "0:6:checkpoint", "1:6:finalize"}) {
    auto run = tmp_->str(std::string("crash_") + at);
    setenv("AIRALIGN_TRAIN_CRASH", at, 1);
    auto r = test::run_cli(train_cmd(store_, run, kArgs + " --fold-batched"));
    unsetenv("AIRALIGN_TRAIN_CRASH");
    ASSERT_NE(r.exit_code, 0) << at << " did not crash";
    EXPECT_FALSE(fs::exists(run + "/summary.json")) << at;
    r = test::run_cli(train_cmd(store_, run, kArgs + " --set fold_batched=true"));
    ASSERT_EQ(r.exit_code, 0) << at << ": " << r.err;
    EXPECT_NE(r.err.find("resuming"), std::string::npos) << at << ": " << r.err;
    expect_same_run(ref, read_run(run), at);
  }
}

TEST_F(FoldBatched, ARunIsNotResumedWithTheOtherSetting) {
  for (bool batched_first : {false, true}) {
    auto run = tmp_->str(batched_first ? "switch_from_batched" : "switch_from_sequential");
    const std::string first = batched_first ? " --fold-batched" : "", second = batched_first ? "" : " --fold-batched";
    setenv("AIRALIGN_TRAIN_CRASH", "1:2:checkpoint", 1);
    auto r = test::run_cli(train_cmd(store_, run, kArgs + first));
    unsetenv("AIRALIGN_TRAIN_CRASH");
    ASSERT_NE(r.exit_code, 0);
    r = test::run_cli(train_cmd(store_, run, kArgs + second));
    EXPECT_NE(r.exit_code, 0) << batched_first;
    EXPECT_NE(r.err.find("fold_batched"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("other settings"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(run + "/summary.json"));
  }
}

// Features too large for the GPU stay in host memory and each batch is gathered there: the same numbers as the
// resident table's batches, in the dtype asked for, on the training device.
TEST(FeaturePlacement, BatchesFromHostMemoryEqualTheResidentOnes) {
  EXPECT_TRUE(features_fit(7, 10));
  EXPECT_FALSE(features_fit(8, 10));
  EXPECT_TRUE(features_fit(12500000000LL, 80000000000LL));  // the f16 PairUAV train features on an 80 GB GPU
  EXPECT_FALSE(features_fit(12500000000LL, 16000000000LL));
  const auto dev = test::device();
  auto cam = at::randn({50, 6}).to(at::kHalf), pts = at::randn({50, 10}).to(at::kHalf);
  RunData resident, host;
  resident.device = host.device = dev;
  resident.f_cam = cam.to(dev);
  resident.f_pts = pts.to(dev);
  host.f_cam = cam;
  host.f_pts = pts;
  host.resident = false;
  auto rows = at::tensor(std::vector<int64_t>{3, 1, 4, 1, 5, 9, 2, 6, 49, 0}, at::kLong).to(dev);
  for (auto dt : {at::kFloat, at::kDouble}) {
    auto [rc, rp] = gather_features(resident, rows, dt);
    auto [hc, hp] = gather_features(host, rows, dt);
    EXPECT_EQ(hc.device(), dev);
    EXPECT_EQ(hc.scalar_type(), dt);
    EXPECT_EQ(hc.sizes(), (at::IntArrayRef{10, 6}));
    EXPECT_TRUE(at::equal(hc, rc));
    EXPECT_TRUE(at::equal(hp, rp));
    EXPECT_TRUE(at::equal(hc[4].cpu(), cam[5].to(dt)));
  }
}

}  // namespace
}  // namespace airalign::align
