#include "airalign/eval/text_lines.h"

#include <cstring>

#include "airalign/common/error.h"

namespace airalign::eval {

void for_each_line(std::string_view text, const std::string& name,
                   const std::function<void(std::string_view, size_t)>& fn) {
  if (const void* nul = std::memchr(text.data(), '\0', text.size())) {
    size_t at = static_cast<const char*>(nul) - text.data();
    std::string_view before = text.substr(0, at);
    size_t line_no = 1;
    for (char c : before) line_no += c == '\n';
    size_t line_start = before.rfind('\n');
    size_t column = line_start == std::string_view::npos ? at + 1 : at - line_start;
    fail("{}:{}:{}: NUL byte (not a text file?)", name, line_no, column);
  }
  size_t pos = 0, line_no = 0;
  while (pos < text.size()) {
    size_t nl = text.find('\n', pos);
    size_t end = nl == std::string_view::npos ? text.size() : nl;
    std::string_view line = text.substr(pos, end - pos);
    if (nl != std::string_view::npos && !line.empty() && line.back() == '\r') line.remove_suffix(1);
    fn(line, ++line_no);
    if (nl == std::string_view::npos) break;
    pos = nl + 1;
  }
}

void check_line_bytes(std::string_view line, const std::string& name, size_t line_no) {
  for (size_t i = 0; i < line.size(); ++i) {
    auto c = static_cast<unsigned char>(line[i]);
    if (c == '\t' || (c >= 0x20 && c < 0x7f)) continue;
    if (i == 0 && line_no == 1 && line.substr(0, 3) == "\xEF\xBB\xBF")
      fail("{}:1:1: UTF-8 byte-order mark at the start of the file (save it as plain ASCII)", name);
    if (c == '\r') fail("{}:{}:{}: carriage return that does not end the line", name, line_no, i + 1);
    fail("{}:{}:{}: invalid character (byte 0x{:02X}): only printable ASCII and tabs are allowed", name, line_no, i + 1,
         c);
  }
}

}  // namespace airalign::eval
