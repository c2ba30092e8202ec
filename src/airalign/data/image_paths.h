// Internal to data/: resolving the image paths a label file names (docs/pairuav.md §2).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "airalign/data/index_cache.h"
#include "airalign/data/pairuav.h"

namespace airalign::data::detail {

// Resolves the image paths of one scene: image_root/<value>, then image_root/<basename>, then
// image_root/<parent>/<basename>; for the test split each of them again with the extension replaced by .webp (the
// written extension may differ from the file on disk). Resolved images are appended to the scene's images; every
// folder consulted is remembered, for the cache.
class ImageResolver {
 public:
  // `image_root` ("train_tour") and `image_root_abs` (ROOT/train_tour) must outlive the resolver.
  ImageResolver(Split split, const std::string& image_root, const std::string& image_root_abs, SceneData& scene)
      : split_(split), image_root_(image_root), image_root_abs_(image_root_abs), d_(scene) {}

  // The image id (into SceneData::images), or nullopt with the ROOT-relative candidates tried appended to *tried.
  std::optional<uint32_t> resolve(const std::string& value, std::vector<std::string>* tried);

  // The folders consulted so far, by path.
  std::vector<DirStat> dirs() const;

 private:
  bool dir_exists(const std::string& rel);

  Split split_;
  const std::string& image_root_;
  const std::string& image_root_abs_;
  SceneData& d_;
  std::unordered_map<std::string, uint32_t> memo_;
  std::map<std::string, DirStat> dirs_;
};

}  // namespace airalign::data::detail
