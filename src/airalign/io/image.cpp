#include "airalign/io/image.h"

#include <ATen/ATen.h>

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
uint32_t le32(const unsigned char* p) {
  return le16(p) | (le16(p + 2) << 16);
}

bool is_tiff(const unsigned char* p, size_t n) {
  return n >= 8 && ((p[0] == 'I' && p[1] == 'I' && p[3] == 0 && (p[2] == 42 || p[2] == 43)) ||
                    (p[0] == 'M' && p[1] == 'M' && p[2] == 0 && (p[3] == 42 || p[3] == 43)));
}

// A TIFF's first image (the one a decoder reads): ImageWidth (tag 256) and ImageLength (257) of its first IFD, in
// classic TIFF (2-byte entry count, 12-byte entries) or BigTIFF (8-byte count, 20-byte entries, 8-byte offsets).
ImageSize tiff_size(const unsigned char* p, size_t n) {
  const bool le = p[0] == 'I', big = (le ? p[2] : p[3]) == 43;
  auto u16 = [&](size_t o) -> uint64_t { return le ? le16(p + o) : be16(p + o); };
  auto u32 = [&](size_t o) -> uint64_t { return le ? le32(p + o) : be32(p + o); };
  auto u64 = [&](size_t o) -> uint64_t { return le ? (u32(o + 4) << 32) | u32(o) : (u32(o) << 32) | u32(o + 4); };
  if (big && n < 16) return {};
  const uint64_t ifd = big ? u64(8) : u32(4);
  const size_t count_size = big ? 8 : 2, entry_size = big ? 20 : 12, value_at = big ? 12 : 8;
  if (ifd > n || n - ifd < count_size) return {};
  const uint64_t count = big ? u64(ifd) : u16(ifd);
  int64_t w = 0, h = 0;
  for (uint64_t k = 0; k < count; ++k) {
    const uint64_t e = ifd + count_size + entry_size * k;
    if (e > n || n - e < entry_size) break;
    const uint64_t tag = u16(e), type = u16(e + 2);
    // LONG8 (type 16) is BigTIFF's alone: a classic entry's 4-byte value field cannot hold one.
    const uint64_t v = type == 3           ? u16(e + value_at)
                       : type == 4         ? u32(e + value_at)
                       : type == 16 && big ? u64(e + value_at)
                                           : 0;
    const int64_t value = v > (uint64_t{1} << 40) ? (int64_t{1} << 40) : static_cast<int64_t>(v);
    if (tag == 256) w = value;
    if (tag == 257) h = value;
  }
  return {h, w};
}

// A BMP: BITMAPCOREHEADER (12 bytes: 16-bit width and height) or a later info header (32-bit, a negative height
// for rows stored top-down).
ImageSize bmp_size(const unsigned char* p, size_t n) {
  const uint32_t header = le32(p + 14);
  if (header == 12) return {static_cast<int64_t>(le16(p + 20)), static_cast<int64_t>(le16(p + 18))};
  if (n < 26) return {};
  const auto w = static_cast<int32_t>(le32(p + 18)), h = static_cast<int32_t>(le32(p + 22));
  return {h < 0 ? -int64_t{h} : int64_t{h}, w < 0 ? -int64_t{w} : int64_t{w}};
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
bool jpeg_reaches_eoi(const unsigned char* p, size_t n, int64_t& scans) {
  scans = 0;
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
    ++scans;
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

// The formats whose size is read from their header, told apart by their first bytes (one place for both the size
// and the "is it one of them" question).
enum class HeaderFormat { None, Png, Jpeg, Pnm, Tiff, Bmp, WebP };

HeaderFormat header_format(std::string_view bytes) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  if (n >= 8 && bytes.substr(0, 8) == "\x89PNG\r\n\x1a\n") return HeaderFormat::Png;
  if (n >= 4 && p[0] == 0xFF && p[1] == 0xD8) return HeaderFormat::Jpeg;
  if (is_pnm(bytes)) return HeaderFormat::Pnm;
  if (is_tiff(p, n)) return HeaderFormat::Tiff;
  if (n >= 22 && p[0] == 'B' && p[1] == 'M') return HeaderFormat::Bmp;
  if (n >= 12 && bytes.substr(0, 4) == "RIFF" && bytes.substr(8, 4) == "WEBP") return HeaderFormat::WebP;
  return HeaderFormat::None;
}

}  // namespace

