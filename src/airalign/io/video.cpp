// io/video.h: through OpenCV's video I/O where the build found it (AIRALIGN_HAVE_VIDEOIO), else errors that say so.
#include "airalign/io/video.h"

#include <chrono>
#include <cmath>
#include <filesystem>

#include <spdlog/spdlog.h>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/config.h"

#if AIRALIGN_HAVE_VIDEOIO
#include <opencv2/core.hpp>
#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#endif

namespace airalign::io {

namespace {
constexpr int kBadInARow = 3;  // undecodable frames in a row after which a video file is taken as cut short
}  // namespace

bool is_live_video_source(const std::string& source) {
  if (source.rfind("file://", 0) == 0) return false;  // a file, named as a URL
  return source.rfind("/dev/video", 0) == 0 || source.find("://") != std::string::npos;
}

#if AIRALIGN_HAVE_VIDEOIO

bool video_available() {
  return true;
}

struct VideoReader::Impl {
  std::string source;
  cv::VideoCapture cap;
  cv::Mat frame;
  double fps = 0;
  int64_t count = 0;     // frames read so far, bad ones included: the next frame's index
  int64_t declared = 0;  // a file's frame count as its container gives it (0: unknown)
  int bad_in_a_row = 0;
  bool gone = false;
  std::string incomplete;
  std::chrono::steady_clock::time_point opened = std::chrono::steady_clock::now();
};

VideoReader::VideoReader(const std::string& source) : impl_(std::make_unique<Impl>()) {
  impl_->source = source;
  // OpenCV logs each backend it tries and fails (GStreamer, FFmpeg, ...) to stderr; our own error says what failed.
  // Its logs stay on at airalign's debug level (-v).
  if (spdlog::get_level() > spdlog::level::debug) cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
  const bool device = source.rfind("/dev/video", 0) == 0;
  const bool file_url = source.rfind("file://", 0) == 0;
  if (!device && !is_live_video_source(source) && !std::filesystem::exists(file_url ? source.substr(7) : source))
    fail("{}: no such file (follow reads a video file, a camera /dev/videoN, a stream URL, an image folder or -)",
         source);
  bool ok = false;
  try {
    if (device) {
      // V4L2 by device number where the name is /dev/videoN, else by path.
      const std::string n = source.substr(10);
      ok = !n.empty() && n.find_first_not_of("0123456789") == std::string::npos
               ? impl_->cap.open(std::stoi(n), cv::CAP_V4L2)
               : impl_->cap.open(source, cv::CAP_V4L2);
    } else {
      // Files and URLs through FFmpeg, else OpenCV's own Motion-JPEG reader: never every backend in turn (CAP_ANY
      // also probes gPhoto2, which enumerates USB devices and leaks what libusb hands it).
      ok = impl_->cap.open(source, cv::CAP_FFMPEG);
      if (!ok) ok = impl_->cap.open(source, cv::CAP_OPENCV_MJPEG);
    }
  } catch (const cv::Exception& e) {
    fail("{}: cannot open as a video: {}", source, e.what());
  }
  if (!ok || !impl_->cap.isOpened())
    fail("{}: cannot open as a video (not a video file OpenCV can read, or no such camera or stream)", source);
  impl_->fps = impl_->cap.get(cv::CAP_PROP_FPS);
  if (!(impl_->fps > 0 && std::isfinite(impl_->fps))) impl_->fps = 0;
  const double declared = is_live_video_source(source) ? 0 : impl_->cap.get(cv::CAP_PROP_FRAME_COUNT);
  if (declared > 0 && declared < 1e12) impl_->declared = static_cast<int64_t>(declared);
}

VideoReader::~VideoReader() = default;

bool VideoReader::read(std::vector<uint8_t>& bgr, int& width, int& height, double& timestamp_s) {
  auto& m = *impl_;
  bool ok = false;
  try {
    ok = m.cap.read(m.frame);
  } catch (const cv::Exception& e) {
    fail("{}: frame {}: {}", m.source, m.count, e.what());
  }
  if (!ok || m.frame.empty()) {
    m.gone = m.count > 0 && is_live_video_source(m.source);
    // A file that fails before the frames its container declares: a frame that cannot be decoded (reported as a
    // bad frame, and the next read goes on after it), or the file is cut short (kBadInARow failures in a row end
    // it, said by incomplete()). A shortfall of a frame or two at the end is a container's estimate, not damage.
    const int64_t short_by = m.declared - m.count;
    if (m.gone) return false;
    if (short_by <= 0 || (m.bad_in_a_row == 0 && short_by <= 2)) {
      if (m.bad_in_a_row > 0)
        m.incomplete = fmt::format("{}: its last {} frames could not be decoded: the file is truncated or corrupt",
                                   m.source, m.bad_in_a_row);
      return false;
    }
    if (++m.bad_in_a_row > kBadInARow) {
      m.incomplete = fmt::format(
          "{}: no frame could be read after frame {} of the {} its container declares: the file is truncated or "
          "corrupt",
          m.source, m.count - m.bad_in_a_row, m.declared);
      return false;
    }
    fail("{}: frame {}: cannot be decoded (a corrupt frame, or the file is cut short)", m.source, m.count++);
  }
  m.bad_in_a_row = 0;
  cv::Mat bgr8;
  if (m.frame.type() == CV_8UC3) {
    bgr8 = m.frame;
  } else if (m.frame.type() == CV_8UC1) {
    cv::cvtColor(m.frame, bgr8, cv::COLOR_GRAY2BGR);
  } else if (m.frame.type() == CV_8UC4) {
    cv::cvtColor(m.frame, bgr8, cv::COLOR_BGRA2BGR);
  } else {
    fail("{}: frame {}: unsupported pixel type {} (expected 8-bit gray, BGR or BGRA)", m.source, m.count,
         m.frame.type());
  }
  if (!bgr8.isContinuous()) bgr8 = bgr8.clone();
  width = bgr8.cols;
  height = bgr8.rows;
  bgr.assign(bgr8.data, bgr8.data + static_cast<size_t>(width) * static_cast<size_t>(height) * 3);
  const double pos_ms = m.cap.get(cv::CAP_PROP_POS_MSEC);
  if (pos_ms > 0 && std::isfinite(pos_ms))
    timestamp_s = pos_ms / 1000.0;
  else if (m.fps > 0)
    timestamp_s = static_cast<double>(m.count) / m.fps;
  else
    timestamp_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - m.opened).count();
  ++m.count;
  return true;
}

