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

// Progressive JPEGs with more scans than this are refused from their marker stream (libjpeg-turbo's tools offer the
// same guard, -maxscans, against files that repeat scans to cost decoding time).
inline constexpr int64_t kMaxJpegScans = 500;

// The width and height a PNG, JPEG, WebP, binary PNM, TIFF (its first image) or BMP file declares in its header (no
// decoding), or {0, 0} when the bytes are none of these or too short to tell. Never reads past the bytes given.
ImageSize image_header_size(std::string_view bytes);

// Whether the bytes start like one of the formats above: the only ones decoded (OpenCV reads others, such as OpenEXR
// or JPEG 2000, whose declared size airalign cannot bound before the decoder allocates it).
bool is_sized_image_format(std::string_view bytes);

// Throws airalign::Error naming `path` when the header declares more than kMaxImagePixels pixels, when a JPEG's
// marker stream ends before its end-of-image marker (a file cut short, which libjpeg would decode with grey rows),
// or when a JPEG has more than kMaxJpegScans scans.
void check_image_header(std::string_view bytes, const std::string& path);

}  // namespace airalign::io
