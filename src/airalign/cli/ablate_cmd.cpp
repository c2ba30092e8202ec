// airalign ablate: the paper's ablation table in one command (pipeline/ablation.h, docs/ablation.md).
#include <iostream>
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/train_flags.h"
#include "airalign/pipeline/ablation.h"

namespace airalign::cli {

void setup_ablate(CLI::App& app) {
  auto* c = app.add_subcommand(
      "ablate",
      "Train the paper's ablation rows (main, 3 and 7 folds, without each relative loss, other head inputs) on one "
      "store, score them, and write the table against the main row and the paper's values. Rerun the same command "
      "to resume");
  auto o = std::make_shared<pipeline::AblationOptions>();
  c->add_option("--features", o->features, "labelled training feature store (the --out of `airalign extract`)")
      ->required();
  c->add_option("--out", o->out, "ablation folder: one training run per row and seed, ablation.md/.json/.html/.svg")
      ->required();
  c->add_option("--test", o->test,
                "feature store of a test split to score the rows on (default: their cross-validated held-out "
                "predictions)");
  c->add_option("--truth", o->truth,
                "labels of the --test split when its store has none (result.txt, predictions.csv or a labelled "
                "store)");
  c->add_option("--rows", o->rows,
                "rows to run, comma-separated (default: all; main always runs): " + pipeline::ablation_row_names())
      ->delimiter(',');
  c->add_option("--seeds", o->seeds, "seeds per row (--seed, --seed + 1, ...): mean ± sd over them")
      ->capture_default_str();
  auto flags = add_train_flags(c, false);
  c->callback([o, flags] {
    o->base = flags->resolve();
    auto res = pipeline::run_ablation(*o);
    std::cout << res.markdown << "\nTable: " << o->out << "/ablation.md (also .json, .html, .svg)\n";
  });
}

}  // namespace airalign::cli
