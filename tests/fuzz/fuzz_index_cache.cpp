// libFuzzer target: the PairUAV index cache reader (data::detail::decode_cache), which must turn any damaged file
// into "no cache" (nullopt) and never throw, crash or allocate from an unchecked count.
//
// The cache carries a checksum, which random bytes almost never match, so the first input byte picks the mode:
// even: the rest is the body after the magic, and the target appends the checksum (the fuzzer explores the record
// decoding); odd: the rest is the whole file as is (magic and checksum checks). A decoded cache must re-encode to
// bytes that decode to the same re-encoding (encode_cache is decode_cache's inverse).
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "airalign/data/index_cache.h"

namespace {

namespace d = airalign::data::detail;

constexpr char kMagic[] = "AIRALIGN-PAIRUAV-INDEX\n";

std::string with_checksum(std::string body) {
  uint64_t h = d::fnv1a(body.data(), body.size());
  for (int i = 0; i < 8; ++i) body.push_back(static_cast<char>((h >> (8 * i)) & 0xff));
  return body;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  std::string_view rest(reinterpret_cast<const char*>(data) + 1, size - 1);
  std::string bytes = (data[0] & 1) ? std::string(rest) : with_checksum(std::string(kMagic) + std::string(rest));
  d::CacheHeader expect;
  expect.split = airalign::data::Split::Train;
  expect.image_root = "train_tour";
  expect.root_key = "";
  std::string why;
  auto scenes = d::decode_cache(bytes, expect, &why);
  if (!scenes) {
    if (why.empty()) __builtin_trap();  // a refusal always says why
    return 0;
  }
  std::vector<const d::SceneData*> ptrs;
  for (const auto& s : *scenes) ptrs.push_back(&s);
  std::string again = d::encode_cache(expect, ptrs);
  auto back = d::decode_cache(again, expect, &why);
  if (!back || back->size() != scenes->size()) __builtin_trap();
  std::vector<const d::SceneData*> ptrs2;
  for (const auto& s : *back) ptrs2.push_back(&s);
  if (d::encode_cache(expect, ptrs2) != again) __builtin_trap();
  return 0;
}
