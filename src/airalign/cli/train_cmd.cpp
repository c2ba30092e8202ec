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
  int64_t folds = 0, epochs = 0, batch = 0, hidden = 0, seed = 0;
  double lr = 0;
  std::string device;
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
  auto* o_folds = c->add_option("--folds", a->folds, "K, number of scene-disjoint folds (default 5)");
  auto* o_epochs = c->add_option("--epochs", a->epochs, "epochs per fold (default 550)");
  auto* o_lr = c->add_option("--lr", a->lr, "AdamW learning rate (default 2e-3)");
  auto* o_batch = c->add_option("--batch", a->batch, "batch size (default 2048)");
  auto* o_seed = c->add_option("--seed", a->seed, "seed of folds, initialisation and batch order (default 0)");
  auto* o_device = c->add_option("--device", a->device, "cpu | cuda[:N] (default cpu)");
  auto* o_hidden = c->add_option("--hidden", a->hidden, "hidden width h of both heads (default 1024)");
  c->callback([=] {
    align::TrainConfig cfg;
    if (!a->config.empty()) cfg = align::read_train_config(a->config);
    for (const auto& s : a->sets) cfg.set(s);
    // Named flags last: they are what a user types to vary one run.
    if (o_folds->count()) cfg.set("folds=" + std::to_string(a->folds));
    if (o_epochs->count()) cfg.set("epochs=" + std::to_string(a->epochs));
    if (o_lr->count()) cfg.set(fmt::format("lr={:.17g}", a->lr));
    if (o_batch->count()) cfg.set("batch=" + std::to_string(a->batch));
    if (o_seed->count()) cfg.set("seed=" + std::to_string(a->seed));
    if (o_device->count()) cfg.set("device=" + a->device);
    if (o_hidden->count()) cfg.set("hidden=" + std::to_string(a->hidden));
    cfg.validate("training config");
    auto summary = align::train_from_store(a->features, a->out, cfg);
    (void)summary;
  });
}

}  // namespace airalign::cli
