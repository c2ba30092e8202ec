#include "airalign/pipeline/follow.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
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

// --rate's bounds (frames per second): below one frame in 1000 s a folder is not a stream; above 10^4 no camera is.
constexpr double kMinRate = 1e-3, kMaxRate = 1e4;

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
  bool is_file = false;  // path is an image file (a folder's or stdin's frame): the goal file itself is a self-pair
  at::Tensor image;      // [3, H, W] float, the store's size; undefined when `error` is set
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
  // The source thread's work on a frame (decoding and converting it: libtorch and OpenCV) runs between begin_work
  // and end_work, and only while the mailbox is open: a source left running at the process's exit is then never
  // inside either library while their static objects are destroyed.
  bool begin_work() {
    std::lock_guard<std::mutex> lk(m_);
    if (closed_) return false;
    busy_ = true;
    return true;
  }
  void end_work() {
    std::lock_guard<std::mutex> lk(m_);
    busy_ = false;
    cv_.notify_all();
  }
  // Until the source has ended, or `limit` has passed: whether it ended.
  bool wait_ended(std::chrono::milliseconds limit) {
    std::unique_lock<std::mutex> lk(m_);
    return cv_.wait_for(lk, limit, [&] { return ended_; });
  }
  // Until the source is between frames (blocked in a read) or ended.
  void wait_idle() {
    std::unique_lock<std::mutex> lk(m_);
    cv_.wait(lk, [&] { return !busy_ || ended_; });
  }
  // A paced source's wait for its next frame time, cut short by close(): false when closed.
  bool sleep_until(Clock::time_point t) {
    std::unique_lock<std::mutex> lk(m_);
    return !cv_.wait_until(lk, t, [&] { return closed_; });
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
  bool ended_ = false, closed_ = false, busy_ = false;
  int64_t dropped_ = 0;
};

}  // namespace

void FollowOptions::validate() const {
  aligner.validate();
  if (target.empty()) usage_fail("follow: --target is required (the goal image)");
  if (input.empty()) usage_fail("follow: INPUT is required (an image folder, or - for image paths on stdin)");
  if (!(rate >= 0) || !std::isfinite(rate) || (rate > 0 && (rate < kMinRate || rate > kMaxRate)))
    usage_fail("follow: --rate {} must be 0 (the aligner's pace) or between {} and {} frames per second", rate,
               kMinRate, kMaxRate);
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
  std::atomic<int64_t> last_index{-1};   // the last frame the source read (aligned, passed over or not)
  std::atomic<bool> source_gone{false};  // a live video stream stopped delivering frames
  std::string incomplete;                // a video file that ended before the frames its container declares
  std::mutex incomplete_m;
};

// The time a paced source (--rate) hands over frame `index`: index / rate seconds after the start, capped so that a
// far frame of a slow rate cannot overflow the clock (the wait then ends only with the loop).
Clock::time_point paced_time(const FrameSource& src, int64_t index) {
  const double s = std::min(static_cast<double>(index) / src.rate, 1e9);
  return src.t_start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

// An image file read, decoded and resized; a bad one comes back with its error.
Frame decode_frame(const FrameSource& src, int64_t index, const std::string& path, double timestamp) {
  Frame f;
  f.index = index;
  f.path = path;
  f.is_file = true;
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
      f.error = e.what();  // a frame the container declares that cannot be decoded: skipped (or stops the loop)
    }
    f.index = index++;
    shared.last_index = f.index;
    if (f.index % src.every != 0) {
      ++shared.passed;
      continue;
    }
    f.path = fmt::format("{}#{}", src.video->source(), f.index);
    f.timestamp = ts;
    if (f.error.empty()) {
      if (!shared.box.begin_work()) break;
      try {
        f.image = io::image_from_pixels({bgr.data(), w, h, 0, io::ChannelOrder::BGR}, src.size, src.resize,
                                        fmt::format("{} frame {}", src.video->source(), f.index));
      } catch (const std::exception& e) {
        f.error = e.what();
      }
      shared.box.end_work();
    }
    f.arrived = Clock::now();
    f.decode_ms = 1000.0 * seconds_between(t0, f.arrived);
    if (src.rate > 0 && !shared.box.sleep_until(paced_time(src, f.index))) break;
    if (!shared.box.put(std::move(f))) break;
  }
  shared.source_gone = src.video->gone();
  std::lock_guard<std::mutex> lk(shared.incomplete_m);
  shared.incomplete = src.video->incomplete();
}

