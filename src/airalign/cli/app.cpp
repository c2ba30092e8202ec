// The command line shared by both binaries (app.h): the registry, global flags, parsing and error reporting.
#include "airalign/cli/app.h"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include <cstdlib>
#include <iostream>
#include <new>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/config.h"
#include "airalign/io/json.h"

namespace airalign::cli {

bool has_command(const CommandTable& commands, const std::string& name) {
  for (const auto& c : commands)
    if (name == c.name) return true;
  return false;
}

std::vector<std::string> command_names(const CommandTable& commands) {
  std::vector<std::string> names;
  for (const auto& c : commands) names.emplace_back(c.name);
  return names;
}

namespace {

// A command argument that is not valid UTF-8 (a path with a Latin-1 name) cannot be written into the JSON records
// the jobs keep (run.json, manifest.json, predict.json, --json output): refused as the argument it is, exit 2,
// instead of a JSON library error naming nothing. `follow` and `data` write such names with U+FFFD in their place
// (their records are reports, not read back), so their arguments are left as they are.
void refuse_non_utf8_arguments(CLI::App& command) {
  const CLI::Validator utf8(
      [](std::string& value) -> std::string {
        if (io::is_utf8(value)) return "";
        return "not valid UTF-8 (" +
               nlohmann::json(value).dump(-1, ' ', true, nlohmann::json::error_handler_t::replace) +
               "): airalign records paths in JSON; rename it";
      },
      "", "utf8");  // no description: the help shows the options as before
  for (auto* opt : command.get_options())
    if (opt->get_type_size_max() > 0 && opt->get_name() != "--help") opt->check(utf8);
  for (auto* sub : command.get_subcommands({})) refuse_non_utf8_arguments(*sub);
}

}  // namespace

int run_app(int argc, char** argv, const CommandTable& commands, const std::function<void()>& after_parse) {
  // Logs go to stderr so that stdout stays clean for machine-readable output (--json).
  auto logger = spdlog::stderr_color_mt("airalign");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("[%H:%M:%S] %^%l%$ %v");
  if (const char* lvl = std::getenv("AIRALIGN_LOG")) {
    // spdlog takes any name it does not know for "off": a typo (AIRALIGN_LOG=verbose) hid every warning.
    const auto level = spdlog::level::from_str(lvl);
    if (level == spdlog::level::off && std::string_view(lvl) != "off")
      spdlog::warn("AIRALIGN_LOG={}: not a log level (trace, debug, info, warn, error, critical, off); logging at info",
                   lvl);
    else
      spdlog::set_level(level);
  }

  CLI::App app{"airalign " AIRALIGN_VERSION
               ": relative heading and range between two UAV views, from frozen pi3 features (AirAlign)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("airalign ") + AIRALIGN_VERSION);
  bool verbose = false, quiet = false;
  app.add_flag("-v,--verbose", verbose, "Debug logging");
  app.add_flag("-q,--quiet", quiet, "Warnings and errors only");
  app.parse_complete_callback([&] {
    if (verbose) spdlog::set_level(spdlog::level::debug);
    if (quiet) spdlog::set_level(spdlog::level::warn);
    if (after_parse) after_parse();
  });

  for (const auto& c : commands) c.setup(app);
  for (auto* sub : app.get_subcommands({}))
    if (sub->get_name() != "follow" && sub->get_name() != "data") refuse_non_utf8_arguments(*sub);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version: CLI11 prints them, exit 0. A parse error is a usage error like every other: the same
    // prefix and exit 2 (CLI11's own codes differ by kind: 105 for a bad value, 106 for a missing option, ...).
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << "airalign: error: " << e.what() << "\nRun with --help for more information.\n";
    return 2;
  } catch (const UsageError& e) {
    std::cerr << "airalign: error: " << e.what() << "\n";
    return 2;
  } catch (const std::bad_alloc&) {
    // Sizes read from files are bounded by what the file holds before anything is allocated; this is the
    // last line of defence (a machine out of memory, a ulimit), still a message and exit 1, never a signal.
    std::cerr << "airalign: error: out of memory (std::bad_alloc); the input may be larger than this machine or "
                 "its memory limit allows\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "airalign: error: " << describe_exception(e) << "\n";
    return 1;
  }
  return 0;
}

}  // namespace airalign::cli
