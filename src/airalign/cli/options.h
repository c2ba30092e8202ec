// The flags several commands share, each declared here once with one help text: --device, --dtype (π³'s compute
// dtype), --weights, --config (π³'s), --model, --verify-weights, --threads. The values stay in each command's
// options struct; its controller checks them (validate()) with the command's own messages.
#pragma once

#include <CLI/CLI.hpp>

#include <string>

namespace airalign::cli {

CLI::Option* add_device_flag(CLI::App* c, std::string& device);
// `store_default`: the command runs on features a training store was made with (align, follow), and an unset
// --dtype means that store's dtype; otherwise the default is auto.
CLI::Option* add_dtype_flag(CLI::App* c, std::string& dtype, bool store_default = false);
CLI::Option* add_weights_flag(CLI::App* c, std::string& weights);
CLI::Option* add_pi3_config_flag(CLI::App* c, std::string& config);
CLI::Option* add_model_flag(CLI::App* c, std::string& model);
CLI::Option* add_verify_weights_flag(CLI::App* c, bool& verify);
// The threads of airalign's worker pool (scanning, checking, rendering): common/parallel.h.
CLI::Option* add_threads_flag(CLI::App* c, int& threads);

}  // namespace airalign::cli
