#include "airalign/pipeline/follow.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <iostream>
#include <istream>
#include <mutex>
#include <optional>
#include <ostream>
#include <thread>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/common/stats.h"
#include "airalign/io/image.h"
#include "airalign/io/image_pnm.h"
#include "airalign/io/json.h"
#include "airalign/io/video.h"

namespace airalign::pipeline {

using namespace align;  // the heads, folds, ensemble and run folder this controller drives

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

using Clock = std::chrono::steady_clock;

double seconds_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

bool is_image_name(const fs::path& p) {
  const std::string ext = io::image_file_extension(p.string());
  for (const char* e : {".jpg", ".jpeg", ".png", ".webp", ".ppm", ".pgm", ".pnm", ".bmp", ".tif", ".tiff"})
    if (ext == e) return true;
  return false;
}

// A frame as the source hands it to the aligner: decoded and resized already (the decoder runs in the source's
// thread, beside the aligner), or the error that decoding it gave.
struct Frame {
  int64_t index = 0;     // position in the source, from 0
  double timestamp = 0;  // seconds: a video's own clock; index / rate for a folder at a rate; else since the start
  std::string path;
  at::Tensor image;  // [3, H, W] float, the store's size; undefined when `error` is set
  std::string error;
  double decode_ms = 0;
  Clock::time_point arrived;
};

// The one-frame mailbox between the source thread and the aligner: put() replaces an unclaimed frame (counted as
// dropped) on a live source, and waits for the aligner to take it otherwise.
class Mailbox {
 public:
  explicit Mailbox(bool live) : live_(live) {}
  // false when the loop has stopped (the source should end)
  bool put(Frame f) {
    std::unique_lock<std::mutex> lk(m_);
    if (!live_) cv_.wait(lk, [&] { return !slot_ || closed_; });
    if (closed_) return false;
    if (slot_) ++dropped_;
    slot_ = std::move(f);
    cv_.notify_all();
    return true;
  }
  void end() {
    std::lock_guard<std::mutex> lk(m_);
    ended_ = true;
    cv_.notify_all();
  }
  void close() {
    std::lock_guard<std::mutex> lk(m_);
    closed_ = true;
    cv_.notify_all();
  }
  // The next frame, or nullopt at the source's end or when `stop` is set (checked every 50 ms).
  std::optional<Frame> take(const std::atomic<bool>& stop) {
    std::unique_lock<std::mutex> lk(m_);
    while (!slot_ && !ended_ && !stop.load()) cv_.wait_for(lk, std::chrono::milliseconds(50));
    if (!slot_ || stop.load()) return std::nullopt;
    std::optional<Frame> f = std::move(slot_);
    slot_.reset();
    cv_.notify_all();
    return f;
  }
  int64_t dropped() {
    std::lock_guard<std::mutex> lk(m_);
    return dropped_;
  }
  bool ended() {
    std::lock_guard<std::mutex> lk(m_);
    return ended_;
  }
  bool closed() {
    std::lock_guard<std::mutex> lk(m_);
    return closed_;
  }

 private:
  const bool live_;
  std::mutex m_;
  std::condition_variable cv_;
  std::optional<Frame> slot_;
  bool ended_ = false, closed_ = false;
  int64_t dropped_ = 0;
};

}  // namespace

void FollowOptions::validate() const {
  aligner.validate();
  if (target.empty()) usage_fail("follow: --target is required (the goal image)");
  if (input.empty()) usage_fail("follow: INPUT is required (an image folder, or - for image paths on stdin)");
  if (rate < 0) usage_fail("follow: --rate {} must be >= 0 (frames per second; 0 = the aligner's pace)", rate);
  if (rate > 0 && input == "-") usage_fail("follow: --rate applies to a folder; standard input is live already");
  if (rate > 0 && io::is_live_video_source(input))
    usage_fail("follow: --rate applies to a folder or a video file; {} is live already", input);
  if (no_drop && rate > 0)
    usage_fail("follow: --no-drop and --rate contradict each other (a folder at a rate is a live source)");
  if (every < 1) usage_fail("follow: --every {} must be >= 1", every);
  if (max_frames < 0) usage_fail("follow: --max-frames {} must be >= 0 (0 = to the source's end)", max_frames);
}

FollowOptions::OnBadFrame parse_on_bad_frame(const std::string& text) {
  if (text == "skip") return FollowOptions::OnBadFrame::Skip;
  if (text == "stop") return FollowOptions::OnBadFrame::Stop;
  usage_fail("follow: --on-bad-frame '{}' must be skip or stop", text);
}

std::string on_bad_frame_name(FollowOptions::OnBadFrame v) {
  return v == FollowOptions::OnBadFrame::Skip ? "skip" : "stop";
}

