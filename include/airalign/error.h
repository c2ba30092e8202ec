// The errors airalign throws. Every message names the file, key, option or value at fault; the CLI prints it and
// exits non-zero (2 for a UsageError, 1 otherwise).
#pragma once

#include <exception>
#include <stdexcept>
#include <string>

namespace airalign {

// Bad input: a missing or corrupt file, a checkpoint or store that does not fit, a value out of range.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A bad option value (what the CLI reports with exit code 2, like a command-line parse error).
class UsageError : public Error {
 public:
  using Error::Error;
};

// The message of any exception, without libtorch's C++ backtrace.
std::string describe_exception(const std::exception& e);

}  // namespace airalign
