#include "airalign/common/progress.h"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>

namespace airalign {

namespace {
// The hook of the thread (shared by the bars made on it while it is installed, which may advance on other threads).
thread_local std::shared_ptr<const Progress::Hook> t_hook;
}  // namespace

ProgressHook set_progress_hook(ProgressHook hook, bool quiet) {
  ProgressHook old = t_hook ? t_hook->fn : ProgressHook{};
  t_hook = hook ? std::make_shared<const Progress::Hook>(Progress::Hook{std::move(hook), quiet}) : nullptr;
  return old;
}

std::string format_duration(double s) {
  if (!(s >= 0) || s > 1e9) return "?";
  long t = static_cast<long>(s + 0.5);
  if (t < 60) return fmt::format("{}s", t);
  if (t < 3600) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  if (t < 86400 * 3) return fmt::format("{}h{:02d}m", t / 3600, (t % 3600) / 60);
  return fmt::format("{:.1f}d", s / 86400.0);
}

Progress::Progress(std::string label, int64_t total, std::string unit, int64_t done)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      done_(done),
      start_done_(done),
      hook_(t_hook),
      quiet_(hook_ && hook_->quiet) {
  const char* force = std::getenv("AIRALIGN_PROGRESS");  // "bar" or "log" overrides the terminal check
  tty_ = force ? std::string(force) == "bar" : ::isatty(STDERR_FILENO) == 1;
  start_ = last_print_ = std::chrono::steady_clock::now();
}

Progress::~Progress() {
  if (!finished_ && tty_ && !quiet_) std::fputc('\n', stderr);
}

double Progress::rate() const {
  double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  return el > 0 ? static_cast<double>(done_ - start_done_) / el : 0.0;
}

void Progress::advance(int64_t n) {
  done_ += n;
  if (hook_) hook_->fn(ProgressEvent{label_, done_, total_, unit_, false});
  auto now = std::chrono::steady_clock::now();
  double since = std::chrono::duration<double>(now - last_print_).count();
  if ((tty_ && since >= 0.2) || (!tty_ && since >= 10.0)) {
    last_print_ = now;
    print(false);
  }
}

void Progress::print(bool final) {
  if (quiet_) return;
  double r = rate();
  double eta = r > 0 ? static_cast<double>(total_ - done_) / r : -1;
  double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  double frac = total_ > 0 ? static_cast<double>(done_) / static_cast<double>(total_) : 1.0;
  std::string rate_s = r >= 10    ? fmt::format("{:.0f}", r)
                       : r >= 0.1 ? fmt::format("{:.2f}", r)
                                  : fmt::format("{:.4f}", r);
  std::string note = note_.empty() ? "" : "  " + note_;
  if (tty_) {
    const int width = 28;
    int fill = static_cast<int>(frac * width + 0.5);
    std::string bar(static_cast<size_t>(fill), '#');
    bar.resize(width, '.');
    std::fprintf(stderr, "\r%s [%s] %lld/%lld %s  %s %s/s  %s %s%s\x1b[K", label_.c_str(), bar.c_str(),
                 static_cast<long long>(done_), static_cast<long long>(total_), unit_.c_str(), rate_s.c_str(),
                 unit_.c_str(), final ? "took" : "ETA", format_duration(final ? el : eta).c_str(), note.c_str());
    if (final) std::fputc('\n', stderr);
    std::fflush(stderr);
  } else {
    spdlog::info("{}: {}/{} {} ({:.1f}%), {} {}/s, {} {}{}", label_, done_, total_, unit_, 100.0 * frac, rate_s, unit_,
                 final ? "took" : "ETA", format_duration(final ? el : eta), note);
  }
}

void Progress::finish() {
  if (finished_) return;
  finished_ = true;
  print(true);
  if (hook_) hook_->fn(ProgressEvent{label_, done_, total_, unit_, true});
}

}  // namespace airalign