namespace {

// What the source thread reads frames from, and how it prepares them.
struct FrameSource {
  std::vector<std::string> listed;  // a folder's image files, in name order
  bool from_stdin = false;
  std::shared_ptr<io::VideoReader> video;
  io::ImageSize size;
  io::ResizeMethod resize = io::ResizeMethod::Area;
  Clock::time_point t_start;
  int64_t every = 1;
  double rate = 0;
};

// Shared with the source thread, which may outlive run_follow: a reader blocked on standard input cannot be woken,
// so on an early stop (a signal, --max-frames, a bad frame) it is left to end with the process.
struct FollowShared {
  explicit FollowShared(bool live) : box(live) {}
  Mailbox box;
  std::atomic<int64_t> passed{0};
  std::atomic<bool> source_gone{false};  // a live video stream stopped delivering frames
};

// An image file read, decoded and resized; a bad one comes back with its error.
Frame decode_frame(const FrameSource& src, int64_t index, const std::string& path, double timestamp) {
  Frame f;
  f.index = index;
  f.path = path;
  f.timestamp = timestamp;
  const auto t0 = Clock::now();
  try {
    f.image = io::load_image(path, src.size, src.resize);
  } catch (const std::exception& e) {
    f.error = e.what();
  }
  f.arrived = Clock::now();
  f.decode_ms = 1000.0 * seconds_between(t0, f.arrived);
  return f;
}

void read_video(const FrameSource& src, FollowShared& shared) {
  int64_t index = 0;
  std::vector<uint8_t> bgr;
  int w = 0, h = 0;
  double ts = 0;
  while (!shared.box.closed()) {
    // Every frame is read (a video only moves forward); only the ones not passed over are converted.
    const auto t0 = Clock::now();
    Frame f;
    try {
      if (!src.video->read(bgr, w, h, ts)) break;
    } catch (const std::exception& e) {
      f.error = e.what();
    }
    f.index = index++;
    if (f.index % src.every != 0) {
      ++shared.passed;
      continue;
    }
    f.path = fmt::format("{}#{}", src.video->source(), f.index);
    f.timestamp = ts;
    if (f.error.empty()) {
      try {
        f.image = io::image_from_pixels({bgr.data(), w, h, 0, io::ChannelOrder::BGR}, src.size, src.resize,
                                        fmt::format("{} frame {}", src.video->source(), f.index));
      } catch (const std::exception& e) {
        f.error = e.what();
      }
    }
    f.arrived = Clock::now();
    f.decode_ms = 1000.0 * seconds_between(t0, f.arrived);
    if (src.rate > 0)
      std::this_thread::sleep_until(
          src.t_start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(f.index / src.rate)));
    if (!shared.box.put(std::move(f))) break;
  }
  shared.source_gone = src.video->gone();
}

void read_stdin(const FrameSource& src, FollowShared& shared, std::istream& in) {
  int64_t index = 0;
  for (std::string line; !shared.box.closed() && std::getline(in, line);) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    const int64_t i = index++;
    if (i % src.every != 0) {
      ++shared.passed;
      continue;
    }
    if (!shared.box.put(decode_frame(src, i, line, seconds_between(src.t_start, Clock::now())))) break;
  }
}

void read_folder(const FrameSource& src, FollowShared& shared) {
  int64_t index = 0;
  for (; index < static_cast<int64_t>(src.listed.size()) && !shared.box.closed(); ++index) {
    if (index % src.every != 0) {
      ++shared.passed;
      continue;
    }
    const double ts = src.rate > 0 ? static_cast<double>(index) / src.rate : seconds_between(src.t_start, Clock::now());
    if (src.rate > 0)
      std::this_thread::sleep_until(src.t_start +
                                    std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(ts)));
    if (!shared.box.put(decode_frame(src, index, src.listed[static_cast<size_t>(index)], ts))) break;
  }
}

// The source thread: reads, decodes and resizes each frame it does not pass over, then hands it to the mailbox.
// It stops at a closed mailbox, never reading run_follow's `stop` (whose owner it may outlive).
void run_source(const FrameSource& src, const std::shared_ptr<FollowShared>& shared, std::istream* in) {
  if (src.video)
    read_video(src, *shared);
  else if (src.from_stdin)
    read_stdin(src, *shared, *in);
  else
    read_folder(src, *shared);
  shared->box.end();
}

// The source is joined once the mailbox is closed (a folder's stops at its next frame), except a reader of the
// process's standard input still blocked in a read, which nothing can wake: it ends with the process.
struct SourceJoin {
  std::thread& t;
  Mailbox& box;
  bool process_stdin;
  void join_or_leave() {
    box.close();
    if (!t.joinable()) return;
    if (process_stdin && !box.ended())
      t.detach();
    else
      t.join();
  }
  ~SourceJoin() { join_or_leave(); }
};

}  // namespace

