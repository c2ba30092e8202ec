// Binary PNM images (P5 grey, P6 RGB; maxval 1..65535, 16-bit samples big-endian): the lossless format airalign
// reads and writes without OpenCV (a build for a GPU node that has no OpenCV still extracts synthetic scenes). Written
// by hand because the format is a short text header followed by raw samples; OpenCV reads the same files in builds
// that have it. Torch-free: the codec only moves bytes.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "airalign/io/image.h"

namespace airalign::io {

struct PnmImage {
  int64_t width = 0, height = 0;
  int channels = 0;               // 1 (P5) or 3 (P6)
  int maxval = 0;                 // 1..65535
  std::vector<uint16_t> samples;  // height x width x channels, row-major
};

// Whether the bytes start like a binary PNM ("P5" or "P6" followed by whitespace).
bool is_pnm(std::string_view bytes);

// The width and height a binary PNM header declares, or {0, 0} when the bytes are not one or the header is cut
// short or malformed. Never reads past the bytes given.
ImageSize pnm_header_size(std::string_view bytes);

// Decodes a whole binary PNM. A malformed header, a maxval outside 1..65535, a size over kMaxImagePixels or too few
// sample bytes is an airalign::Error naming `what`. Bytes after the samples are ignored, as other readers do.
PnmImage decode_pnm(std::string_view bytes, const std::string& what);

// P6, maxval 255, from interleaved 8-bit RGB (height x width x 3).
std::string encode_ppm(const uint8_t* rgb, int64_t width, int64_t height);

}  // namespace airalign::io
