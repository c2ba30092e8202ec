// The image path that needs no OpenCV (binary PNM, airalign's own area resize) against OpenCV's, and the PNM codec
// on well-formed and broken files.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/config.h"
#include "airalign/io/image.h"
#include "airalign/io/image_header.h"
#include "airalign/io/image_pnm.h"
#include "airalign/io/pnm.h"
#include "test_util.h"

#if AIRALIGN_HAVE_OPENCV
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#endif

namespace airalign::io {
namespace {

// A smooth RGB test card with some texture, as 8-bit interleaved bytes.
std::vector<uint8_t> card(int64_t w, int64_t h) {
  std::vector<uint8_t> b(static_cast<size_t>(w * h * 3));
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        b[static_cast<size_t>((y * w + x) * 3 + c)] =
            static_cast<uint8_t>((x * 7 + y * 3 + c * 40 + (x * y) % 17 * 5) % 256);
  return b;
}

TEST(Pnm, RoundTripAndHeaderForms) {
  auto rgb = card(5, 3);
  const std::string ppm = encode_ppm(rgb.data(), 5, 3);
  EXPECT_TRUE(is_pnm(ppm));
  EXPECT_EQ(pnm_header_size(ppm).width, 5);
  EXPECT_EQ(pnm_header_size(ppm).height, 3);
  EXPECT_EQ(image_header_size(ppm).width, 5);  // the pixel bound sees PNM headers too
  auto img = decode_pnm(ppm, "card.ppm");
  ASSERT_EQ(img.channels, 3);
  ASSERT_EQ(img.maxval, 255);
  for (size_t k = 0; k < rgb.size(); ++k) ASSERT_EQ(img.samples[k], rgb[k]) << k;
  // comments, other whitespace, 16-bit grey (big-endian)
  std::string pgm = "P5 # a comment\n2\t1 # another\r\n1000\n";
  pgm += std::string("\x03\xE8\x01\xF4", 4);
  auto g = decode_pnm(pgm, "g.pgm");
  EXPECT_EQ(g.channels, 1);
  EXPECT_EQ(g.samples, (std::vector<uint16_t>{1000, 500}));
  // grey is repeated to three channels and divided by maxval
  test::TempDir tmp;
  test::write_file(tmp.path() / "g.pgm", pgm);
  auto t = load_pnm_image(tmp.str("g.pgm"), pgm, {0, 0}, ResizeMethod::Area);
  ASSERT_EQ(t.sizes(), (at::IntArrayRef{3, 1, 2}));
  EXPECT_FLOAT_EQ(t[2][0][1].item<float>(), 0.5f);
}

TEST(Pnm, BrokenFilesAreRefusedNamingTheFile) {
  const std::string good = encode_ppm(card(4, 4).data(), 4, 4);
  auto err = [](const std::string& bytes) { return test::error_of([&] { decode_pnm(bytes, "x.ppm"); }); };
  EXPECT_NE(err("P6\n4 4\n255\n" + std::string(10, 'a')).find("x.ppm: PNM data truncated"), std::string::npos);
  EXPECT_NE(err("P6\n4 4\n0\n").find("maxval 0"), std::string::npos);
  EXPECT_NE(err("P6\n4 four\n255\n").find("malformed PNM header"), std::string::npos);
  EXPECT_NE(err("P3\n1 1\n255\n0 0 0\n").find("not a binary PNM"), std::string::npos);
  EXPECT_NE(err("P6\n0 4\n255\n").find("0x4 pixels"), std::string::npos);
  EXPECT_NE(err("P6\n70000 70000\n255\n").find("pixel bound"), std::string::npos);
  EXPECT_NE(err("P5\n1 1\n100\n\xC8").find("exceeds maxval"), std::string::npos);
  EXPECT_NE(err("P6\n4 4\n2147483649\n").find("out of range"), std::string::npos);
  EXPECT_EQ(err(good + "trailing bytes"), "(no error)");
  // a header cut short reads as no size, never past the bytes
  for (size_t n = 0; n < 10; ++n) EXPECT_EQ(pnm_header_size(good.substr(0, n)).width, 0) << n;
}

TEST(ResizeArea, IsTheMeanOfTheCoveredSourceArea) {
  // 3 -> 2 columns: out0 = (a + b/2) / 1.5, out1 = (b/2 + c) / 1.5
  auto x = at::tensor({1.0f, 4.0f, 10.0f}).view({1, 1, 3});
  auto r = resize_area(x, 1, 2, "row");
  EXPECT_NEAR(r[0][0][0].item<float>(), (1.0 + 2.0) / 1.5, 1e-6);
  EXPECT_NEAR(r[0][0][1].item<float>(), (2.0 + 10.0) / 1.5, 1e-6);
  EXPECT_THROW(resize_area(x, 2, 3, "row"), Error);  // enlarging is OpenCV's
}

#if AIRALIGN_HAVE_OPENCV
// airalign's PNM reader and area resize give what OpenCV gives for the same file: the synthetic scenes of a build
// without OpenCV are the same images. Tolerance 2e-6: OpenCV sums in float32, ours in float64 rounded once.
TEST(PnmPath, MatchesOpenCvOnTheSameFile) {
  test::TempDir tmp;
  struct Case {
    int64_t w, h, W, H;
  };
  for (auto c : std::vector<Case>{
           {37, 29, 13, 11}, {64, 48, 32, 24}, {640, 480, 448, 448}, {50, 50, 50, 50}, {90, 60, 28, 28}}) {
    const auto path = tmp.str("card.ppm");
    auto rgb = card(c.w, c.h);
    test::write_file(path, encode_ppm(rgb.data(), c.w, c.h));
    const std::string bytes = read_image_file(path);
    for (auto m : {ResizeMethod::Area, ResizeMethod::BicubicAA}) {
      // a build with OpenCV resizes with OpenCV everywhere: airalign's own area resize (a build without it) is
      // called by name here
      auto ours = m == ResizeMethod::Area
                      ? resize_area(load_pnm_image(path, bytes, {0, 0}, m), c.H, c.W, path).clamp_(0.0, 1.0)
                      : load_pnm_image(path, bytes, {c.H, c.W}, m);
      auto cv = load_image(path, {c.H, c.W}, m);  // OpenCV decodes PPM itself
      ASSERT_EQ(ours.sizes(), cv.sizes());
      EXPECT_LE((ours - cv).abs().max().item<float>(), 2e-6)
          << c.w << "x" << c.h << " -> " << c.W << "x" << c.H << " " << resize_method_name(m);
    }
    auto s = probe_image(path);
    EXPECT_EQ(s.width, c.w);
    EXPECT_EQ(s.height, c.h);
  }
  // and save_image writes .ppm through OpenCV with the bytes our encoder writes
  auto t = at::rand({3, 7, 9});
  save_image(tmp.str("o.ppm"), t);
  auto u8 = (t * 255.0).round().to(at::kByte).permute({1, 2, 0}).contiguous();
  EXPECT_EQ(test::slurp(tmp.path() / "o.ppm"), encode_ppm(u8.data_ptr<uint8_t>(), 9, 7));
}

// A float image the caller holds is resized as a decoded file of the same values is: bit for bit, shrinking or
// enlarging (a smaller float frame was refused, "needs OpenCV's interpolation", while 8-bit pixels of the same size
// were enlarged).
TEST(ResizeImage, AFloatImageIsResizedAsTheFileOfTheSameValues) {
  test::TempDir tmp;
  auto rgb = card(21, 17);
  const auto path = tmp.str("card.png");
  const cv::Mat m(17, 21, CV_8UC3, rgb.data());
  cv::Mat bgr;
  cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
  ASSERT_TRUE(cv::imwrite(path, bgr));
  const auto values = load_image(path, {0, 0});  // [3, 17, 21], k / 255
  for (const ImageSize size : {ImageSize{9, 14}, ImageSize{40, 56}, ImageSize{17, 30}}) {
    const auto from_file = load_image(path, size, ResizeMethod::Area);
    const auto from_tensor = resize_image(values, size, ResizeMethod::Area, "t");
    ASSERT_EQ(from_tensor.sizes(), from_file.sizes());
    EXPECT_TRUE(at::equal(from_tensor, from_file)) << size.width << "x" << size.height;
    // the same for a double tensor of those values, and a non-contiguous one
    EXPECT_TRUE(at::equal(resize_image(values.to(at::kDouble), size, ResizeMethod::Area, "t"), from_file));
    EXPECT_TRUE(at::equal(
        resize_image(values.transpose(1, 2).contiguous().transpose(1, 2), size, ResizeMethod::Area, "t"), from_file));
  }
}

// A JPEG cut short decodes without an error in libjpeg (grey rows and a warning): refused from its marker stream.
// Whole files pass in every form a camera or an encoder writes: baseline, progressive (several scans), with restart
// markers, and with bytes after the end-of-image marker.
TEST(ImageFile, JpegCutShortIsRefusedWholeOnesInEveryFormPass) {
  test::TempDir tmp;
  auto rgb = card(96, 64);
  const cv::Mat m(64, 96, CV_8UC3, rgb.data());
  struct Form {
    const char* name;
    std::vector<int> params;
  };
  for (const auto& f : std::vector<Form>{{"baseline", {cv::IMWRITE_JPEG_QUALITY, 90}},
                                         {"progressive", {cv::IMWRITE_JPEG_PROGRESSIVE, 1}},
                                         {"restarts", {cv::IMWRITE_JPEG_RST_INTERVAL, 2}}}) {
    SCOPED_TRACE(f.name);
    std::vector<uchar> buf;
    ASSERT_TRUE(cv::imencode(".jpg", m, buf, f.params));
    const std::string whole(buf.begin(), buf.end());
    const auto ok = tmp.str(std::string(f.name) + ".jpg");
    test::write_file(ok, whole);
    EXPECT_EQ(load_image(ok, {64, 96}).size(2), 96);
    test::write_file(ok, whole + std::string(100, '\0') + "trailer");
    EXPECT_EQ(load_image(ok, {64, 96}).size(2), 96);
    for (size_t keep : {whole.size() - 2, whole.size() * 2 / 3, whole.size() / 3}) {
      const auto cut = tmp.str(std::string(f.name) + "-cut.jpg");
      test::write_file(cut, whole.substr(0, keep));
      const auto e = test::error_of([&] { (void)load_image(cut, {64, 96}); });
      EXPECT_NE(e.find(cut + ": JPEG data truncated or corrupt"), std::string::npos) << keep << ": " << e;
    }
  }
}

TEST(ImageFile, FloatImagesWithNanOrInfinityAreRefused) {
  test::TempDir tmp;
  cv::Mat f(8, 8, CV_32FC3, cv::Scalar(0.25, 0.5, 0.75));
  const auto good = tmp.str("good.tiff");
  const std::vector<int> raw = {cv::IMWRITE_TIFF_COMPRESSION, 1};  // OpenCV's default for float RGB is lossy LogLuv
  ASSERT_TRUE(cv::imwrite(good, f, raw));
  EXPECT_NEAR(load_image(good, {8, 8})[1][3][3].item<float>(), 0.5f, 1e-6);
  for (float bad : {std::nanf(""), std::numeric_limits<float>::infinity()}) {
    f.at<cv::Vec3f>(2, 5)[1] = bad;
    const auto p = tmp.str("bad.tiff");
    ASSERT_TRUE(cv::imwrite(p, f, raw));
    const auto e = test::error_of([&] { (void)load_image(p, {8, 8}); });
    EXPECT_NE(e.find(p + ": image holds NaN or infinite values"), std::string::npos) << e;
  }
}
#endif

}  // namespace
}  // namespace airalign::io
