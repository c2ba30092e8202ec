// The subcommands of the CLI. Each one is a setup function, defined in cli/<name>_cmd.cpp, that adds the
// subcommand (its options and its callback) to the app; each `main` lists the commands it serves in an explicit
// table, in the order `airalign --help` shows them. Commands throw airalign::Error for user-facing failures;
// run_app prints them and exits 1.
#pragma once

#include <CLI/CLI.hpp>

#include <vector>

namespace airalign::cli {

struct Command {
  const char* name;  // the subcommand its setup function creates (the front binary dispatches on it)
  void (*setup)(CLI::App&);
};
using CommandTable = std::vector<Command>;

// The file-only commands, linked into both binaries (cli/inspect_cmd.cpp, cli/eval_cmd.cpp).
void setup_inspect(CLI::App& app);
void setup_eval(CLI::App& app);

// The commands that need libtorch (build/airalign-torch only).
void setup_demo(CLI::App& app);
void setup_synth(CLI::App& app);
void setup_data(CLI::App& app);
void setup_extract(CLI::App& app);
void setup_features(CLI::App& app);
void setup_train(CLI::App& app);
void setup_ablate(CLI::App& app);
void setup_predict(CLI::App& app);
void setup_align(CLI::App& app);
void setup_follow(CLI::App& app);
void setup_pi3(CLI::App& app);
void setup_reconstruct(CLI::App& app);
void setup_make_weights(CLI::App& app);
void setup_info(CLI::App& app);

}  // namespace airalign::cli