bool VideoReader::gone() const {
  return impl_->gone;
}
const std::string& VideoReader::incomplete() const {
  return impl_->incomplete;
}
double VideoReader::fps() const {
  return impl_->fps;
}
const std::string& VideoReader::source() const {
  return impl_->source;
}

struct VideoWriter::Impl {
  std::string path, temp;
  int width = 0, height = 0;
  cv::VideoWriter writer;
  bool closed = false;
};

VideoWriter::VideoWriter(const std::string& path, int width, int height, double fps) : impl_(std::make_unique<Impl>()) {
  auto& m = *impl_;
  m.path = path;
  m.width = width;
  m.height = height;
  if (width < 1 || height < 1 || !(fps > 0))
    fail("{}: cannot write a {}x{} video at {} frames/s", path, width, height, fps);
  // The temp name keeps the .avi extension: OpenCV picks the container by it.
  m.temp = temp_path_for(path).string() + ".avi";
  bool ok = false;
  std::string why;
  try {
    ok = m.writer.open(m.temp, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), fps,
                       cv::Size(width, height), true);
  } catch (const cv::Exception& e) {
    why = e.what();
  }
  if (!ok) {
    // The constructor fails, so no destructor removes what OpenCV may have created.
    m.writer.release();
    std::error_code ec;
    std::filesystem::remove(m.temp, ec);
    fail("{}: cannot open for writing a Motion-JPEG video{}", path, why.empty() ? "" : ": " + why);
  }
}

VideoWriter::~VideoWriter() {
  if (!impl_->closed) {
    impl_->writer.release();
    std::error_code ec;
    std::filesystem::remove(impl_->temp, ec);
  }
}

void VideoWriter::write_rgb(const std::vector<uint8_t>& rgb) {
  auto& m = *impl_;
  if (rgb.size() != static_cast<size_t>(m.width) * static_cast<size_t>(m.height) * 3)
    fail("{}: a frame of {} bytes for a {}x{} video", m.path, rgb.size(), m.width, m.height);
  cv::Mat in(m.height, m.width, CV_8UC3, const_cast<uint8_t*>(rgb.data())), bgr;
  cv::cvtColor(in, bgr, cv::COLOR_RGB2BGR);
  m.writer.write(bgr);
}

void VideoWriter::close() {
  auto& m = *impl_;
  if (m.closed) return;
  m.writer.release();
  fsync_path(m.temp, false);
  std::filesystem::rename(m.temp, m.path);
  m.closed = true;
}

#else  // no OpenCV video I/O in this build

bool video_available() {
  return false;
}

struct VideoReader::Impl {
  std::string source;
};
VideoReader::VideoReader(const std::string& source) : impl_(std::make_unique<Impl>()) {
  fail(
      "{}: this airalign was built without OpenCV's video I/O (install libopencv-videoio-dev and rebuild); an image "
      "folder or - (image paths on standard input) works in every build",
      source);
}
VideoReader::~VideoReader() = default;
bool VideoReader::read(std::vector<uint8_t>&, int&, int&, double&) {
  return false;
}
bool VideoReader::gone() const {
  return false;
}
const std::string& VideoReader::incomplete() const {
  static const std::string none;
  return none;
}
double VideoReader::fps() const {
  return 0;
}
const std::string& VideoReader::source() const {
  return impl_->source;
}

struct VideoWriter::Impl {};
VideoWriter::VideoWriter(const std::string& path, int, int, double) {
  fail("{}: this airalign was built without OpenCV's video I/O (install libopencv-videoio-dev and rebuild)", path);
}
VideoWriter::~VideoWriter() = default;
void VideoWriter::write_rgb(const std::vector<uint8_t>&) {}
void VideoWriter::close() {}

#endif

}  // namespace airalign::io
