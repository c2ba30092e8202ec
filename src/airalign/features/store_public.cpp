// The torch-free half of the public feature-store reader (airalign/feature_store.h); read_store_features, which
// needs libtorch, is in pipeline/public_api.cpp.
#include "airalign/feature_store.h"

#include "airalign/features/store_read.h"

namespace airalign {

StoreInfo read_store_info(const std::filesystem::path& store) {
  const features::StoreSpec spec = features::read_manifest(store.string());
  StoreInfo i;
  // from_manifest has checked each of these holds a canonical text form.
  i.split = parse_split(spec.split);
  i.feature_recipe = spec.feature_recipe;
  i.image_height = spec.image_height;
  i.image_width = spec.image_width;
  i.resize = parse_resize(spec.resize_method);
  i.backbone_sha256 = spec.backbone_sha256;
  i.compute_dtype = parse_compute_dtype(spec.compute_dtype);
  i.store_dtype = parse_store_dtype(spec.store_dtype);
  i.cam_dim = spec.cam_dim;
  i.pts_dim = spec.pts_dim;
  i.labels = spec.labels;
  i.pairs = spec.pairs.size();
  i.shards = spec.shards.size();
  i.fingerprint = spec.fp();
  return i;
}

std::vector<StorePair> read_store_pairs(const std::filesystem::path& store) {
  std::vector<StorePair> out;
  for (const auto& r : features::read_manifest(store.string()).pairs)
    out.push_back({r.pair_index, r.scene, r.json_path, r.image_a, r.image_b});
  return out;
}

StoreLabels read_store_labels(const std::filesystem::path& store) {
  features::StoreLabels l = features::load_store_labels(store.string());
  return {std::move(l.pair_index), std::move(l.heading), std::move(l.range)};
}

}  // namespace airalign
