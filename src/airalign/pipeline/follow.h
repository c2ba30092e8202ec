// airalign follow: a fixed goal image and a stream of frames, aligned one after another as on board (the last
// meter of an approach). One JSON line per aligned frame, a summary line at the end (docs/follow.md).
//
// Sources: an image folder (its image files in name order), "-" (image paths on standard input, one per line, as a
// camera writer hands them over), or a video (io/video.h: a file, a V4L2 camera /dev/videoN, a stream URL; builds
// with OpenCV's video I/O). A live source (standard input, a camera or stream, or a folder or video file read at
// --rate frames/s) does not wait for the aligner: while a frame is aligned only the newest frame that arrives is
// kept, the ones in between are dropped and counted (a one-frame mailbox, never a queue). A folder or video file
// without --rate is read at the aligner's pace and nothing is dropped; so is standard input or a camera with
// no_drop (--no-drop). A stream that stops delivering frames ends the loop like the end of a file, said in the
// summary ("source_gone").
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <string>

#include "airalign/pipeline/aligner.h"

namespace airalign::pipeline {

struct FollowOptions {
  AlignerOptions aligner;  // weights, config, model, device, dtype, verify_weights
  std::string target;      // the goal image
  std::string input;       // an image folder, "-" for image paths on standard input, or a video / camera / URL
  double rate = 0;         // folder or video file: frames/s it is played at as a live source (0: the aligner's pace)
  bool no_drop = false;    // standard input or a camera read at the aligner's pace: every frame aligned, none dropped
  int64_t every = 1;       // align every Nth frame of the source (the others are passed over, not dropped)
  int64_t max_frames = 0;  // stop after this many aligned frames (0: the source's end)
  enum class OnBadFrame { Skip, Stop };  // skip: count it and go on; stop: exit 1 naming the frame
  OnBadFrame on_bad_frame = OnBadFrame::Skip;

  void validate() const;  // UsageError naming the option
};

struct FollowSummary {
  int64_t frames = 0;                // aligned
  int64_t dropped = 0;               // arrived while one was aligned, and replaced by a newer one before their turn
  int64_t skipped = 0;               // unreadable or corrupt frames (on_bad_frame = skip)
  int64_t passed = 0;                // passed over by --every
  double median_ms = 0, p95_ms = 0;  // per-frame latency (decode to result)
  bool interrupted = false;          // stopped by SIGINT/SIGTERM
  bool source_left_running = false;  // a source blocked in a read (stdin, a stalled stream) was left to the exit
};

// Runs the loop, writing one JSON line per frame and the summary line to `out`; stops at the source's end, after
// max_frames, or when `stop` turns true (the CLI sets it from SIGINT/SIGTERM). `in` is read for "-".
// --on-bad-frame: "skip" | "stop"; else a UsageError naming the value.
FollowOptions::OnBadFrame parse_on_bad_frame(const std::string& text);
std::string on_bad_frame_name(FollowOptions::OnBadFrame v);

FollowSummary run_follow(const FollowOptions& options, std::istream& in, std::ostream& out,
                         const std::atomic<bool>& stop);

// True once a run_follow of this process has left a source blocked in a read (FollowSummary::source_left_running),
// also when it then ended with an exception: that thread is alive until the process ends, so the process should end
// without the libraries' exit-time destructors (the CLI's std::_Exit).
bool follow_left_a_source_running();

}  // namespace airalign::pipeline
