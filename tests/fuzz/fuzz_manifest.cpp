// libFuzzer target: a feature store's manifest.json (io::parse_json_strict then features::StoreSpec::from_manifest)
// and its pairs.tsv (features::parse_pairs_tsv); every input goes to both readers. Any byte string must either
// parse or throw airalign::Error. A manifest that reads must survive to_manifest -> from_manifest with the same
// settings and shard names; a pairs.tsv that reads must have increasing non-negative pair indices.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "airalign/common/error.h"
#include "airalign/features/store.h"
#include "airalign/io/json.h"

namespace {

namespace f = airalign::features;

void manifest(std::string_view text) {
  f::StoreSpec s;
  try {
    auto j = airalign::io::parse_json_strict(text, "fuzz/manifest.json");
    s = f::StoreSpec::from_manifest(j, "fuzz/manifest.json");
  } catch (const airalign::Error&) {
    return;
  }
  s.fingerprint_value = s.fingerprint();
  auto again = f::StoreSpec::from_manifest(s.to_manifest(), "fuzz/manifest.json (rewritten)");
  if (again.settings() != s.settings() || again.shards.size() != s.shards.size()) __builtin_trap();
  for (size_t i = 0; i < s.shards.size(); ++i)
    if (again.shards[i].name != s.shards[i].name || again.shards[i].scene != s.shards[i].scene) __builtin_trap();
}

void pairs(std::string_view text) {
  try {
    auto rows = f::parse_pairs_tsv(text, "fuzz/pairs.tsv");
    for (size_t i = 0; i < rows.size(); ++i) {
      if (rows[i].pair_index < 0) __builtin_trap();
      if (i > 0 && rows[i].pair_index <= rows[i - 1].pair_index) __builtin_trap();
    }
  } catch (const airalign::Error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  manifest(text);
  pairs(text);
  return 0;
}
