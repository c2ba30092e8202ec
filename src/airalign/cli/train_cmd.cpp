// airalign train: K-fold training of AirAlign's heads on a feature store (align/trainer.h).
#include <spdlog/spdlog.h>

#include <memory>

#include "airalign/align/config.h"
#include "airalign/align/trainer.h"
#include "airalign/cli/command.h"
#include "airalign/common/error.h"

namespace airalign::cli {
namespace {

struct TrainArgs {
  std::string features, out, config;
  std::vector<std::string> sets;
  // The named flags write into a default-constructed config, so --help shows TrainConfig's own defaults; a flag
  // given is applied as a --set (same type and range checks) after --config and --set.
  align::TrainConfig flags;
  // Parsed signed, so that a negative seed gets the config's own error (as --set seed=-3 does), not CLI11's.
  int64_t seed = static_cast<int64_t>(flags.seed);
};

}  // namespace

void setup_train(CLI::App& app) {
  auto* c = app.add_subcommand("train",
                               "Train AirAlign's heads with scene-disjoint K-fold cross-validation; keep the best "
                               "epoch of every fold. Rerun the "
                               "same command to resume an interrupted run");
  auto a = std::make_shared<TrainArgs>();
  c->add_option("--features", a->features, "feature store with labels (the --out of `airalign extract`)")->required();
  c->add_option("--out", a->out, "run folder (models, folds.json, log.csv, curves.svg, summary.json)")->required();
  c->add_option("--config", a->config, "training config JSON (keys as in RUN/config.json; partial is fine)");
  c->add_option("--set", a->sets, "override one config key: --set key=value (repeatable; applied after --config)")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  auto& f = a->flags;
  auto* o_folds = c->add_option("--folds", f.folds, "K, number of scene-disjoint folds")->capture_default_str();
  auto* o_epochs = c->add_option("--epochs", f.epochs, "epochs per fold")->capture_default_str();
  auto* o_lr = c->add_option("--lr", f.lr, "AdamW learning rate")->capture_default_str();
  auto* o_batch = c->add_option("--batch", f.batch, "batch size")->capture_default_str();
  auto* o_seed =
      c->add_option("--seed", a->seed, "seed of folds, initialisation and batch order")->capture_default_str();
  auto* o_device = c->add_option("--device", f.device, "cpu | cuda[:N]")->capture_default_str();
  auto* o_hidden = c->add_option("--hidden", f.heads.hidden, "hidden width h of both heads")->capture_default_str();
  auto* o_fold_batched = c->add_flag("--fold-batched", f.fold_batched,
                                     "train the K folds as one batched model (same results within float rounding; "
                                     "config key fold_batched)")
                             ->capture_default_str();
  c->callback([=] {
    const auto& flags = a->flags;
    align::TrainConfig cfg;
    if (!a->config.empty()) cfg = align::read_train_config(a->config);
    for (const auto& s : a->sets) cfg.set(s);
    // Named flags last: they are what a user types to vary one run.
    if (o_folds->count()) cfg.set("folds=" + std::to_string(flags.folds));
    if (o_epochs->count()) cfg.set("epochs=" + std::to_string(flags.epochs));
    if (o_lr->count()) cfg.set(fmt::format("lr={:.17g}", flags.lr));
    if (o_batch->count()) cfg.set("batch=" + std::to_string(flags.batch));
    if (o_seed->count()) cfg.set("seed=" + std::to_string(a->seed));
    if (o_device->count()) cfg.set("device=" + flags.device);
    if (o_hidden->count()) cfg.set("hidden=" + std::to_string(flags.heads.hidden));
    if (o_fold_batched->count()) cfg.set(std::string("fold_batched=") + (flags.fold_batched ? "true" : "false"));
    cfg.validate("training config");
    auto summary = align::train_from_store(a->features, a->out, cfg);
    (void)summary;
  });
}

}  // namespace airalign::cli
