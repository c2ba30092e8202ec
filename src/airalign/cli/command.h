// Subcommand registry: each cli/<name>.cpp registers itself with AIRALIGN_COMMAND, so adding a command means
// adding a file. Commands throw airalign::Error for user-facing failures; main() prints them and exits 1.
#pragma once

#include <CLI/CLI.hpp>

#include <functional>
#include <string>

namespace airalign::cli {

struct CommandSpec {
  int order;         // position in `airalign --help`
  const char* name;  // the subcommand the setup function creates (the front binary dispatches on it)
  std::function<void(CLI::App&)> setup;
};

bool register_command(CommandSpec spec);

}  // namespace airalign::cli

#define AIRALIGN_CONCAT_INNER(a, b) a##b
#define AIRALIGN_CONCAT(a, b) AIRALIGN_CONCAT_INNER(a, b)
#define AIRALIGN_COMMAND(order, name, fn)                                 \
  static const bool AIRALIGN_CONCAT(airalign_cmd_registered_, __LINE__) = \
      ::airalign::cli::register_command({order, name, fn})
