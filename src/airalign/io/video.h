// Video in and out through OpenCV's video I/O (docs/follow.md, section 2): a video file, a V4L2 camera (/dev/videoN) or
// a network stream URL (what OpenCV's FFmpeg backend opens) read frame by frame as 8-bit BGR pixels, and a video file
// written from RGB frames (Motion-JPEG in an .avi, which OpenCV encodes itself, with or without FFmpeg). A build
// without OpenCV's video I/O (video_available() false) fails with a message that says so. Pure C++ (no torch).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace airalign::io {

// True when this build has OpenCV's video I/O.
bool video_available();

// What a source name means: a V4L2 device ("/dev/video0") or a URL ("rtsp://...", "http://...") is live (frames
// come at the camera's pace whether read or not); anything else (file:// URLs included) is a file, read at the
// reader's pace.
bool is_live_video_source(const std::string& source);

class VideoReader {
 public:
  // Opens `source`; fails naming it when it cannot be opened (missing file, not a video, no such device).
  explicit VideoReader(const std::string& source);
  ~VideoReader();
  VideoReader(const VideoReader&) = delete;
  VideoReader& operator=(const VideoReader&) = delete;

  // The next frame: BGR bytes, rows packed (width * 3 per row), and its timestamp in seconds (the container's or
  // the stream's position where it gives one, else frame number / fps, else the time since open). False at the
  // end of the stream, or when a live stream has gone (`gone()` tells which).
  bool read(std::vector<uint8_t>& bgr, int& width, int& height, double& timestamp_s);
  // A frame the container declares that cannot be decoded throws airalign::Error naming it (the next read goes on
  // after it); three in a row end a file, and incomplete() then says so.
  bool gone() const;                      // the last read failed on a stream that had delivered frames: it disappeared
  const std::string& incomplete() const;  // "" or why a video file ended before the frames its container declares
  double fps() const;                     // as the source reports it (0: unknown)
  const std::string& source() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class VideoWriter {
 public:
  // An .avi file of Motion-JPEG frames of width x height at `fps`, written to a temp name and renamed into place
  // by close(); fails naming the file when it cannot be opened.
  VideoWriter(const std::string& path, int width, int height, double fps);
  ~VideoWriter();  // without close(): the temp file is removed
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;
  void write_rgb(const std::vector<uint8_t>& rgb);  // height x width x 3, row-major
  void close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace airalign::io
