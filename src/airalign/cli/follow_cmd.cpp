// airalign follow: a goal image and a stream of frames (an image folder, or image paths on standard input), one JSON
// line per aligned frame on stdout and a summary line at the end: pipeline::run_follow (pipeline/follow.h).
#include <fmt/format.h>
#include <signal.h>
#include <spdlog/spdlog.h>

#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <climits>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <optional>
#include <streambuf>
#include <string>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/error.h"
#include "airalign/pipeline/follow.h"

namespace airalign::cli {
namespace {

std::atomic<bool> g_stop{false};

// The first SIGINT/SIGTERM ends the loop cleanly (the frame in hand finishes, the summary line is written); a second
// one ends the process at once, for a loop that does not end soon enough (128 + the signal, as a shell reports it).
extern "C" void on_stop_signal(int sig) {
  if (g_stop.exchange(true)) _exit(128 + sig);
}

// follow's standard output: each line is written through poll() and write() on fd 1, so that a reader that stops
// reading (a full pipe) cannot hold the loop past a stop signal. The handler restarts the call it lands in
// (SA_RESTART, below), so a plain blocking write would wait for the reader for ever; here, once the stop flag is set
// and the output has taken nothing for kStalledAfterStop, the write fails and follow ends with exit 1 and a message
// saying so (the summary line cannot be written). A slow reader that still reads gets every line and the summary.
class StopAwareStdout : public std::streambuf {
 public:
  static constexpr auto kStalledAfterStop = std::chrono::seconds(2);
  bool stalled() const { return stalled_; }

 protected:
  int_type overflow(int_type c) override {
    if (c != traits_type::eof()) buf_.push_back(static_cast<char>(c));
    return c;
  }
  std::streamsize xsputn(const char* s, std::streamsize n) override {
    buf_.append(s, static_cast<size_t>(n));
    return n;
  }
  int sync() override {
    size_t done = 0;
    std::optional<std::chrono::steady_clock::time_point> stop_seen;
    while (done < buf_.size()) {
      pollfd p{STDOUT_FILENO, POLLOUT, 0};
      const int r = ::poll(&p, 1, 100);
      if (r < 0 && errno != EINTR) return -1;
      if (r <= 0) {  // nothing taken for 100 ms (or a signal): stalled once stopped?
        if (g_stop) {
          const auto now = std::chrono::steady_clock::now();
          if (!stop_seen) stop_seen = now;
          if (now - *stop_seen >= kStalledAfterStop) {
            stalled_ = true;
            return -1;
          }
        }
        continue;
      }
      // At most PIPE_BUF bytes: a pipe that polls writable takes that many without blocking.
      const ssize_t w = ::write(STDOUT_FILENO, buf_.data() + done, std::min<size_t>(buf_.size() - done, PIPE_BUF));
      if (w < 0) {
        if (errno == EINTR || errno == EAGAIN) continue;
        return -1;
      }
      done += static_cast<size_t>(w);
      stop_seen.reset();
    }
    buf_.clear();
    return 0;
  }

 private:
  std::string buf_;
  bool stalled_ = false;
};

// A source thread blocked in a read (standard input, a stalled stream) is still alive: the process ends here, its
// output flushed, without running the libraries' exit-time destructors under that thread. Only the output streams
// are flushed: fflush(nullptr) would wait for standard input's lock, which the blocked read holds.
[[noreturn]] void exit_leaving_the_source(int code) {
  std::cout.flush();
  std::cerr.flush();
  spdlog::shutdown();
  std::fflush(stdout);
  std::fflush(stderr);
  std::_Exit(code);
}

void run_follow_cmd(const pipeline::FollowOptions& o) {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  // SA_RESTART: a signal that lands while the loop writes a line to a slow reader (a full pipe, a terminal on hold)
  // must not fail that write (EINTR: the line was lost and follow stopped with exit 1, no summary). The loop sees
  // the flag between frames; a source blocked reading standard input is left behind after 200 ms (run_follow).
  sa.sa_flags = SA_RESTART;
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  std::cout.flush();
  StopAwareStdout buf;
  std::ostream out(&buf);
  pipeline::FollowSummary s;
  try {
    s = pipeline::run_follow(o, std::cin, out, g_stop);
  } catch (const std::exception& e) {
    const std::string stalled =
        buf.stalled()
            ? fmt::format(
                  "follow: stopped by a signal while its output was blocked (its reader took nothing for {} s): the "
                  "last line and the summary are not written",
                  std::chrono::duration_cast<std::chrono::seconds>(StopAwareStdout::kStalledAfterStop).count())
            : "";
    if (!pipeline::follow_left_a_source_running()) {
      if (!stalled.empty()) fail("{}", stalled);
      throw;
    }
    // as run_app says it (cli/app.cpp), then the exit that leaves the source thread alone
    std::cerr << "airalign: error: " << (stalled.empty() ? describe_exception(e) : stalled) << "\n";
    exit_leaving_the_source(stalled.empty() && dynamic_cast<const UsageError*>(&e) ? 2 : 1);
  }
  spdlog::info(
      "follow: {} frames aligned, {} dropped, {} skipped, {} passed over; latency median {:.1f} ms, p95 "
      "{:.1f} ms{}",
      s.frames, s.dropped, s.skipped, s.passed, s.median_ms, s.p95_ms, s.interrupted ? " (stopped by a signal)" : "");
  if (s.source_left_running) exit_leaving_the_source(0);
}

}  // namespace

void setup_follow(CLI::App& app) {
  auto* c = app.add_subcommand(
      "follow", "A goal image and a stream of frames: one JSON line per aligned frame (the last-meter loop)");
  auto o = std::make_shared<pipeline::FollowOptions>();
  auto& a = o->aligner;
  add_weights_flag(c, a.weights)->required();
  add_pi3_config_flag(c, a.config);
  add_model_flag(c, a.model)->required();
  c->add_option("--target", o->target, "the goal image (the view to reach)")->required();
  c->add_option(
       "input", o->input,
       "an image folder (byte order of the names), - for image paths on standard input, a video file, a V4L2 camera "
       "(/dev/video0) or a stream URL (rtsp://, http://: what OpenCV's video I/O opens)")
      ->required();
  add_device_flag(c, a.device);
  add_dtype_flag(c, a.dtype);
  add_verify_weights_flag(c, a.verify_weights);
  c->add_option(
       "--rate", o->rate,
       "play a folder or video file as a live source at this many frames/s: frames that arrive while one is aligned "
       "replace each other and are counted as dropped (0: the aligner's pace, nothing dropped)")
      ->capture_default_str();
  c->add_flag("--no-drop", o->no_drop,
              "read standard input or a camera at the aligner's pace: every frame aligned, none dropped");
  c->add_option("--every", o->every, "align every Nth frame of the source")->capture_default_str();
  c->add_option("--max-frames", o->max_frames, "stop after this many aligned frames (0: the source's end)")
      ->capture_default_str();
  add_typed_flag(c, "--on-bad-frame", o->on_bad_frame, pipeline::parse_on_bad_frame, pipeline::on_bad_frame_name,
                 "an unreadable or corrupt frame: skip (count it and go on) or stop (exit 1 naming it)");
  c->callback([o] { run_follow_cmd(*o); });
}

}  // namespace airalign::cli
