// Errors carry their context (file, key, shape, line) in the message; the CLI prints it and exits non-zero.
#pragma once

#include <fmt/format.h>

#include <stdexcept>
#include <string>
#include <utility>

namespace airalign {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A user error on the command line (bad flag value): exit code 2 like a CLI11 parse error.
class UsageError : public Error {
 public:
  using Error::Error;
};

template <typename... Args>
[[noreturn]] void fail(fmt::format_string<Args...> f, Args&&... args) {
  throw Error(fmt::format(f, std::forward<Args>(args)...));
}

template <typename... Args>
[[noreturn]] void usage_fail(fmt::format_string<Args...> f, Args&&... args) {
  throw UsageError(fmt::format(f, std::forward<Args>(args)...));
}

// The message of any exception, without libtorch's C++ backtrace.
std::string describe_exception(const std::exception& e);

}  // namespace airalign
