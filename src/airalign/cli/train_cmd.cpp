// airalign train: K-fold training of AirAlign's heads on a feature store (pipeline/train.h); the training options it
// shares with `ablate` (cli/train_flags.h).
#include <spdlog/spdlog.h>

#include <memory>

#include "airalign/align/config.h"
#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/cli/train_flags.h"
#include "airalign/common/error.h"
#include "airalign/pipeline/train.h"

namespace airalign::cli {

align::TrainConfig TrainFlags::resolve() const {
  align::TrainConfig cfg;
  if (!config.empty()) cfg = align::read_train_config(config);
  for (const auto& s : sets) cfg.set(s);
  // Named flags last: they are what a user types to vary one run.
  align::TrainOverrides given;
  for (const auto& [option, fill] : named)
    if (option->count()) fill(given);
  given.apply_to(cfg);
  return cfg;
}

std::shared_ptr<TrainFlags> add_train_flags(CLI::App* c, bool with_folds) {
  auto a = std::make_shared<TrainFlags>();
  TrainFlags* t = a.get();  // the callbacks live as long as the app, which holds `a` through the command's callback
  c->add_option("--config", t->config, "training config JSON (keys as in RUN/config.json; partial is fine)");
  c->add_option("--set", t->sets, "override one config key: --set key=value (repeatable; applied after --config)")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  auto& f = t->flags;
  auto add = [&](CLI::Option* o, std::function<void(align::TrainOverrides&)> fill) {
    t->named.emplace_back(o, std::move(fill));
  };
  if (with_folds)
    add(c->add_option("--folds", f.folds, "K, number of scene-disjoint folds")->capture_default_str(),
        [t](align::TrainOverrides& g) { g.folds = t->flags.folds; });
  add(c->add_option("--epochs", f.epochs, "epochs per fold")->capture_default_str(),
      [t](align::TrainOverrides& g) { g.epochs = t->flags.epochs; });
  add(c->add_option("--lr", f.lr, "AdamW learning rate")->capture_default_str(),
      [t](align::TrainOverrides& g) { g.lr = t->flags.lr; });
  add(c->add_option("--batch", f.batch, "batch size")->capture_default_str(),
      [t](align::TrainOverrides& g) { g.batch = t->flags.batch; });
  add(c->add_option("--seed", t->seed, "seed of folds, initialisation and batch order")->capture_default_str(),
      [t](align::TrainOverrides& g) { g.seed = t->seed; });
  add(add_device_flag(c, f.device), [t](align::TrainOverrides& g) { g.device = t->flags.device; });
  add(c->add_option("--hidden", f.heads.hidden, "hidden width h of both heads")->capture_default_str(),
      [t](align::TrainOverrides& g) { g.hidden = t->flags.heads.hidden; });
  add(c->add_flag("--fold-batched", f.fold_batched,
                  "train the K folds as one batched model (same results within float rounding; config key "
                  "fold_batched)")
          ->capture_default_str(),
      [t](align::TrainOverrides& g) { g.fold_batched = t->flags.fold_batched; });
  return a;
}

namespace {

struct TrainArgs {
  std::string features, out;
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
  auto flags = add_train_flags(c, true);
  c->callback([a, flags] {
    align::TrainConfig cfg = flags->resolve();
    cfg.validate("training config");
    auto summary = pipeline::train_from_store(a->features, a->out, cfg);
    (void)summary;
  });
}

}  // namespace airalign::cli
