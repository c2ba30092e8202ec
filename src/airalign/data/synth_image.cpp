// Image output of `airalign synth`: the renderer's bytes through io::save_image (without OpenCV, .ppm only).
#include <ATen/ATen.h>

#include "airalign/common/error.h"
#include "airalign/data/synth_render.h"
#include "airalign/io/image.h"

namespace airalign::data::synth_detail {

void save_synth_image(const std::string& path, const std::vector<uint8_t>& rgb, int width, int height, int quality) {
  if (rgb.size() != static_cast<size_t>(width) * static_cast<size_t>(height) * 3)
    fail("{}: internal error: {} bytes for a {}x{} RGB image", path, rgb.size(), width, height);
  auto hwc = at::from_blob(const_cast<uint8_t*>(rgb.data()), {height, width, 3}, at::kByte);
  io::save_image(path, hwc.permute({2, 0, 1}), quality);  // save_image makes it contiguous itself
}

}  // namespace airalign::data::synth_detail
