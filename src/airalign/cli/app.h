// The airalign command line, shared by the two binaries that make the CLI:
//   build/airalign        the front: no libtorch. It serves the commands linked into it (inspect, eval: they only
//                         read files) and hands every other command line to the torch binary, unchanged (execv).
//   build/airalign-torch  every command, linked with libtorch (whose load alone costs about a second of CPU).
// Commands register themselves (command.h); which binary serves one is decided by the files linked into it.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace airalign::cli {

// Whether a command with this name (its CLI subcommand name) is linked into this binary.
bool has_command(const std::string& name);
// The names of the commands linked into this binary, in registration order.
std::vector<std::string> command_names();

// Builds the CLI from the registered commands, parses argv and runs the command: 0 on success, 2 for a usage
// error, 1 for any other failure (with "airalign: error: ..." on stderr). `after_parse` runs once the global
// flags are known (the torch binary sets its thread counts there).
int run_app(int argc, char** argv, const std::function<void()>& after_parse = {});

}  // namespace airalign::cli
