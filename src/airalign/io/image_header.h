// Image sizes from file headers, read before any decoder runs: decoding allocates height x width x channels
// before the first pixel is read, and that size comes from the file. No OpenCV needed.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "airalign/io/image.h"

namespace airalign::io {

// Images claiming more pixels than this are refused from their header. 2^28 pixels (16384 x 16384) is far above
// any camera frame PairUAV or a drone produces.
inline constexpr int64_t kMaxImagePixels = int64_t{1} << 28;

// The width and height a PNG, JPEG, WebP or binary PNM file declares in its header (no decoding), or {0, 0} when the
// bytes are none of these or too short to tell. Never reads past the bytes given.
ImageSize image_header_size(std::string_view bytes);

// Throws airalign::Error naming `path` when the header declares more than kMaxImagePixels pixels, or when a JPEG's
// marker stream ends before its end-of-image marker (a file cut short, which libjpeg would decode with grey rows).
void check_image_header(std::string_view bytes, const std::string& path);

}  // namespace airalign::io
