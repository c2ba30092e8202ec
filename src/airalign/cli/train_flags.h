// The training options shared by `airalign train` and `airalign ablate`, declared once (defined in
// cli/train_cmd.cpp): --config, --set and the named flags for the keys users vary most. The named flags write into
// a default-constructed config, so --help shows TrainConfig's own defaults; resolve() applies the config file, then
// the --set overrides, then each named flag given (as a --set, with the same type and range checks).
#pragma once

#include <CLI/CLI.hpp>

#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "airalign/align/config.h"

namespace airalign::cli {

struct TrainFlags {
  std::string config;
  std::vector<std::string> sets;
  align::TrainConfig flags;
  // Parsed signed, so that a negative seed gets the config's own error (as --set seed=-3 does), not CLI11's.
  int64_t seed = static_cast<int64_t>(flags.seed);
  // Each named flag and how it fills align::TrainOverrides when given (the overrides apply as --set does).
  std::vector<std::pair<CLI::Option*, std::function<void(align::TrainOverrides&)>>> named;

  align::TrainConfig resolve() const;
};

// Adds the options to `c`. Without `with_folds` there is no --folds (`ablate`: its rows set the folds).
std::shared_ptr<TrainFlags> add_train_flags(CLI::App* c, bool with_folds);

}  // namespace airalign::cli
