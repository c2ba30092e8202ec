#include "airalign/io/pnm.h"

#include <cctype>

#include "airalign/common/error.h"
#include "airalign/io/image_header.h"

namespace airalign::io {

namespace {

struct Header {
  int channels = 0;
  int64_t width = 0, height = 0, maxval = 0;
  size_t data = 0;  // offset of the first sample byte
  std::string problem;
};

// "P5"/"P6", then width, height and maxval as decimal numbers separated by whitespace, where a '#' starts a comment
// that runs to the end of its line; exactly one whitespace byte ends the header.
Header parse_header(std::string_view b) {
  Header h;
  if (b.size() < 3 || b[0] != 'P' || (b[1] != '5' && b[1] != '6') || !std::isspace(static_cast<unsigned char>(b[2]))) {
    h.problem = "not a binary PNM (P5 or P6)";
    return h;
  }
  h.channels = b[1] == '5' ? 1 : 3;
  size_t i = 2;
  int64_t values[3] = {0, 0, 0};
  for (int v = 0; v < 3; ++v) {
    for (;;) {  // whitespace and comments before the number
      while (i < b.size() && std::isspace(static_cast<unsigned char>(b[i]))) ++i;
      if (i < b.size() && b[i] == '#') {
        while (i < b.size() && b[i] != '\n' && b[i] != '\r') ++i;
        continue;
      }
      break;
    }
    if (i >= b.size() || !std::isdigit(static_cast<unsigned char>(b[i]))) {
      h.problem = "malformed PNM header (expected width, height and maxval)";
      return h;
    }
    int64_t x = 0;
    while (i < b.size() && std::isdigit(static_cast<unsigned char>(b[i]))) {
      x = x * 10 + (b[i] - '0');
      if (x > (int64_t{1} << 31)) {
        h.problem = "PNM header value out of range";
        return h;
      }
      ++i;
    }
    values[v] = x;
  }
  if (i >= b.size() || !std::isspace(static_cast<unsigned char>(b[i]))) {
    h.problem = "malformed PNM header (no whitespace after maxval)";
    return h;
  }
  h.width = values[0];
  h.height = values[1];
  h.maxval = values[2];
  h.data = i + 1;
  return h;
}

}  // namespace

bool is_pnm(std::string_view bytes) {
  return bytes.size() >= 3 && bytes[0] == 'P' && (bytes[1] == '5' || bytes[1] == '6') &&
         std::isspace(static_cast<unsigned char>(bytes[2]));
}

ImageSize pnm_header_size(std::string_view bytes) {
  if (!is_pnm(bytes)) return {};
  Header h = parse_header(bytes);
  if (!h.problem.empty()) return {};
  return {h.height, h.width};
}

PnmImage decode_pnm(std::string_view bytes, const std::string& what) {
  Header h = parse_header(bytes);
  if (!h.problem.empty()) fail("{}: {}", what, h.problem);
  if (h.width <= 0 || h.height <= 0) fail("{}: PNM image of {}x{} pixels", what, h.width, h.height);
  if (h.width * h.height > kMaxImagePixels)
    fail("{}: PNM header declares {}x{} pixels, more than the {} pixel bound", what, h.width, h.height,
         kMaxImagePixels);
  if (h.maxval < 1 || h.maxval > 65535) fail("{}: PNM maxval {} is outside 1..65535", what, h.maxval);
  const int bytes_per = h.maxval < 256 ? 1 : 2;
  const size_t n = static_cast<size_t>(h.width * h.height * h.channels);
  const size_t need = n * static_cast<size_t>(bytes_per);
  if (bytes.size() - h.data < need)
    fail("{}: PNM data truncated: {} bytes of samples for a {}x{} image that needs {}", what, bytes.size() - h.data,
         h.width, h.height, need);
  PnmImage img;
  img.width = h.width;
  img.height = h.height;
  img.channels = h.channels;
  img.maxval = static_cast<int>(h.maxval);
  img.samples.resize(n);
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data() + h.data);
  for (size_t k = 0; k < n; ++k) {
    const uint16_t s = bytes_per == 1 ? p[k] : static_cast<uint16_t>((p[2 * k] << 8) | p[2 * k + 1]);
    if (s > h.maxval) fail("{}: PNM sample {} exceeds maxval {}", what, s, h.maxval);
    img.samples[k] = s;
  }
  return img;
}

std::string encode_ppm(const uint8_t* rgb, int64_t width, int64_t height) {
  if (width <= 0 || height <= 0) fail("encode_ppm: image of {}x{} pixels", width, height);
  std::string out = fmt::format("P6\n{} {}\n255\n", width, height);
  out.append(reinterpret_cast<const char*>(rgb), static_cast<size_t>(width * height * 3));
  return out;
}

}  // namespace airalign::io
