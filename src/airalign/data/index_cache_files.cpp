#include "airalign/data/index_cache_files.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cstdlib>
#include <exception>
#include <filesystem>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"

namespace airalign::data::detail {

std::vector<CacheSlot> cache_slots(const std::string& root, Split split, const IndexOptions& opts) {
  std::error_code ec;
  std::string canon = fs::weakly_canonical(fs::absolute(root, ec), ec).string();
  if (canon.empty()) canon = root;
  auto key_hash = fnv1a(canon.data(), canon.size());
  std::string name = fmt::format("pairuav-index-{:016x}-{}.bin", key_hash, split_name(split));
  std::vector<CacheSlot> slots;
  if (!opts.cache_dir.empty()) {
    slots.push_back({(fs::path(opts.cache_dir) / name).string(), canon, false});
    return slots;
  }
  slots.push_back({(fs::path(root) / (".airalign-index-" + split_name(split) + ".bin")).string(), "", true});
  std::string base;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x)
    base = x;
  else if (const char* h = std::getenv("HOME"); h && *h)
    base = std::string(h) + "/.cache";
  if (!base.empty()) slots.push_back({(fs::path(base) / "airalign" / name).string(), canon, false});
  return slots;
}

std::optional<LoadedCache> read_cache(const std::vector<CacheSlot>& slots, const CacheHeader& base) {
  // The newest, not the first: a stale cache in a read-only ROOT must not shadow a newer one under
  // $XDG_CACHE_HOME.
  std::optional<LoadedCache> best;
  fs::file_time_type best_time{};
  for (const auto& s : slots) {
    std::error_code ec;
    if (!fs::is_regular_file(s.path, ec)) continue;
    auto t = fs::last_write_time(s.path, ec);
    if (ec) continue;
    if (best && t <= best_time) continue;
    std::string bytes;
    try {
      bytes = read_file(s.path);
    } catch (const std::exception& e) {
      spdlog::warn("index cache {}: {}; ignoring it", s.path, describe_exception(e));
      continue;
    }
    auto h = base;
    h.root_key = s.root_key;
    std::string why;
    auto scenes = decode_cache(bytes, h, &why);
    if (!scenes) {
      spdlog::info("index cache {}: {}; rebuilding it", s.path, why);
      continue;
    }
    LoadedCache lc;
    lc.path = s.path;
    for (auto& sd : *scenes) {
      std::string n = sd.name;
      lc.scenes.emplace(std::move(n), std::move(sd));
    }
    best = std::move(lc);
    best_time = t;
  }
  return best;
}

std::string write_cache(const std::vector<CacheSlot>& slots, const CacheHeader& base,
                        const std::vector<const SceneData*>& scenes) {
  for (const auto& s : slots) {
    auto h = base;
    h.root_key = s.root_key;
    try {
      if (!s.in_root) fs::create_directories(fs::path(s.path).parent_path());
      write_file_atomic(s.path, encode_cache(h, scenes));
      return s.path;
    } catch (const std::exception& e) {
      spdlog::info("cannot write the index cache {}: {}{}", s.path, describe_exception(e),
                   &s == &slots.back() ? "" : "; trying the next place");
    }
  }
  spdlog::warn("no index cache could be written: the next run scans the label files again");
  return "";
}

}  // namespace airalign::data::detail