void read_stdin(const FrameSource& src, FollowShared& shared, std::istream& in) {
  int64_t index = 0;
  for (std::string line; !shared.box.closed() && std::getline(in, line);) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;  // blank lines
    const int64_t i = index++;
    shared.last_index = i;
    if (i % src.every != 0) {
      ++shared.passed;
      continue;
    }
    // The line may have arrived after the loop stopped: nothing is decoded then.
    if (!shared.box.begin_work()) break;
    Frame f = decode_frame(src, i, line, seconds_between(src.t_start, Clock::now()));
    shared.box.end_work();
    if (!shared.box.put(std::move(f))) break;
  }
}

void read_folder(const FrameSource& src, FollowShared& shared) {
  int64_t index = 0;
  for (; index < static_cast<int64_t>(src.listed.size()) && !shared.box.closed(); ++index) {
    shared.last_index = index;
    if (index % src.every != 0) {
      ++shared.passed;
      continue;
    }
    if (src.rate > 0 && !shared.box.sleep_until(paced_time(src, index))) break;
    const double ts = src.rate > 0 ? static_cast<double>(index) / src.rate : seconds_between(src.t_start, Clock::now());
    if (!shared.box.begin_work()) break;
    Frame f = decode_frame(src, index, src.listed[static_cast<size_t>(index)], ts);
    shared.box.end_work();
    if (!shared.box.put(std::move(f))) break;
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

// The source is joined once the mailbox is closed (a folder's stops at its next frame, or at once from a paced
// wait), except one blocked in a read that nothing can wake: the process's standard input, or a video stream
// stalled inside FFmpeg (whose own timeout is 30 s). After 200 ms such a source is left to end with the process,
// once it is between frames (Mailbox::begin_work): it holds its state through shared pointers.
std::atomic<bool> g_source_left_running{false};

struct SourceJoin {
  std::thread& t;
  Mailbox& box;
  bool may_block;  // reads the process's standard input, or a video
  bool left_running = false;
  void join_or_leave() {
    box.close();
    if (!t.joinable()) return;
    if (may_block && !box.wait_ended(std::chrono::milliseconds(200))) {
      box.wait_idle();
      t.detach();
      left_running = true;
      g_source_left_running = true;
    } else {
      t.join();
    }
  }
  ~SourceJoin() { join_or_leave(); }
};

// JSON lines carry paths as given: a name that is not UTF-8 gets U+FFFD for its bad bytes instead of failing.
std::string json_line(const json& j) {
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

}  // namespace

bool follow_left_a_source_running() {
  return g_source_left_running.load();
}

FollowSummary run_follow(const FollowOptions& o, std::istream& in, std::ostream& out, const std::atomic<bool>& stop) {
  o.validate();
  std::vector<std::string> listed;
  const bool from_stdin = o.input == "-";
  std::error_code ec;
  const bool from_folder = !from_stdin && fs::is_directory(o.input, ec);
  // One image file is a source of one frame, read as a folder's files are (a JPEG cut short is a bad frame, the goal
  // file itself a self-pair), not handed to FFmpeg, which conceals a damaged image and aligns what it made up.
  const bool from_image = !from_stdin && !from_folder && is_image_name(o.input) && fs::is_regular_file(o.input, ec);
  // Anything else is a video: a file, a camera or a stream, opened here so that a bad one fails before the model loads.
  std::shared_ptr<io::VideoReader> video;
  if (!from_stdin && !from_folder && !from_image) video = std::make_shared<io::VideoReader>(o.input);
  if (from_image) listed.push_back(o.input);
  const bool live_video = video && io::is_live_video_source(o.input);
  if (from_folder) {
    // Every entry with an image file's name but a folder: a broken or looping link, or a file that cannot be read,
    // becomes a frame that fails to read (skipped and counted, or it stops the loop), not a silent gap.
    // Hidden entries are not frames (macOS's ._NAME.jpg resource files, an editor's temp files), as data check
    // ignores them in a data tree.
    for (const auto& e : fs::directory_iterator(o.input)) {
      std::error_code dir_ec;
      const std::string name = e.path().filename().string();
      if (!name.empty() && name[0] != '.' && is_image_name(e.path()) && !e.is_directory(dir_ec))
        listed.push_back(e.path().string());
    }
    std::sort(listed.begin(), listed.end());
    if (listed.empty()) fail("{}: no image files (.jpg, .jpeg, .png, .webp, .ppm, ...) in this folder", o.input);
  }

  Aligner aligner = Aligner::load(o.aligner);
  json target_ms;
  try {
    target_ms = aligner.set_target(o.target);
  } catch (const Error& e) {
    fail("follow: the goal image (--target): {}", e.what());
  }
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
  SourceJoin finish{source, shared->box, (from_stdin && &in == &std::cin) || video != nullptr};
  Mailbox& box = shared->box;
  const auto write_line = [&out](const json& j) {
    out << json_line(j) << "\n" << std::flush;
    if (!out) fail("follow: cannot write to the output (disk full, or its reader went away): stopped");
  };

  std::vector<double> latencies;
  std::string stopped_on;  // the bad frame that stopped the loop (--on-bad-frame stop)
  while (o.max_frames == 0 || sum.frames < o.max_frames) {
    auto f = box.take(stop);
    if (!f) break;
    if (!f->error.empty()) {
      if (o.on_bad_frame == FollowOptions::OnBadFrame::Stop) {
        stopped_on = fmt::format("follow: frame {}: {}", f->index, f->error);
        break;
      }
      ++sum.skipped;
      spdlog::warn("follow: frame {} skipped: {}", f->index, f->error);
      continue;
    }
    const auto taken = Clock::now();
    // A file frame is aligned as align(file) would (the goal file itself is a self-pair: 0 0); a video frame as
    // pixels.
    AlignResult r = f->is_file ? aligner.align_decoded(f->image, f->path, f->decode_ms) : aligner.align(f->image);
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
    json line = {{"frame", f->index},
                 {"timestamp", f->timestamp},
                 {"source", f->path},
                 {"heading_deg", p.heading_deg},
                 {"range_m", p.range_m},
                 {"heading_spread_deg", p.heading_spread_deg},
                 {"range_std", p.range_std},
                 {"latency_ms", timings},
                 {"dropped", box.dropped()},
                 {"skipped", sum.skipped},
                 {"passed_over", shared->passed.load()},
                 {"self_pair", r.self_pair}};
    write_line(line);
  }
  sum.interrupted = stop.load();
  finish.join_or_leave();
  sum.source_left_running = finish.left_running;
  if (shared->source_gone)
    spdlog::warn("follow: {} stopped delivering frames after its frame {}: the stream is gone", o.input,
                 shared->last_index.load());
  std::string incomplete;
  if (!finish.left_running) {  // else the source may still write it
    std::lock_guard<std::mutex> lk(shared->incomplete_m);
    incomplete = shared->incomplete;
  }
  if (!incomplete.empty()) spdlog::warn("follow: {}", incomplete);
  sum.dropped = box.dropped();
  sum.passed = shared->passed.load();
  sum.median_ms = percentile(latencies, 0.5);
  sum.p95_ms = percentile(latencies, 0.95);
  const auto ms_or_null = [&](double v) { return latencies.empty() ? json(nullptr) : json(v); };
  json s = {{"summary", true},
            {"frames", sum.frames},
            {"dropped", sum.dropped},
            {"skipped", sum.skipped},
            {"passed_over", sum.passed},
            {"latency_ms", {{"median", ms_or_null(sum.median_ms)}, {"p95", ms_or_null(sum.p95_ms)}}},
            {"seconds", seconds_between(t_start, Clock::now())},
            {"set_target_ms", target_ms},
            {"interrupted", sum.interrupted},
            {"source_gone", shared->source_gone.load()},
            {"source_incomplete", !incomplete.empty()}};
  if (!stopped_on.empty()) s["stopped_on_bad_frame"] = stopped_on;
  s.update(aligner.provenance());
  write_line(s);
  if (!stopped_on.empty()) fail("{}", stopped_on);
  return sum;
}

}  // namespace airalign::pipeline
