#include "airalign/data/image_paths.h"

#include <algorithm>

#include "airalign/data/folder_listing.h"

namespace airalign::data::detail {

std::optional<uint32_t> ImageResolver::resolve(const std::string& value, std::vector<std::string>* tried) {
  auto it = memo_.find(value);
  if (it != memo_.end()) {  // a failure is reported once per scene by the caller
    if (it->second == kNoId) return std::nullopt;
    return it->second;
  }
  std::vector<std::string> cands;
  auto add = [&](const std::string& c) {
    if (std::find(cands.begin(), cands.end(), c) == cands.end()) cands.push_back(c);
  };
  std::string base = base_of(value), parent = base_of(parent_of(value));
  add(value);
  add(base);
  if (!parent.empty()) add(parent + "/" + base);
  if (split_ == Split::Test) {
    size_t n = cands.size();
    for (size_t i = 0; i < n; ++i) {
      const std::string& c = cands[i];
      auto slash = c.find_last_of('/');
      auto dot = c.find_last_of('.');
      std::string stem =
          (dot == std::string::npos || (slash != std::string::npos && dot < slash)) ? c : c.substr(0, dot);
      add(stem + ".webp");
    }
  }
  for (const auto& c : cands) {
    if (dir_exists(parent_of(c)) && is_regular_file(image_root_abs_ + "/" + c)) {
      auto id = static_cast<uint32_t>(d_.images.size());
      d_.images.push_back(c);
      memo_[value] = id;
      return id;
    }
  }
  memo_[value] = kNoId;
  if (tried)
    for (const auto& c : cands) tried->push_back(join_rel(image_root_, c));
  return std::nullopt;
}

std::vector<DirStat> ImageResolver::dirs() const {
  std::vector<DirStat> v;
  for (const auto& [rel, d] : dirs_) v.push_back(d);
  return v;
}

// Records the folder (and, when it is missing, its parents up to one that exists: creating the folder changes
// that parent's mtime).
bool ImageResolver::dir_exists(const std::string& rel) {
  auto it = dirs_.find(rel);
  if (it != dirs_.end()) return it->second.exists;
  DirStat d = stat_dir(join_rel(image_root_abs_, rel), rel);
  dirs_[rel] = d;
  if (!d.exists && !rel.empty()) dir_exists(parent_of(rel));
  return d.exists;
}

}  // namespace airalign::data::detail
