// The test-only crash hook of `airalign train` (docs/train-predict.md, "Test crash hook"): with
// AIRALIGN_TRAIN_CRASH="<fold>:<epoch>:<point>" set, the process kills itself (SIGKILL, as kill -9 would) when it
// reaches that point, so that the resume tests stop a run at a known stage. The points:
//   batch       after the epoch's first optimiser step (align/fold_training.cpp, align/fold_batch_training.cpp)
//   eval        held-out fold scored, nothing saved yet (align/fold_training.cpp)
//   checkpoint  last.safetensors written, log.csv not yet (align/fold_training.cpp)
//   finalize    best.safetensors written, the fold's config.json not yet (align/run_summary.cpp; epoch = epochs)
// Unset (the normal case), it costs one getenv per process.
#pragma once

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdint>
#include <cstdlib>

namespace airalign::align {

// The hook's setting, or nullptr when AIRALIGN_TRAIN_CRASH is unset (read once per process).
inline const char* train_crash_hook() {
  static const char* env = std::getenv("AIRALIGN_TRAIN_CRASH");
  return env;
}

// Logs, once per process, that the hook is armed: a run that dies of it must not pass for a crash.
inline void warn_if_crash_hook_armed() {
  static const bool warned = [] {
    if (const char* at = train_crash_hook())
      spdlog::warn("train: the test crash hook is armed (AIRALIGN_TRAIN_CRASH={}): this process kills itself there",
                   at);
    return true;
  }();
  (void)warned;
}

inline void crash_point(const char* point, int fold, int64_t epoch) {
  const char* at = train_crash_hook();
  if (at && fmt::format("{}:{}:{}", fold, epoch, point) == at) std::raise(SIGKILL);
}

}  // namespace airalign::align
