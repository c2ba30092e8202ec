#include "airalign/io/image.h"
#include "airalign/common/error.h"
#include "airalign/io/image_header.h"
#include "airalign/io/pnm.h"

#include <cstdint>
#include <cstring>

namespace airalign::io {

namespace {

uint32_t be16(const unsigned char* p) {
  return (uint32_t{p[0]} << 8) | p[1];
}
uint32_t be32(const unsigned char* p) {
  return (be16(p) << 16) | be16(p + 2);
}
uint32_t le16(const unsigned char* p) {
  return uint32_t{p[0]} | (uint32_t{p[1]} << 8);
}
uint32_t le24(const unsigned char* p) {
  return le16(p) | (uint32_t{p[2]} << 16);
}

ImageSize jpeg_size(const unsigned char* p, size_t n) {
  // Markers after SOI: FF xx [length (2, big-endian, includes itself)] ...; the frame header SOFn holds
  // precision (1), height (2), width (2). Scanning stops at the first SOF or at start of scan.
  size_t i = 2;
  while (i + 4 <= n) {
    if (p[i] != 0xFF) return {};
    unsigned char m = p[i + 1];
    if (m == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    if (m == 0xD8 || (m >= 0xD0 && m <= 0xD7) || m == 0x01) {  // markers without a length
      i += 2;
      continue;
    }
    if (m == 0xDA || m == 0xD9) return {};  // scan data or end before any frame header
    size_t len = be16(p + i + 2);
    if (len < 2) return {};
    bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (i + 9 > n) return {};
      return {static_cast<int64_t>(be16(p + i + 5)), static_cast<int64_t>(be16(p + i + 7))};
    }
    i += 2 + len;
  }
  return {};
}

// Whether a JPEG's marker stream reaches its end-of-image marker after its last scan. Segments with a length (APPn,
// tables, frame and scan headers) are skipped whole, so a thumbnail inside EXIF cannot end the walk; in a scan's
// entropy-coded data a 0xFF byte is followed by 0x00 (a stuffed byte) or a restart marker, anything else is the
// next marker. A file cut short runs out of bytes before EOI.
bool jpeg_reaches_eoi(const unsigned char* p, size_t n) {
  size_t i = 2;  // after SOI
  while (i + 2 <= n) {
    if (p[i] != 0xFF) return false;
    const unsigned char m = p[i + 1];
    if (m == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    if (m == 0xD9) return true;
    if (m == 0xD8 || (m >= 0xD0 && m <= 0xD7) || m == 0x01) {
      i += 2;
      continue;
    }
    if (i + 4 > n) return false;
    i += 2 + be16(p + i + 2);
    if (m != 0xDA) continue;
    // Entropy-coded data up to the next marker.
    while (i < n) {
      const void* ff = std::memchr(p + i, 0xFF, n - i);
      if (ff == nullptr) return false;
      i = static_cast<size_t>(static_cast<const unsigned char*>(ff) - p);
      if (i + 1 >= n) return false;
      const unsigned char next = p[i + 1];
      if (next == 0x00 || (next >= 0xD0 && next <= 0xD7) || next == 0xFF) {
        i += next == 0xFF ? 1 : 2;
        continue;
      }
      break;  // a marker: the walk goes on from it
    }
  }
  return false;
}

}  // namespace

ImageSize image_header_size(std::string_view bytes) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  // PNG: signature (8), then the IHDR chunk: length (4), "IHDR", width (4), height (4), all big-endian.
  if (n >= 24 && bytes.substr(0, 8) == "\x89PNG\r\n\x1a\n" && bytes.substr(12, 4) == "IHDR")
    return {static_cast<int64_t>(be32(p + 20)), static_cast<int64_t>(be32(p + 16))};
  if (n >= 4 && p[0] == 0xFF && p[1] == 0xD8) return jpeg_size(p, n);
  if (is_pnm(bytes)) return pnm_header_size(bytes);
  // WebP: "RIFF" size "WEBP", then a VP8 (lossy), VP8L (lossless) or VP8X (extended) chunk.
  if (n >= 30 && bytes.substr(0, 4) == "RIFF" && bytes.substr(8, 4) == "WEBP") {
    auto chunk = bytes.substr(12, 4);
    if (chunk == "VP8X") return {int64_t{le24(p + 27)} + 1, int64_t{le24(p + 24)} + 1};
    if (chunk == "VP8L" && p[20] == 0x2F) {
      uint32_t b = le16(p + 21) | (uint32_t{p[23]} << 16) | (uint32_t{p[24]} << 24);
      return {static_cast<int64_t>(((b >> 14) & 0x3FFF) + 1), static_cast<int64_t>((b & 0x3FFF) + 1)};
    }
    if (chunk == "VP8 " && p[23] == 0x9D && p[24] == 0x01 && p[25] == 0x2A)
      return {static_cast<int64_t>(le16(p + 28) & 0x3FFF), static_cast<int64_t>(le16(p + 26) & 0x3FFF)};
  }
  return {};
}

void check_image_header(std::string_view bytes, const std::string& path) {
  ImageSize s = image_header_size(bytes);
  if (s.width > 0 && s.height > 0 && s.width * s.height > kMaxImagePixels)
    fail(
        "{}: image header declares {}x{} pixels, more than the {} pixel bound (corrupt, or not a camera frame); "
        "refused before decoding",
        path, s.width, s.height, kMaxImagePixels);
  // A JPEG cut short decodes without an error (libjpeg fills the missing rows with grey and warns): refused here.
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  if (bytes.size() >= 4 && p[0] == 0xFF && p[1] == 0xD8 && !jpeg_reaches_eoi(p, bytes.size()))
    fail("{}: JPEG data truncated or corrupt (its marker stream ends before the end-of-image marker)", path);
}

}  // namespace airalign::io
