// Training config: the paper's defaults, strict keys, overrides.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <limits>
#include <string>

#include "airalign/align/config.h"
#include "airalign/align/heads.h"
#include "airalign/align/losses.h"
#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "test_util.h"

namespace airalign::align {
namespace {

using test::error_of;

TEST(TrainConfig, DefaultsAreThePapers) {
  TrainConfig c;  // docs/method.md §3–§5
  EXPECT_EQ(c.folds, 5);
  EXPECT_EQ(c.epochs, 550);
  EXPECT_EQ(c.batch, 2048);
  EXPECT_DOUBLE_EQ(c.lr, 2e-3);
  EXPECT_DOUBLE_EQ(c.weight_decay, 0.01);
  EXPECT_EQ(c.schedule, "constant");
  EXPECT_EQ(c.heads.hidden, 1024);
  EXPECT_EQ(c.heads.activation, "gelu");
  EXPECT_DOUBLE_EQ(c.loss.eps, 1e-6);
  EXPECT_DOUBLE_EQ(c.loss.lambda_ang, 0.4);
  EXPECT_DOUBLE_EQ(c.loss.lambda_dist, 0.6);
  EXPECT_DOUBLE_EQ(c.loss.t_min, -132);
  EXPECT_DOUBLE_EQ(c.loss.t_max, 132);
  EXPECT_DOUBLE_EQ(c.loss.smooth_l1_beta, 1.0);
  EXPECT_TRUE(c.loss.rel_ang_loss);
  EXPECT_TRUE(c.loss.rel_dist_loss);
  EXPECT_EQ(c.heads.heading_input, "cam");
  EXPECT_EQ(c.heads.translation_input, "cam+pts");
  EXPECT_EQ(c.selection_rule, "default");
  EXPECT_NO_THROW(c.validate("defaults"));
}

TEST(TrainConfig, RoundTripsThroughJsonWithEveryKey) {
  TrainConfig c;
  c.folds = 7;
  c.lr = 1e-4;
  c.heads.heading_input = "cam+pts";
  c.loss.rel_dist_loss = false;
  c.seed = 99;
  auto j = c.to_json();
  EXPECT_EQ(j.size(), train_config_keys().size());
  auto d = TrainConfig::from_json(j, "x");
  EXPECT_EQ(d.to_json(), j);
  // a seed of 2^63 or more (--seed takes any uint64) reads back from the RUN/config.json it was written to, through
  // the file's text as a resume or a --config reads it
  for (uint64_t seed : {uint64_t{1} << 63, std::numeric_limits<uint64_t>::max()}) {
    c.seed = seed;
    EXPECT_EQ(TrainConfig::from_json(nlohmann::json::parse(c.to_json().dump()), "x").seed, seed);
    TrainConfig e;
    e.set("seed=" + std::to_string(seed));
    EXPECT_EQ(e.seed, seed);
  }
}

TEST(TrainConfig, UnknownKeyIsAnErrorNamingIt) {
  auto msg = error_of([] { TrainConfig::from_json(nlohmann::json{{"lr", 1e-3}, {"learning_rate", 1}}, "c.json"); });
  EXPECT_NE(msg.find("c.json"), std::string::npos) << msg;
  EXPECT_NE(msg.find("unknown key \"learning_rate\""), std::string::npos) << msg;
  TrainConfig c;
  EXPECT_THROW(c.set("hiden=12"), UsageError);
}

TEST(TrainConfig, WrongTypesAndRangesAreErrors) {
  using nlohmann::json;
  for (const auto& [j, key] : std::vector<std::pair<json, std::string>>{
           {{{"folds", 1}}, "folds"},
           {{{"folds", "five"}}, "folds"},
           {{{"lr", -1.0}}, "lr"},
           {{{"hidden", 0}}, "hidden"},
           {{{"t_min", 10.0}, {"t_max", 10.0}}, "t_max"},
           {{{"activation", "tanh"}}, "activation"},
           {{{"heading_input", "pts"}}, "heading_input"},
           {{{"translation_input", "both"}}, "translation_input"},
           {{{"selection_rule", "mine"}}, "selection_rule"},
           {{{"schedule", "step"}}, "schedule"},
           {{{"rel_ang_loss", 1}}, "rel_ang_loss"},
           {{{"seed", -3}}, "seed"},
           // Bounds far above any run: a typo is a message, not a 40 GB allocation or 10^12 epochs of bookkeeping.
           {{{"hidden", 1000000000}}, "hidden"},
           {{{"epochs", 1000000000000}}, "epochs"},
           {{{"batch", int64_t{1} << 40}}, "batch"},
           {{{"folds", 5000}}, "folds"},
       }) {
    auto msg = error_of([&j = j] { TrainConfig::from_json(j, "cfg"); });  // C++17: no capture of a binding
    EXPECT_NE(msg.find("cfg: field \"" + key + "\" must be "), std::string::npos) << j.dump() << " -> " << msg;
  }
  EXPECT_THROW(TrainConfig::from_json(nlohmann::json::array(), "cfg"), Error);
  // A device spelling the machine cannot parse names the file (it was a usage error naming nothing, exit 2).
  const auto msg = error_of([] { TrainConfig::from_json({{"device", "gpu"}}, "cfg"); });
  EXPECT_NE(msg.find("cfg: field \"device\" \"gpu\": expected cpu, cuda or cuda:N"), std::string::npos) << msg;
}

TEST(TrainConfig, SetParsesValuesByTheKeysType) {
  TrainConfig c;
  c.set("lr=5e-4");
  c.set("folds=3");
  c.set("rel_ang_loss=false");
  c.set("translation_input=pts");
  c.set("device=cuda:1");
  EXPECT_DOUBLE_EQ(c.lr, 5e-4);
  EXPECT_EQ(c.folds, 3);
  EXPECT_FALSE(c.loss.rel_ang_loss);
  EXPECT_EQ(c.heads.translation_input, "pts");
  EXPECT_EQ(c.device, "cuda:1");
  EXPECT_THROW(c.set("lr=fast"), Error);
  EXPECT_THROW(c.set("folds=2.5"), Error);
  EXPECT_THROW(c.set("noequals"), Error);
  EXPECT_DOUBLE_EQ(c.lr, 5e-4);  // a failed set leaves the config unchanged
}

// The named flags and the public train() reach their keys through the field table, typed: every named key is a
// field of its own type, a copied value arrives bit for bit (no text in between), and one out of range is refused
// naming what gave it.
TEST(TrainConfig, NamedKeysAreCopiedTypedThroughTheFieldTable) {
  for (const auto& nf : named_train_flags()) {
    SCOPED_TRACE(nf.key);
    TrainConfig c;
    EXPECT_NO_THROW(train_field(c, nf.key));
    EXPECT_EQ(
        std::string(nf.flag), "--" + [&] {
          std::string k = nf.key;
          std::replace(k.begin(), k.end(), '_', '-');
          return k;
        }());
  }
  TrainConfig from, to;
  from.lr = 0.1 + 0.2;  // 0.30000000000000004: a text form with too few digits would not give it back
  copy_train_field(from, to, "lr", "--lr x");
  EXPECT_EQ(to.lr, from.lr);
  EXPECT_EQ(to.epochs, TrainConfig{}.epochs);  // only that key
  from.heads.hidden = 0;
  test::expect_error([&] { copy_train_field(from, to, "hidden", "--hidden 0"); },
                     "--hidden 0: field \"hidden\" must be at least 1");
  EXPECT_THROW(train_field(to, "hiden"), UsageError);

  TrainOverrides o;
  o.seed = 18446744073709551615ull;  // every unsigned value is a seed
  o.lr = from.lr;
  o.device = "cuda:1";
  TrainConfig c;
  o.apply_to(c);
  EXPECT_EQ(c.seed, 18446744073709551615ull);
  EXPECT_EQ(c.lr, from.lr);
  EXPECT_EQ(c.device, "cuda:1");
  o = {};
  o.folds = 1;
  test::expect_error([&] { o.apply_to(c); }, "folds 1: field \"folds\" must be at least 2");
}

TEST(TrainConfig, PartialFileKeepsDefaults) {
  test::TempDir tmp;
  auto p = tmp.str("c.json");
  std::ofstream(p) << R"({"epochs": 12, "standardize": true})";
  auto c = read_train_config(p);
  EXPECT_EQ(c.epochs, 12);
  EXPECT_TRUE(c.heads.standardize);
  EXPECT_EQ(c.batch, 2048);
  std::ofstream(p) << R"({"epochs": 12, "epochs": 13})";
  EXPECT_THROW(read_train_config(p), Error);  // strict JSON: duplicate key
}

TEST(TrainConfig, HeadsSpecAndLossConfigTakeTheirSettingsFromTheConfig) {
  // The defaults are TrainConfig's: a default HeadsSpec or LossConfig is the default config's group.
  const TrainConfig d;
  HeadsSpec hs;
  hs.cam_dim = 6;
  hs.pts_dim = 10;
  EXPECT_EQ(hs.to_json(), HeadsSpec::from(d, 6, 10).to_json());
  EXPECT_EQ(hs.hidden, d.heads.hidden);
  const LossConfig lc;
  EXPECT_DOUBLE_EQ(lc.lambda_ang, d.loss.lambda_ang);
  EXPECT_DOUBLE_EQ(lc.smooth_l1_beta, d.loss.smooth_l1_beta);
  // The flat keys land in the groups, and the specs follow them.
  TrainConfig c;
  for (const char* kv : {"hidden=7", "activation=silu", "standardize=true", "translation_input=pts",
                         "smooth_l1_beta=0.25", "rel_dist_loss=false", "t_max=100", "eps=0.5"})
    c.set(kv);
  auto h = HeadsSpec::from(c, 6, 10);
  EXPECT_EQ(h.hidden, 7);
  EXPECT_EQ(h.activation, "silu");
  EXPECT_TRUE(h.standardize);
  EXPECT_EQ(h.translation_in(), 10);
  auto l = LossConfig::from(c);
  EXPECT_DOUBLE_EQ(l.smooth_l1_beta, 0.25);
  EXPECT_FALSE(l.rel_dist_loss);
  EXPECT_TRUE(l.rel_ang_loss);
  EXPECT_DOUBLE_EQ(l.t_max, 100);
  EXPECT_DOUBLE_EQ(l.eps, 0.5);
  EXPECT_EQ(c.to_json()["hidden"], 7);  // and the JSON stays flat
  EXPECT_FALSE(c.to_json().contains("heads"));
}

TEST(TrainConfig, IdentityHoldsTheDeviceKindAndEvalBatch) {
  TrainConfig a, b;
  b.device = "cuda";
  EXPECT_NE(a.identity_json(), b.identity_json());  // other kernels: a CPU run does not resume on a GPU
  TrainConfig c = b;
  c.device = "cuda:1";
  EXPECT_EQ(b.identity_json(), c.identity_json());  // which GPU does not matter
  c.eval_batch = 7;
  EXPECT_NE(b.identity_json(), c.identity_json());  // other summation order of the held-out scores
  b.lr = 1e-3;
  EXPECT_NE(a.identity_json(), b.identity_json());
}

TEST(TrainConfig, FoldBatchedIsPartOfTheIdentityAndLeftOutAtItsDefault) {
  TrainConfig a, b;
  EXPECT_FALSE(a.fold_batched);
  EXPECT_TRUE(a.to_json().contains("fold_batched"));         // config.json names it
  EXPECT_FALSE(a.identity_json().contains("fold_batched"));  // runs made before the key keep their identity
  b.set("fold_batched=true");
  EXPECT_TRUE(b.fold_batched);
  EXPECT_NE(a.identity_json(), b.identity_json());  // other kernels and summation orders: another run
  EXPECT_EQ(b.identity_json()["fold_batched"], true);
  EXPECT_THROW(b.set("fold_batched=2"), Error);
}

}  // namespace
}  // namespace airalign::align