FollowSummary run_follow(const FollowOptions& o, std::istream& in, std::ostream& out, const std::atomic<bool>& stop) {
  o.validate();
  std::vector<std::string> listed;
  const bool from_stdin = o.input == "-";
  std::error_code ec;
  const bool from_folder = !from_stdin && fs::is_directory(o.input, ec);
  // Anything else is a video: a file, a camera or a stream, opened here so that a bad one fails before the model loads.
  std::shared_ptr<io::VideoReader> video;
  if (!from_stdin && !from_folder) video = std::make_shared<io::VideoReader>(o.input);
  const bool live_video = video && io::is_live_video_source(o.input);
  if (from_folder) {
    for (const auto& e : fs::directory_iterator(o.input))
      if (e.is_regular_file() && is_image_name(e.path())) listed.push_back(e.path().string());
    std::sort(listed.begin(), listed.end());
    if (listed.empty()) fail("{}: no image files (.jpg, .jpeg, .png, .webp, .ppm, ...) in this folder", o.input);
  }

  Aligner aligner = Aligner::load(o.aligner);
  const json target_ms = aligner.set_target(o.target);
  const io::ImageSize size = aligner.image_size();
  const io::ResizeMethod resize = aligner.resize_method();
  const bool live = (from_stdin && !o.no_drop) || o.rate > 0 || (live_video && !o.no_drop);
  spdlog::info("follow: goal {} encoded in {:.0f} ms; frames from {}{}", o.target,
               target_ms.at("decode_resize_ms").get<double>() + target_ms.at("encoder_ms").get<double>(),
               from_stdin   ? (live ? "standard input (live: the newest frame wins)" : "standard input (--no-drop)")
               : live_video ? o.input + (live ? " (live: the newest frame wins)" : " (--no-drop)")
                            : o.input,
               o.rate > 0 ? fmt::format(" played at {} frames/s (live: the newest frame wins)", o.rate) : "");

  const auto t_start = Clock::now();
  auto shared = std::make_shared<FollowShared>(live);
  FrameSource src{listed, from_stdin, video, size, resize, t_start, o.every, o.rate};
  FollowSummary sum;
  std::thread source(run_source, std::move(src), shared, &in);
  SourceJoin finish{source, shared->box, from_stdin && &in == &std::cin};
  Mailbox& box = shared->box;

  std::vector<double> latencies;
  while (o.max_frames == 0 || sum.frames < o.max_frames) {
    auto f = box.take(stop);
    if (!f) break;
    if (!f->error.empty()) {
      if (o.on_bad_frame == FollowOptions::OnBadFrame::Stop) fail("follow: frame {}: {}", f->index, f->error);
      ++sum.skipped;
      spdlog::warn("follow: frame {} skipped: {}", f->index, f->error);
      continue;
    }
    const auto taken = Clock::now();
    AlignResult r = aligner.align(f->image);
    const auto done = Clock::now();
    json timings = r.timings;
    timings["decode_resize_ms"] = f->decode_ms;
    // A live frame ages from its arrival, waiting in the mailbox included; a frame of a source that waits for the
    // aligner (a folder or video file at its pace, --no-drop) was decoded ahead and did not age: its latency is
    // its decoding and its alignment.
    const double latency_ms = f->decode_ms + 1000.0 * seconds_between(live ? f->arrived : taken, done);
    timings["total_ms"] = latency_ms;
    latencies.push_back(latency_ms);
    ++sum.frames;
    const auto& p = r.prediction;
    json line = {{"frame", f->index},        {"timestamp", f->timestamp},
                 {"source", f->path},        {"heading_deg", p.heading_deg},
                 {"range_m", p.range_m},     {"heading_spread_deg", p.heading_spread_deg},
                 {"range_std", p.range_std}, {"latency_ms", timings},
                 {"dropped", box.dropped()}, {"skipped", sum.skipped}};
    out << line.dump() << "\n" << std::flush;
  }
  sum.interrupted = stop.load();
  finish.join_or_leave();
  if (shared->source_gone)
    spdlog::warn("follow: {} stopped delivering frames after frame {}: the stream is gone", o.input, sum.frames);
  sum.dropped = box.dropped();
  sum.passed = shared->passed.load();
  sum.median_ms = percentile(latencies, 0.5);
  sum.p95_ms = percentile(latencies, 0.95);
  json s = {{"summary", true},
            {"frames", sum.frames},
            {"dropped", sum.dropped},
            {"skipped", sum.skipped},
            {"passed_over", sum.passed},
            {"latency_ms", {{"median", sum.median_ms}, {"p95", sum.p95_ms}}},
            {"seconds", seconds_between(t_start, Clock::now())},
            {"set_target_ms", target_ms},
            {"interrupted", sum.interrupted},
            {"source_gone", shared->source_gone.load()}};
  s.update(aligner.provenance());
  out << s.dump() << "\n" << std::flush;
  return sum;
}

}  // namespace airalign::pipeline
