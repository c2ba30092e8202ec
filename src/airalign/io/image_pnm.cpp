#include "airalign/io/image_pnm.h"

#include <ATen/ATen.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/image_header.h"
#include "airalign/io/pnm.h"

namespace airalign::io {

std::string image_file_extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

at::Tensor rgb_to_hwc_u8(const at::Tensor& rgb) {
  TORCH_CHECK(rgb.dim() == 3 && rgb.size(0) == 3, "save_image expects [3, H, W], got ", rgb.sizes());
  at::Tensor u8 = rgb.scalar_type() == at::kByte ? rgb : (rgb.to(at::kFloat).clamp(0, 1) * 255.0).round().to(at::kByte);
  return u8.permute({1, 2, 0}).contiguous().cpu();
}

std::string read_image_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    std::error_code link_ec;
    if (std::filesystem::is_symlink(std::filesystem::symlink_status(path, link_ec)))
      fail("{}: image not found: a symbolic link whose target {}", path,
           ec ? "cannot be reached (" + ec.message() + ")" : "is missing");
    fail("{}: image not found", path);
  }
  if (!std::filesystem::is_regular_file(path, ec)) fail("{}: not a regular file", path);
  std::string bytes = read_file(path);
  if (bytes.empty()) fail("{}: image file is empty", path);
  if (bytes.size() > static_cast<size_t>(INT32_MAX))
    fail("{}: image file of {} bytes is too large", path, bytes.size());
  check_image_header(bytes, path);  // a pixel bound before the decoder allocates what the header claims
  return bytes;
}

namespace {

// [m, n]: row i averages source cells [i*n/m, (i+1)*n/m), each cell weighted by the part of it covered.
at::Tensor area_weights(int64_t n, int64_t m) {
  std::vector<double> w(static_cast<size_t>(m * n), 0.0);
  const double scale = static_cast<double>(n) / static_cast<double>(m);
  for (int64_t i = 0; i < m; ++i) {
    const double a = static_cast<double>(i) * scale, b = static_cast<double>(i + 1) * scale;
    for (auto j = static_cast<int64_t>(a); j < n && static_cast<double>(j) < b; ++j) {
      const double cover = std::min(b, static_cast<double>(j + 1)) - std::max(a, static_cast<double>(j));
      if (cover > 0) w[static_cast<size_t>(i * n + j)] = cover / scale;
    }
  }
  return at::tensor(w, at::kDouble).view({m, n});
}

}  // namespace

at::Tensor resize_area(const at::Tensor& chw, int64_t H, int64_t W, const std::string& what) {
  const int64_t h = chw.size(1), w = chw.size(2);
  if (H == h && W == w) return chw;
  if (H > h || W > w)
    fail(
        "{}: resizing {}x{} up to {}x{} with the area method needs OpenCV's interpolation (this build has no "
        "OpenCV); use --resize bicubic-aa or a source at least as large",
        what, w, h, W, H);
  // In float64, then rounded once: OpenCV accumulates in float32; the difference is at float32 rounding.
  auto x = chw.to(at::kDouble);
  auto out = at::matmul(at::matmul(area_weights(h, H), x), area_weights(w, W).t());
  return out.to(at::kFloat).contiguous();
}

at::Tensor load_pnm_image(const std::string& path, const std::string& bytes, ImageSize size, ResizeMethod method) {
  PnmImage img = decode_pnm(bytes, path);
  auto s = at::empty({img.height, img.width, img.channels}, at::kFloat);
  const float inv = 1.0f / static_cast<float>(img.maxval);
  float* d = s.data_ptr<float>();
  for (size_t k = 0; k < img.samples.size(); ++k) d[k] = static_cast<float>(img.samples[k]) * inv;
  auto chw = s.permute({2, 0, 1});
  if (img.channels == 1) chw = chw.expand({3, img.height, img.width});
  return resize_image(chw.contiguous(), size, method, path);
}

at::Tensor resize_image(const at::Tensor& chw, ImageSize size, ResizeMethod method, const std::string& what) {
  if (chw.dim() != 3 || chw.size(0) != 3 || !at::isFloatingType(chw.scalar_type()))
    fail("{}: an image must be a float [3, H, W] RGB tensor in [0, 1], got {} {}", what,
         fmt::format("[{}]", fmt::join(chw.sizes().vec(), ", ")), c10::toString(chw.scalar_type()));
  const int64_t h = chw.size(1), w = chw.size(2);
  if (h == 0 || w == 0) fail("{}: image size {}x{} is empty", what, w, h);
  const int64_t H = size.height > 0 ? size.height : h;
  const int64_t W = size.width > 0 ? size.width : w;
  if (H == h && W == w) return chw;
  if (method == ResizeMethod::Area) return resize_area_image(chw.to(at::kFloat).cpu(), H, W, what);
  auto r = at::_upsample_bicubic2d_aa(chw.to(at::kFloat).unsqueeze(0), {H, W}, /*align_corners=*/false, c10::nullopt,
                                      c10::nullopt);
  return r.squeeze(0).clamp_(0.0, 1.0).contiguous();
}

void check_pixels(const PixelView& px, const std::string& what) {
  if (px.width <= 0 || px.height <= 0) fail("{}: image size {}x{} is empty", what, px.width, px.height);
  if (px.data == nullptr) fail("{}: no pixel buffer (null data)", what);
  if (px.width > kMaxImagePixels / px.height)  // the product itself could overflow
    fail("{}: {}x{} is more than the {} pixels an image may have", what, px.width, px.height, kMaxImagePixels);
  if (px.stride != 0 && px.stride < px.width * 3)
    fail("{}: row stride {} is shorter than a row of {} RGB pixels ({} bytes)", what, px.stride, px.width,
         px.width * 3);
}

}  // namespace airalign::io
