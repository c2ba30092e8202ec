// Images in builds without OpenCV (-DAIRALIGN_WITH_OPENCV=OFF): binary PNM only (io/image_pnm.h), read and written
// by airalign itself; JPEG, PNG and WebP are a clear error that says how to get them.
#include <ATen/ATen.h>

#include <cctype>
#include <filesystem>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/image.h"
#include "airalign/io/image_pnm.h"
#include "airalign/io/pnm.h"

namespace airalign::io {

namespace {
[[noreturn]] void not_pnm(const std::string& path) {
  fail("{}: this airalign was built without OpenCV and reads only binary PNM images (.ppm, .pgm); rebuild with "
       "-DAIRALIGN_WITH_OPENCV=ON for JPEG, PNG and WebP, or pass tensors (--input)",
       path);
}
}  // namespace

bool image_support_built() { return false; }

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

void save_image(const std::string& path, const at::Tensor& rgb, int) {
  std::string ext = std::filesystem::path(path).extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext != ".ppm")
    fail("{}: this airalign was built without OpenCV and writes only .ppm images; rebuild with "
         "-DAIRALIGN_WITH_OPENCV=ON for .png, .jpg and .webp",
         path);
  TORCH_CHECK(rgb.dim() == 3 && rgb.size(0) == 3, "save_image expects [3, H, W]");
  at::Tensor u8 = rgb.scalar_type() == at::kByte ? rgb : (rgb.to(at::kFloat).clamp(0, 1) * 255.0).round().to(at::kByte);
  u8 = u8.permute({1, 2, 0}).contiguous().cpu();
  write_file_atomic(path, encode_ppm(u8.data_ptr<uint8_t>(), u8.size(1), u8.size(0)));
}

}  // namespace airalign::io
