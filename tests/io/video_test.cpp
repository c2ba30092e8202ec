// io/video.h: a Motion-JPEG video written and read back (sizes, count, colours within JPEG's error, timestamps),
// and the errors: a missing file, a file that is no video, a build without OpenCV's video I/O.
#include "airalign/io/video.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <tuple>
#include <vector>

#include "airalign/error.h"

#include "test_util.h"

namespace airalign::io {
namespace {

namespace fs = std::filesystem;

TEST(Video, LiveSourcesAreCamerasAndUrls) {
  EXPECT_TRUE(is_live_video_source("/dev/video0"));
  EXPECT_TRUE(is_live_video_source("rtsp://drone.local/cam"));
  EXPECT_TRUE(is_live_video_source("http://10.0.0.2:8080/stream.mjpg"));
  EXPECT_FALSE(is_live_video_source("flight.avi"));
  EXPECT_FALSE(is_live_video_source("/data/dev/video.mp4"));
  EXPECT_FALSE(is_live_video_source("file:///data/flight.avi"));
}

// A Motion-JPEG .avi of n frames of noise (so that every frame's JPEG data is large), and where each frame's JPEG
// starts in the file.
std::vector<size_t> write_noise_video(const std::string& path, int n) {
  const int w = 64, h = 48;
  VideoWriter vw(path, w, h, 10.0);
  uint32_t x = 12345;
  for (int k = 0; k < n; ++k) {
    std::vector<uint8_t> rgb(static_cast<size_t>(w * h * 3));
    for (auto& b : rgb) b = static_cast<uint8_t>((x = x * 1664525u + 1013904223u) >> 24);
    vw.write_rgb(rgb);
  }
  vw.close();
  const std::string bytes = test::slurp(path);
  std::vector<size_t> soi;
  for (size_t i = bytes.find("\xff\xd8\xff"); i != std::string::npos; i = bytes.find("\xff\xd8\xff", i + 3))
    soi.push_back(i);
  return soi;
}

TEST(Video, ACorruptFrameIsReportedAndACutFileSaysSo) {
  if (!video_available()) GTEST_SKIP() << "no OpenCV video I/O in this build";
  test::TempDir tmp;
  const int n = 8;
  const auto path = tmp.str("clip.avi");
  const auto soi = write_noise_video(path, n);
  ASSERT_EQ(soi.size(), static_cast<size_t>(n));
  std::string bytes = test::slurp(path);
  auto read_all = [](const std::string& p, std::vector<std::string>& errors) {
    VideoReader vr(p);
    std::vector<uint8_t> bgr;
    int w = 0, h = 0, good = 0;
    double ts = 0;
    for (int guard = 0; guard < 100; ++guard) {
      try {
        if (!vr.read(bgr, w, h, ts)) break;
        ++good;
      } catch (const Error& e) {
        errors.push_back(e.what());
      }
    }
    return std::make_pair(good, vr.incomplete());
  };

  // Frame 3's JPEG data zeroed (its chunk kept): that frame is an error naming it, the frames after it are read.
  std::string zeroed = bytes;
  std::fill(zeroed.begin() + static_cast<std::ptrdiff_t>(soi[3]),
            zeroed.begin() + static_cast<std::ptrdiff_t>(soi[4] - 8), '\0');
  test::write_file(tmp.path() / "zeroed.avi", zeroed);
  std::vector<std::string> errors;
  auto [good, incomplete] = read_all(tmp.str("zeroed.avi"), errors);
  EXPECT_EQ(good, n - 1);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("zeroed.avi: frame 3: cannot be decoded"), std::string::npos) << errors[0];
  EXPECT_EQ(incomplete, "");

  // Cut before frame 4's chunk: four frames, then three errors and the end, said by incomplete().
  test::write_file(tmp.path() / "cut.avi", bytes.substr(0, soi[4] - 8));
  errors.clear();
  std::tie(good, incomplete) = read_all(tmp.str("cut.avi"), errors);
  EXPECT_EQ(good, 4);
  EXPECT_EQ(errors.size(), 3u);
  EXPECT_NE(incomplete.find("after frame 3 of the 8 its container declares"), std::string::npos) << incomplete;
  EXPECT_NE(incomplete.find("truncated or corrupt"), std::string::npos) << incomplete;

