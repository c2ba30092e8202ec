// libFuzzer target: result.txt parsing (eval's submission reader). Any byte string must either parse or throw
// airalign's error type; nothing else (no crash, no other exception, no read out of bounds).
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "airalign/common/error.h"
#include "airalign/eval/result_txt.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    auto rows = airalign::eval::parse_result_txt(text, "fuzz/result.txt");
    if (rows.heading.size() != rows.range.size()) __builtin_trap();
  } catch (const airalign::Error&) {
  }
  return 0;
}
