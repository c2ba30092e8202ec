// Internal to data/: where the index cache (index_cache.h) lives, reading the newest valid one and writing it back.
#pragma once

#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "airalign/data/index_cache.h"
#include "airalign/data/pairuav.h"

namespace airalign::data::detail {

// One place the cache of a split may live.
struct CacheSlot {
  std::string path;
  std::string root_key;  // "" for the cache inside ROOT
  bool in_root = false;
};

// The places, in the order a write tries them: opts.cache_dir alone when given, else ROOT, then
// $XDG_CACHE_HOME/airalign (or ~/.cache/airalign) under a name derived from the canonical ROOT.
std::vector<CacheSlot> cache_slots(const std::string& root, Split split, const IndexOptions& opts);

struct LoadedCache {
  std::string path;
  std::unordered_map<std::string, SceneData> scenes;  // by scene folder name
};

// Of the caches that exist and are valid for `base` (its root_key set per slot), the newest; nullopt when none.
// A cache that cannot be read or decoded is logged and skipped.
std::optional<LoadedCache> read_cache(const std::vector<CacheSlot>& slots, const CacheHeader& base);

// Writes the cache to the first slot that takes it; its path, or "" (logged) when none does.
std::string write_cache(const std::vector<CacheSlot>& slots, const CacheHeader& base,
                        const std::vector<const SceneData*>& scenes);

}  // namespace airalign::data::detail
