// build/airalign: geometry-aware relative-pose alignment for UAV last-meter navigation (AirAlign on π³).
//
// The front binary links no libtorch, so the commands that only read files (inspect, eval) start in milliseconds
// instead of the second libtorch's loading takes. Any other command line goes, unchanged, to airalign-torch
// beside this binary (or $AIRALIGN_TORCH_BINARY) through execv: same process, same arguments, same exit code.
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string>
#include <string_view>
#include <vector>

#include "airalign/cli/app.h"

namespace {

// The commands this binary serves itself: they only read files (cli/command.h).
const airalign::cli::CommandTable kFrontCommands = {
    {"eval", airalign::cli::setup_eval},
    {"inspect", airalign::cli::setup_inspect},
};

// -v, -q, --verbose, --quiet and clusters of them (-vq): the global flags that may precede the command.
bool is_global_flag(std::string_view a) {
  if (a == "--verbose" || a == "--quiet") return true;
  if (a.size() < 2 || a[0] != '-' || a[1] == '-') return false;
  return a.substr(1).find_first_not_of("vq") == std::string_view::npos;
}

std::string torch_binary() {
  if (const char* p = std::getenv("AIRALIGN_TORCH_BINARY"); p && *p) return p;
  std::error_code ec;
  auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return "airalign-torch";  // no /proc: left to PATH lookup by execvp
  return (self.parent_path() / "airalign-torch").string();
}

// True when `target` is the very file this process runs: a front binary copied or linked as airalign-torch would
// otherwise exec itself for ever (each exec resolves the same sibling again).
bool is_this_binary(const std::string& target) {
  struct stat self {
  }, other{};
  if (target.find('/') == std::string::npos) return false;  // a PATH lookup: execvp finds what it finds
  if (::stat("/proc/self/exe", &self) != 0 || ::stat(target.c_str(), &other) != 0) return false;
  return self.st_dev == other.st_dev && self.st_ino == other.st_ino;
}

}  // namespace

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    std::string_view a = argv[i];
    if (is_global_flag(a)) continue;
    if (!a.empty() && a[0] != '-' && airalign::cli::has_command(kFrontCommands, std::string(a)))
      return airalign::cli::run_app(argc, argv, kFrontCommands);
    break;
  }
  std::string own;
  for (const auto& n : airalign::cli::command_names(kFrontCommands)) own += (own.empty() ? "" : ", ") + n;
  const std::string target = torch_binary();
  if (is_this_binary(target)) {
    std::cerr << "airalign: error: " << target << " is this front binary itself, not the airalign-torch that serves "
              << "every command but " << own
              << ": copy build/airalign-torch there (scripts/build.sh builds both) or point AIRALIGN_TORCH_BINARY "
                 "at it\n";
    return 1;
  }
  ::execvp(target.c_str(), argv);
  const int err = errno;
  std::cerr << "airalign: error: cannot run " << target << " (" << std::strerror(err)
            << "), which serves every command but " << own
            << ": build it (scripts/build.sh puts it beside airalign) or point AIRALIGN_TORCH_BINARY at it\n";
  return 1;
}
