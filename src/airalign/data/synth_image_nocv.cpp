// Stand-in for builds without OpenCV (-DAIRALIGN_WITH_OPENCV=OFF): `airalign synth` cannot encode images.
#include "airalign/common/error.h"
#include "airalign/data/synth_render.h"

namespace airalign::data::synth_detail {

bool synth_images_supported() {
  return false;
}

void save_synth_image(const std::string& path, const std::vector<uint8_t>&, int, int, int) {
  fail(
      "{}: airalign synth needs image encoding, but this airalign was built without OpenCV; rebuild with "
      "-DAIRALIGN_WITH_OPENCV=ON",
      path);
}

}  // namespace airalign::data::synth_detail
