// Stand-ins for builds without OpenCV (-DAIRALIGN_WITH_OPENCV=OFF): clear errors instead of image support.
#include "airalign/common/error.h"
#include "airalign/io/image.h"

namespace airalign::io {

namespace {
[[noreturn]] void no_images(const std::string& path) {
  fail("{}: this airalign was built without image support (OpenCV); rebuild with -DAIRALIGN_WITH_OPENCV=ON or pass "
       "tensors (--input)",
       path);
}
}  // namespace

bool image_support_built() { return false; }

ImageSize probe_image(const std::string& path) { no_images(path); }
at::Tensor load_image(const std::string& path, ImageSize, ResizeMethod) { no_images(path); }
void save_image(const std::string& path, const at::Tensor&, int) { no_images(path); }

}  // namespace airalign::io
