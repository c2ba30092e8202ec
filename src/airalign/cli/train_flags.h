// The training options shared by `airalign train` and `airalign ablate`, declared once (defined in
// cli/train_cmd.cpp): --config, --set and the named flags for the keys users vary most. The named flags write into
// a default-constructed config through the config's field table (pipeline::train_field, align/config.h), so each has
// its field's type and --help shows TrainConfig's own defaults; resolve() applies the config file, then the --set
// overrides, then each named flag given (its typed value copied into its key, checked naming the flag).
#pragma once

#include <CLI/CLI.hpp>

#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "airalign/pipeline/train.h"

namespace airalign::cli {

struct TrainFlags {
  std::string config;
  std::vector<std::string> sets;
  pipeline::TrainConfig flags;  // what the named flags are parsed into, each into its own typed field
  // Each named flag and its config key (pipeline::named_train_flags).
  std::vector<std::pair<CLI::Option*, std::string>> named;

  pipeline::TrainConfig resolve() const;
};

// Adds the options to `c`. Without `with_folds` there is no --folds (`ablate`: its rows set the folds).
std::shared_ptr<TrainFlags> add_train_flags(CLI::App* c, bool with_folds);

}  // namespace airalign::cli
