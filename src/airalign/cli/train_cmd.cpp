// airalign train: K-fold training of AirAlign's heads on a feature store (pipeline/train.h); the training options it
// shares with `ablate` (cli/train_flags.h).
#include <spdlog/spdlog.h>

#include <memory>
#include <variant>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/cli/train_flags.h"
#include "airalign/common/error.h"
#include "airalign/pipeline/train.h"

namespace airalign::cli {

pipeline::TrainConfig TrainFlags::resolve() const {
  pipeline::TrainConfig cfg = pipeline::resolve_train_config(config, sets);
  // Named flags last: they are what a user types to vary one run. Each given one is copied from the config the flags
  // were parsed into, typed, and checked naming the flag.
  for (const auto& [option, key] : named)
    if (option->count())
      pipeline::copy_train_field(
          flags, cfg, key,
          option->get_expected_min() == 0 ? option->get_name() : option->get_name() + " " + option->as<std::string>());
  return cfg;
}

std::shared_ptr<TrainFlags> add_train_flags(CLI::App* c, bool with_folds) {
  auto a = std::make_shared<TrainFlags>();
  TrainFlags* t = a.get();  // the callbacks live as long as the app, which holds `a` through the command's callback
  c->add_option("--config", t->config, "training config JSON (keys as in RUN/config.json; partial is fine)");
  c->add_option("--set", t->sets, "override one config key: --set key=value (repeatable; applied after --config)")
      ->expected(1)
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
  // Each named flag is bound to its field of `flags` (a default config, so --help shows TrainConfig's defaults) with
  // the field's own type.
  for (const auto& nf : pipeline::named_train_flags()) {
    const std::string key = nf.key;
    if (key == "folds" && !with_folds) continue;
    CLI::Option* o = nullptr;
    if (key == "device") {
      o = add_device_flag(c, t->flags.device);
    } else {
      std::visit(
          [&](auto* field) {
            using T = std::decay_t<decltype(*field)>;
            if constexpr (std::is_same_v<T, bool>) {
              o = c->add_flag(nf.flag, *field, nf.help)->capture_default_str();
            } else if constexpr (std::is_same_v<T, uint64_t>) {
              o = add_seed_flag(c, *field, nf.help, nf.flag);
            } else {
              o = c->add_option(nf.flag, *field, nf.help)->capture_default_str();
            }
          },
          pipeline::train_field(t->flags, key));
    }
    t->named.emplace_back(o, key);
  }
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
    const pipeline::TrainConfig cfg = flags->resolve();
    auto summary = pipeline::train_from_store(a->features, a->out, cfg);
    (void)summary;
  });
}

}  // namespace airalign::cli
