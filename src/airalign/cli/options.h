// The flags several commands share, each declared here once with one help text: --device, --dtype (π³'s compute
// dtype), --resize, --weights, --config (π³'s), --model, --verify-weights, --threads. Choices are parsed once, as
// the command line is read, into the typed fields of the command's options struct (airalign/types.h): a bad value
// is a usage error (exit 2) naming it, before anything runs. Ranges and combinations are checked by the
// controller's validate().
#pragma once

#include <CLI/CLI.hpp>

#include <optional>
#include <string>

#include "airalign/types.h"

namespace airalign::cli {

// A flag whose text is parsed into `value` by `parse` (which throws a UsageError naming a bad value); the help shows
// the current value, printed by `print`, as the default.
template <class T, class Parse, class Print>
CLI::Option* add_typed_flag(CLI::App* c, const std::string& name, T& value, Parse parse, Print print,
                            const std::string& help) {
  return c
      ->add_option_function<std::string>(
          name, [&value, parse](const std::string& text) { value = parse(text); }, help)
      ->default_str(print(value));
}

CLI::Option* add_device_flag(CLI::App* c, Device& device);
// A device kept as its text (a training config records it so): checked as above, stored in its canonical form.
CLI::Option* add_device_flag(CLI::App* c, std::string& device);
CLI::Option* add_dtype_flag(CLI::App* c, ComputeDtype& dtype);
// For commands on the features of a training store (align, follow): unset means that store's dtype.
CLI::Option* add_dtype_flag(CLI::App* c, std::optional<ComputeDtype>& dtype);
CLI::Option* add_resize_flag(CLI::App* c, Resize& resize);
CLI::Option* add_weights_flag(CLI::App* c, std::string& weights);
CLI::Option* add_pi3_config_flag(CLI::App* c, std::string& config);
CLI::Option* add_model_flag(CLI::App* c, std::string& model);
CLI::Option* add_verify_weights_flag(CLI::App* c, bool& verify);
// A seed (unsigned): a negative value is refused (CLI11 alone would wrap it around into a huge unsigned one).
CLI::Option* add_seed_flag(CLI::App* c, uint64_t& seed, const std::string& help, const std::string& name = "--seed");
// The threads of airalign's worker pool (scanning, checking, rendering): common/parallel.h.
CLI::Option* add_threads_flag(CLI::App* c, int& threads);

}  // namespace airalign::cli
