// Throwing airalign's errors (airalign/error.h) with a formatted message that carries its context (file, key,
// shape, line); the CLI prints it and exits non-zero.
#pragma once

#include <fmt/format.h>

#include <string>
#include <utility>

#include "airalign/error.h"  // Error, UsageError, describe_exception

namespace airalign {

template <typename... Args>
[[noreturn]] void fail(fmt::format_string<Args...> f, Args&&... args) {
  throw Error(fmt::format(f, std::forward<Args>(args)...));
}

template <typename... Args>
[[noreturn]] void usage_fail(fmt::format_string<Args...> f, Args&&... args) {
  throw UsageError(fmt::format(f, std::forward<Args>(args)...));
}

}  // namespace airalign
