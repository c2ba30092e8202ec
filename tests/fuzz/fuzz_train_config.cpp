// libFuzzer target: the training config (io::parse_json_strict then align::TrainConfig::from_json, which validates)
// and one --set override (TrainConfig::set) built from the same bytes. Any byte string must either parse or throw
// airalign::Error. An accepted config must validate, and to_json -> from_json must give the same config.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "airalign/align/config.h"
#include "airalign/common/error.h"
#include "airalign/io/json.h"

namespace {

namespace a = airalign::align;

void round_trip(const a::TrainConfig& c) {
  c.validate("fuzz/config.json (accepted)");
  auto j = c.to_json();
  auto again = a::TrainConfig::from_json(j, "fuzz/config.json (rewritten)");
  if (again.to_json() != j) __builtin_trap();
  // The text form too: what a run directory stores and a resume reads back.
  auto reread = a::TrainConfig::from_json(airalign::io::parse_json_strict(j.dump(), "fuzz/config.json (dumped)"),
                                          "fuzz/config.json (dumped)");
  if (reread.to_json() != j) __builtin_trap();
}

void checked_round_trip(const a::TrainConfig& c) {
  try {
    round_trip(c);
  } catch (const airalign::Error&) {
    __builtin_trap();  // an accepted config must be accepted again
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  bool ok = false;
  a::TrainConfig c;
  try {
    c = a::TrainConfig::from_json(airalign::io::parse_json_strict(text, "fuzz/config.json"), "fuzz/config.json");
    ok = true;
  } catch (const airalign::Error&) {
  }
  if (ok) checked_round_trip(c);
  if (text.find('=') != std::string_view::npos) {
    a::TrainConfig s;
    ok = false;
    try {
      s.set(std::string(text));
      ok = true;
    } catch (const airalign::Error&) {  // UsageError is an airalign::Error
    }
    if (ok) checked_round_trip(s);
  }
  return 0;
}
