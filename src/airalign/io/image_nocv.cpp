// Images in builds without OpenCV (-DAIRALIGN_WITH_OPENCV=OFF): binary PNM only (io/image_pnm.h), read and written
// by airalign itself; JPEG, PNG and WebP are a clear error that says how to get them.
#include <ATen/ATen.h>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/image.h"
#include "airalign/io/image_pnm.h"
#include "airalign/io/pnm.h"

namespace airalign::io {

namespace {
[[noreturn]] void not_pnm(const std::string& path) {
  fail(
      "{}: this airalign was built without OpenCV and reads only binary PNM images (.ppm, .pgm); rebuild with "
      "-DAIRALIGN_WITH_OPENCV=ON for JPEG, PNG and WebP, or pass tensors (--input)",
      path);
}
}  // namespace

bool image_support_built() {
  return false;
}

ImageSize probe_image(const std::string& path) {
  const std::string bytes = read_image_file(path);
  if (!is_pnm(bytes)) not_pnm(path);
  const auto s = pnm_header_size(bytes);
  if (s.width <= 0 || s.height <= 0) (void)decode_pnm(bytes, path);  // says what is wrong with the header
  return s;
}

at::Tensor load_image(const std::string& path, ImageSize size, ResizeMethod method) {
  const std::string bytes = read_image_file(path);
  if (!is_pnm(bytes)) not_pnm(path);
  return load_pnm_image(path, bytes, size, method);
}

at::Tensor image_from_pixels(const PixelView& px, ImageSize size, ResizeMethod method, const std::string& what) {
  check_pixels(px, what);
  const int64_t stride = px.stride > 0 ? px.stride : px.width * 3;
  auto s = at::empty({px.height, px.width, 3}, at::kFloat);
  float* d = s.data_ptr<float>();
  const float inv = 1.0f / 255.0f;  // as a PNM of maxval 255 is read
  const int r = px.order == ChannelOrder::RGB ? 0 : 2, b = 2 - r;
  for (int64_t y = 0; y < px.height; ++y) {
    const uint8_t* row = px.data + y * stride;
    for (int64_t x = 0; x < px.width; ++x, d += 3) {
      d[0] = static_cast<float>(row[3 * x + r]) * inv;
      d[1] = static_cast<float>(row[3 * x + 1]) * inv;
      d[2] = static_cast<float>(row[3 * x + b]) * inv;
    }
  }
  return resize_image(s.permute({2, 0, 1}).contiguous(), size, method, what);
}

at::Tensor resize_area_image(const at::Tensor& chw, int64_t H, int64_t W, const std::string& what) {
  return resize_area(chw, H, W, what).clamp_(0.0, 1.0);
}

void save_image(const std::string& path, const at::Tensor& rgb, int) {
  if (image_file_extension(path) != ".ppm")
    fail(
        "{}: this airalign was built without OpenCV and writes only .ppm images; rebuild with "
        "-DAIRALIGN_WITH_OPENCV=ON for .png, .jpg and .webp",
        path);
  const at::Tensor u8 = rgb_to_hwc_u8(rgb);
  write_file_atomic(path, encode_ppm(u8.data_ptr<uint8_t>(), u8.size(1), u8.size(0)));
}

}  // namespace airalign::io
