// The airalign command line, shared by the two binaries that make the CLI:
//   build/airalign        the front: no libtorch. It serves the commands linked into it (inspect, eval: they only
//                         read files) and hands every other command line to the torch binary, unchanged (execv).
//   build/airalign-torch  every command, linked with libtorch (whose load alone costs about a second of CPU).
// Each binary's main() lists the commands it serves in an explicit table (command.h).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "airalign/cli/command.h"

namespace airalign::cli {

// Whether the table holds a command with this name (its CLI subcommand name).
bool has_command(const CommandTable& commands, const std::string& name);
// The names in the table, in its order.
std::vector<std::string> command_names(const CommandTable& commands);

// Builds the CLI from the table, parses argv and runs the command: 0 on success, 2 for a usage error, 1 for any
// other failure (with "airalign: error: ..." on stderr). `after_parse` runs once the global flags are known (the
// torch binary sets its thread counts there).
int run_app(int argc, char** argv, const CommandTable& commands, const std::function<void()>& after_parse = {});

}  // namespace airalign::cli
