// Reading a feature store (`airalign extract --out STORE`, docs/feature-store.md): what it was made with, its pairs,
// its labels, and (with the libtorch part, airalign::airalign) its features. Every read validates what it reads
// (manifest, pairs.tsv, each shard's checksum and values) and fails with airalign::Error naming the file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "airalign/types.h"

namespace airalign {

struct StoreInfo {
  Split split = Split::Train;
  std::string feature_recipe;  // what the features are (pi3.cam_more_mlps+point_dec_patch_mean.v1)
  int64_t image_height = 0, image_width = 0;
  Resize resize = Resize::Area;
  std::string backbone_sha256;                     // of the π³ checkpoint the features came from
  ComputeDtype compute_dtype = ComputeDtype::F32;  // π³'s dtype (never Auto: the one that ran)
  StoreDtype store_dtype = StoreDtype::F16;        // the features' rounding on disk
  int64_t cam_dim = 0, pts_dim = 0;  // widths of f_cam and f_pts per ordered pair (source and target concatenated)
  bool labels = false;               // heading and range present (a train split)
  size_t pairs = 0, shards = 0;
  std::string fingerprint;  // SHA-256 of the settings and the pair list (what a training run records)
};
// A manifest field that holds none of its type's text forms fails with airalign::Error naming the manifest.
StoreInfo read_store_info(const std::filesystem::path& store);

struct StorePair {
  int64_t pair_index = 0;
  std::string scene, json_path, image_a, image_b;  // image_a: the source view, image_b: the target
};
std::vector<StorePair> read_store_pairs(const std::filesystem::path& store);

// The labels of a labelled store in pairs.tsv order (every shard validated; features not read).
struct StoreLabels {
  std::vector<int64_t> pair_index;
  std::vector<double> heading_deg, range_m;
};
StoreLabels read_store_labels(const std::filesystem::path& store);

// The whole store in float32, rows in pair-index order: cam is rows × cam_dim, pts rows × pts_dim, row-major.
// heading_deg/range_m are empty for a store without labels. Needs airalign::airalign (libtorch).
struct StoreFeatures {
  std::vector<int64_t> pair_index;
  int64_t cam_dim = 0, pts_dim = 0;
  std::vector<float> cam, pts;
  std::vector<double> heading_deg, range_m;
};
StoreFeatures read_store_features(const std::filesystem::path& store);

}  // namespace airalign
