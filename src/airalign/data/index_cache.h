// Internal to data/: the per-scene records the PairUAV index is built from, and their on-disk cache format.
// Not for other modules (they use pairuav.h).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "airalign/data/pairuav.h"

namespace airalign::data::detail {

constexpr uint32_t kNoId = 0xffffffffu;

// What decides whether a scene folder changed: every label file's name, size, mtime and ctime (ctime cannot be set
// back by tools such as tar or cp -p), folded into a hash, plus the count and total size for the log.
struct Fingerprint {
  uint64_t files = 0, bytes = 0, hash = 0;
  bool operator==(const Fingerprint& o) const { return files == o.files && bytes == o.bytes && hash == o.hash; }
  bool operator!=(const Fingerprint& o) const { return !(*this == o); }
};

// A folder consulted while resolving the scene's image paths (relative to the image root, "" = the root itself).
// Adding or removing a file changes a folder's mtime, so an image that appears or disappears is noticed.
struct DirStat {
  std::string rel;
  bool exists = false;
  int64_t mtime_ns = 0, ctime_ns = 0;
  bool operator==(const DirStat& o) const {
    return rel == o.rel && exists == o.exists && mtime_ns == o.mtime_ns && ctime_ns == o.ctime_ns;
  }
};

struct ScenePair {
  std::string file;                           // label file name inside the scene folder, e.g. "01_33.json"
  uint32_t image_a = kNoId, image_b = kNoId;  // into SceneData::images
  bool has_label = false;
  double heading = 0.0, range = 0.0;
  uint32_t group_id = kNoId, json_id = kNoId;  // into SceneData::ids (row-order overrides), kNoId when absent
};

struct SceneData {
  std::string name;  // folder name, "." for label files directly in the split folder
  Fingerprint fp;
  std::vector<DirStat> dirs;
  std::vector<std::string> images;  // resolved, relative to the image root
  std::vector<std::string> ids;     // group_id / json_id values
  std::vector<ScenePair> pairs;     // by file name
};

struct CacheHeader {
  Split split = Split::Train;
  std::string image_root;  // "train_tour" | "tours" | "test_tour"
  std::string root_key;    // canonical ROOT for caches kept outside ROOT ("" inside ROOT: the data may move)
};

std::string encode_cache(const CacheHeader& h, const std::vector<const SceneData*>& scenes);

// nullopt (and *why) for a cache of another version, split, root or a damaged file; never throws on bad bytes.
std::optional<std::vector<SceneData>> decode_cache(std::string_view bytes, const CacheHeader& expect, std::string* why);

uint64_t fnv1a(const void* data, size_t n, uint64_t h = 0xcbf29ce484222325ull);

}  // namespace airalign::data::detail
