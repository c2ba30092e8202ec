// Image decoding to RGB float [0, 1], with an antialiased resize: through OpenCV (JPEG, PNG, WebP, PNM, TIFF, BMP;
// docs/method.md §2.1) in builds
// with AIRALIGN_WITH_OPENCV; without it, binary PNM only (io/image_pnm.h), and every other format fails with a clear
// message (the core needs no OpenCV).
#pragma once

#include "airalign/types.h"

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <optional>
#include <string>
#include <utility>

namespace airalign::io {

// How images are resized to π³'s input: the public choice (airalign/types.h). Area: OpenCV INTER_AREA, pixel-area
// averaging when no axis grows (the default; with one axis growing OpenCV uses its two-tap enlarging rule on both,
// docs/method.md §2.1); BicubicAA: antialiased bicubic (PIL-style, a = -0.5), by libtorch's kernel, clamped to [0, 1].
using ResizeMethod = Resize;
inline ResizeMethod parse_resize_method(const std::string& s) {
  return parse_resize(s);
}  // "area" | "bicubic-aa"
inline std::string resize_method_name(ResizeMethod m) {
  return to_string(m);
}

// The largest side images are resized to for π³: the bound of extract's, pi3's and reconstruct's --image-size, and
// of the image_size a training store records.
inline constexpr int64_t kMaxImageSide = 14000;

struct ImageSize {
  int64_t height = 0, width = 0;
};

// Decodes `path` and resizes it to height x width: [3, H, W] float32 RGB in [0, 1]. A missing, unreadable or
// corrupt file is an airalign::Error that names the file. height/width 0 keep the decoded size.
at::Tensor load_image(const std::string& path, ImageSize size, ResizeMethod method = ResizeMethod::Area);

// An 8-bit, 3-channel image in memory (a camera frame, a decoded video frame): `height` rows of `width` pixels, row
// r starting at data + r * stride (stride 0: width * 3, rows packed). Not owned; read only during the call.
enum class ChannelOrder { RGB, BGR };
struct PixelView {
  const uint8_t* data = nullptr;
  int64_t width = 0, height = 0, stride = 0;
  ChannelOrder order = ChannelOrder::RGB;
};

// `pixels` converted and resized exactly as load_image converts and resizes a decoded file of the same pixels:
// [3, H, W] float32 RGB in [0, 1]. A null buffer, a size of 0 or a stride shorter than a row fails naming `what`.
at::Tensor image_from_pixels(const PixelView& pixels, ImageSize size, ResizeMethod method = ResizeMethod::Area,
                             const std::string& what = "image");

// A float [3, h, w] RGB image in [0, 1] resized to `size` by `method` (area: OpenCV's INTER_AREA, as load_image
// resizes a decoded file; in a build without OpenCV airalign's exact rewrite of it, shrinking only; bicubic-aa:
// libtorch's kernel), clamped to [0, 1]; returned as is when it already has that size.
at::Tensor resize_image(const at::Tensor& chw, ImageSize size, ResizeMethod method, const std::string& what);

// A float RGB image holds values in [0, 1]; one spanning beyond [kFloatImageLow, kFloatImageHigh] is of another
// scale (8-bit values as floats, an image normalised a second time) and would be clamped to a nearly white or black
// frame, or run through π³ as it is, without a word. Its [min, max] when so, nothing otherwise (or when empty).
inline constexpr double kFloatImageLow = -0.5, kFloatImageHigh = 2.0;
std::optional<std::pair<double, double>> float_image_out_of_scale(const at::Tensor& image);

// Reads only the header to report the stored size (throws like load_image on a bad file).
ImageSize probe_image(const std::string& path);

// Encodes [3, H, W] float [0, 1] (or uint8) RGB to a file whose extension picks the format (.png, .jpg/.jpeg,
// .webp, .ppm; without OpenCV .ppm only); `quality` for JPEG/WebP. Written atomically.
void save_image(const std::string& path, const at::Tensor& rgb, int quality = 92);

// Whether this build decodes JPEG, PNG and WebP (OpenCV); binary PNM is read by every build.
bool image_support_built();

}  // namespace airalign::io