ImageSize image_header_size(std::string_view bytes) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  switch (header_format(bytes)) {
    case HeaderFormat::Png:  // signature (8), then the IHDR chunk: length (4), "IHDR", width (4), height (4)
      if (n >= 24 && bytes.substr(12, 4) == "IHDR")
        return {static_cast<int64_t>(be32(p + 20)), static_cast<int64_t>(be32(p + 16))};
      return {};
    case HeaderFormat::Jpeg:
      return jpeg_size(p, n);
    case HeaderFormat::Pnm:
      return pnm_header_size(bytes);
    case HeaderFormat::Tiff:
      return tiff_size(p, n);
    case HeaderFormat::Bmp:
      return bmp_size(p, n);
    case HeaderFormat::WebP: {  // "RIFF" size "WEBP", then a VP8 (lossy), VP8L (lossless) or VP8X (extended) chunk
      if (n < 30) return {};
      auto chunk = bytes.substr(12, 4);
      if (chunk == "VP8X") return {int64_t{le24(p + 27)} + 1, int64_t{le24(p + 24)} + 1};
      if (chunk == "VP8L" && p[20] == 0x2F) {
        uint32_t b = le16(p + 21) | (uint32_t{p[23]} << 16) | (uint32_t{p[24]} << 24);
        return {static_cast<int64_t>(((b >> 14) & 0x3FFF) + 1), static_cast<int64_t>((b & 0x3FFF) + 1)};
      }
      if (chunk == "VP8 " && p[23] == 0x9D && p[24] == 0x01 && p[25] == 0x2A)
        return {static_cast<int64_t>(le16(p + 28) & 0x3FFF), static_cast<int64_t>(le16(p + 26) & 0x3FFF)};
      return {};
    }
    case HeaderFormat::None:
      break;
  }
  return {};
}

bool is_sized_image_format(std::string_view bytes) {
  return header_format(bytes) != HeaderFormat::None;
}

void check_image_header(std::string_view bytes, const std::string& path) {
  const HeaderFormat format = header_format(bytes);
  ImageSize s = image_header_size(bytes);
  if (s.width > 0 && s.height > 0 && s.width > kMaxImagePixels / s.height)  // a PNG's 2^32 x 2^32 overflows the product
    fail(
        "{}: image header declares {}x{} pixels, more than the {} pixel bound (corrupt, or not a camera frame); "
        "refused before decoding",
        path, s.width, s.height, kMaxImagePixels);
  if (format == HeaderFormat::Tiff && (s.width <= 0 || s.height <= 0))
    fail("{}: TIFF whose first image declares no readable width and height; refused before decoding", path);
  if (format != HeaderFormat::Jpeg) return;
  // A JPEG cut short decodes without an error (libjpeg fills the missing rows with grey and warns): refused here.
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  int64_t scans = 0;
  if (!jpeg_reaches_eoi(p, bytes.size(), scans))
    fail("{}: JPEG data truncated or corrupt (its marker stream ends before the end-of-image marker)", path);
  // libjpeg decodes every scan of a progressive file over the whole image: a small file repeating its scans costs
  // minutes (a 171 KB one of 2000 scans at 16384x16384: 78 s). Encoders write about ten.
  if (scans > kMaxJpegScans)
    fail(
        "{}: JPEG with {} scans, more than the {} an image may have (encoders write about ten); refused before "
        "decoding",
        path, scans, kMaxJpegScans);
}

std::optional<std::pair<double, double>> float_image_out_of_scale(const at::Tensor& image) {
  if (!image.is_floating_point() || image.numel() == 0) return std::nullopt;
  const double lo = image.min().item<double>(), hi = image.max().item<double>();
  if (hi > kFloatImageHigh || lo < kFloatImageLow) return std::make_pair(lo, hi);
  return std::nullopt;
}

}  // namespace airalign::io