  // The whole file: every frame, no error.
  errors.clear();
  std::tie(good, incomplete) = read_all(path, errors);
  EXPECT_EQ(good, n);
  EXPECT_TRUE(errors.empty());
  EXPECT_EQ(incomplete, "");
}

TEST(Video, WrittenFramesReadBackInOrder) {
  test::TempDir tmp;
  const auto path = tmp.str("clip.avi");
  if (!video_available()) {
    EXPECT_NE(test::error_of([&] { VideoWriter w(path, 32, 24, 10); }).find("without OpenCV's video I/O"),
              std::string::npos);
    EXPECT_NE(test::error_of([&] { VideoReader r(path); }).find("without OpenCV's video I/O"), std::string::npos);
    GTEST_SKIP() << "this build has no OpenCV video I/O: only its errors are checked";
  }
  // Frame k: a flat colour (R, G, B) = (40 k, 200 - 30 k, 90), so that order and channel order both show.
  const int w = 32, h = 24, n = 6;
  {
    VideoWriter vw(path, w, h, 10.0);
    for (int k = 0; k < n; ++k) {
      std::vector<uint8_t> rgb(static_cast<size_t>(w * h * 3));
      for (size_t p = 0; p < rgb.size(); p += 3) {
        rgb[p] = static_cast<uint8_t>(40 * k);
        rgb[p + 1] = static_cast<uint8_t>(200 - 30 * k);
        rgb[p + 2] = 90;
      }
      vw.write_rgb(rgb);
    }
    EXPECT_FALSE(fs::exists(path)) << "visible before close()";
    vw.close();
  }
  ASSERT_TRUE(fs::exists(path));
  EXPECT_EQ(test::count_files(tmp.path()), 1u) << "a temp file left beside the video";
  VideoReader vr(path);
  EXPECT_NEAR(vr.fps(), 10.0, 1e-6);
  std::vector<uint8_t> bgr;
  int rw = 0, rh = 0, k = 0;
  double ts = -1, last = -1;
  while (vr.read(bgr, rw, rh, ts)) {
    ASSERT_LT(k, n);
    EXPECT_EQ(rw, w);
    EXPECT_EQ(rh, h);
    ASSERT_EQ(bgr.size(), static_cast<size_t>(w * h * 3));
    const size_t mid = static_cast<size_t>((h / 2 * w + w / 2) * 3);
    EXPECT_NEAR(bgr[mid + 2], 40 * k, 6) << "R of frame " << k;  // BGR order
    EXPECT_NEAR(bgr[mid + 1], 200 - 30 * k, 6) << "G of frame " << k;
    EXPECT_NEAR(bgr[mid + 0], 90, 6) << "B of frame " << k;
    EXPECT_GT(ts, last);
    EXPECT_NEAR(ts, k / 10.0, 0.101);
    last = ts;
    ++k;
  }
  EXPECT_EQ(k, n);
  EXPECT_FALSE(vr.gone()) << "a file that ends is not a stream that went away";
}

TEST(Video, MissingOrForeignFilesAreClearErrors) {
  test::TempDir tmp;
  if (!video_available()) GTEST_SKIP() << "no OpenCV video I/O in this build";
  const auto missing = tmp.str("none.avi");
  auto e = test::error_of([&] { VideoReader r(missing); });
  EXPECT_NE(e.find(missing), std::string::npos) << e;
  EXPECT_NE(e.find("no such file"), std::string::npos) << e;
  const auto junk = tmp.str("junk.avi");
  test::write_file(junk, std::string(4096, 'x'));
  e = test::error_of([&] { VideoReader r(junk); });
  EXPECT_NE(e.find(junk), std::string::npos) << e;
  EXPECT_NE(e.find("cannot open as a video"), std::string::npos) << e;
  e = test::error_of([&] { VideoWriter w(tmp.str("no/such/dir/x.avi"), 16, 16, 10); });
  EXPECT_NE(e.find("x.avi"), std::string::npos) << e;
  // OpenCV refuses below 1 frame/s after it has made the temp file: nothing may be left of it.
  const auto before = test::count_files(tmp.path());
  e = test::error_of([&] { VideoWriter w(tmp.str("slow.avi"), 16, 16, 0.5); });
  EXPECT_NE(e.find("slow.avi: cannot open for writing"), std::string::npos) << e;
  EXPECT_EQ(test::count_files(tmp.path()), before) << "a temp file was left beside slow.avi";
}

}  // namespace
}  // namespace airalign::io
