#include <ATen/ATen.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <string_view>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/image.h"
#include "airalign/io/image_header.h"
#include "airalign/io/image_pnm.h"

namespace airalign::io {

bool image_support_built() {
  return true;
}

namespace {

cv::Mat decode(const std::string& path, int flags) {
  std::string bytes = read_image_file(path);
  if (!is_sized_image_format(bytes))
    fail(
        "{}: cannot decode image: not a JPEG, PNG, WebP, PNM, TIFF or BMP file (the formats whose size is checked "
        "before decoding)",
        path);
  cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8UC1, bytes.data());
  cv::Mat img;
  try {
    img = cv::imdecode(raw, flags);
  } catch (const cv::Exception& e) {
    fail("{}: cannot decode image: {}", path, e.what());
  } catch (const std::bad_alloc&) {
    fail("{}: out of memory decoding the image", path);
  }
  if (img.empty()) fail("{}: cannot decode image (corrupt, truncated or not JPEG/PNG/WebP/PNM/TIFF/BMP)", path);
  return img;
}

}  // namespace

ImageSize probe_image(const std::string& path) {
  cv::Mat img = decode(path, cv::IMREAD_COLOR);
  return {img.rows, img.cols};
}

namespace {

// Decoded or caller's RGB pixels (8 or 16 bit) to [3, H, W] float32 in [0, 1]: the one conversion of both paths.
at::Tensor from_rgb(const cv::Mat& rgb, ImageSize size, ResizeMethod method) {
  const double scale = rgb.depth() == CV_16U ? 1.0 / 65535.0 : rgb.depth() == CV_8U ? 1.0 / 255.0 : 1.0;
  const int H = size.height > 0 ? static_cast<int>(size.height) : rgb.rows;
  const int W = size.width > 0 ? static_cast<int>(size.width) : rgb.cols;
  cv::Mat f;
  if (method == ResizeMethod::Area || (H == rgb.rows && W == rgb.cols)) {
    rgb.convertTo(f, CV_32FC3, scale);
    if (H != rgb.rows || W != rgb.cols) {
      cv::Mat r;
      cv::resize(f, r, cv::Size(W, H), 0, 0, cv::INTER_AREA);
      f = r;
    }
    auto t = at::from_blob(f.data, {H, W, 3}, at::kFloat).permute({2, 0, 1}).clone();
    return t.clamp_(0.0, 1.0);
  }
  rgb.convertTo(f, CV_32FC3, scale);
  auto t = at::from_blob(f.data, {1, f.rows, f.cols, 3}, at::kFloat).permute({0, 3, 1, 2}).contiguous();
  auto r = at::_upsample_bicubic2d_aa(t, {H, W}, /*align_corners=*/false, c10::nullopt, c10::nullopt);
  return r.squeeze(0).clamp_(0.0, 1.0).contiguous();
}

}  // namespace

at::Tensor load_image(const std::string& path, ImageSize size, ResizeMethod method) {
  cv::Mat img = decode(path, cv::IMREAD_COLOR | cv::IMREAD_ANYDEPTH);
  // Floating-point images (TIFF, EXR) are taken as values in [0, 1]; NaN or infinity would reach the model.
  if ((img.depth() == CV_32F || img.depth() == CV_64F) && !cv::checkRange(img))
    fail("{}: image holds NaN or infinite values", path);
  try {
    cv::Mat rgb;
    cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB);
    return from_rgb(rgb, size, method);
  } catch (const cv::Exception& e) {  // an allocation of the full-size float image, named (it named no file)
    fail("{}: cannot convert or resize the decoded {}x{} image: {}", path, img.cols, img.rows, e.what());
  } catch (const std::bad_alloc&) {
    fail("{}: out of memory converting the decoded {}x{} image", path, img.cols, img.rows);
  }
}

at::Tensor image_from_pixels(const PixelView& px, ImageSize size, ResizeMethod method, const std::string& what) {
  check_pixels(px, what);
  const size_t step = px.stride > 0 ? static_cast<size_t>(px.stride) : static_cast<size_t>(cv::Mat::AUTO_STEP);
  // OpenCV only reads the caller's buffer here (cvtColor and convertTo write new matrices).
  const cv::Mat view(static_cast<int>(px.height), static_cast<int>(px.width), CV_8UC3, const_cast<uint8_t*>(px.data),
                     step);
  if (px.order == ChannelOrder::RGB) return from_rgb(view, size, method);
  cv::Mat rgb;
  cv::cvtColor(view, rgb, cv::COLOR_BGR2RGB);
  return from_rgb(rgb, size, method);
}

at::Tensor resize_area_image(const at::Tensor& chw, int64_t H, int64_t W, const std::string&) {
  auto hwc = chw.permute({1, 2, 0}).contiguous();
  const cv::Mat view(static_cast<int>(hwc.size(0)), static_cast<int>(hwc.size(1)), CV_32FC3, hwc.data_ptr());
  return from_rgb(view, {H, W}, ResizeMethod::Area);  // scale 1 for float32, as a float file's values
}

void save_image(const std::string& path, const at::Tensor& rgb, int quality) {
  const at::Tensor u8 = rgb_to_hwc_u8(rgb);
  cv::Mat m(static_cast<int>(u8.size(0)), static_cast<int>(u8.size(1)), CV_8UC3, u8.data_ptr());
  cv::Mat bgr;
  cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
  const std::string ext = image_file_extension(path);
  std::vector<int> params;
  if (ext == ".jpg" || ext == ".jpeg")
    params = {cv::IMWRITE_JPEG_QUALITY, quality};
  else if (ext == ".webp")
    params = {cv::IMWRITE_WEBP_QUALITY, quality};
  else if (ext != ".png" && ext != ".ppm")
    fail("{}: unsupported image extension '{}' (use .png, .jpg, .jpeg, .webp or .ppm)", path, ext);
  std::vector<uchar> buf;
  if (!cv::imencode(ext, bgr, buf, params)) fail("{}: cannot encode image", path);
  write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(buf.data()), buf.size()));
}

}  // namespace airalign::io
