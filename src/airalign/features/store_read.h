// Reading a feature store without libtorch (the layout is described in features/store.h): the manifest, pairs.tsv,
// shard validation and the labels, which is all `airalign eval` needs of a store.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace airalign::features {

inline constexpr const char* kStoreFormat = "airalign-feature-store";
inline constexpr int kStoreFormatVersion = 2;  // 2: backbone.config_source; recipe, config, selection required

struct PairRow {
  int64_t pair_index = 0;
  std::string scene, json_path, image_a, image_b;
  bool is_self() const { return image_a == image_b; }
};

struct ShardPlan {
  std::string name;                 // file stem under shards/
  std::string scene;                // every pair of a shard belongs to one scene
  std::vector<int64_t> pair_index;  // planned pairs, in write order
};

// Everything the manifest records. `settings()` is the part that must agree between workers and reruns.
struct StoreSpec {
  std::string split;  // "train" | "test"
  std::string feature_recipe;
  nlohmann::json recipe_detail = nlohmann::json::object();
  int64_t image_height = 448, image_width = 448;
  std::string resize_method = "area";
  std::string backbone_file;
  uint64_t backbone_size = 0;
  std::string backbone_sha256;
  nlohmann::json backbone_config = nlohmann::json::object();
  std::string backbone_config_source;  // where the π³ config came from (pi3/config_resolve.h ResolvedConfig::source)
  std::string compute_dtype = "f32";
  std::string store_dtype = "f16";
  int64_t cam_dim = 0, pts_dim = 0;  // widths of f_cam and f_pts (2 × the per-view widths)
  bool labels = false;
  nlohmann::json selection = nlohmann::json::object();  // scenes / pairs_per_scene / subsample / seed
  std::vector<ShardPlan> shards;
  std::vector<PairRow> pairs;  // rows of pairs.tsv, sorted by pair_index

  nlohmann::json to_manifest() const;
  static StoreSpec from_manifest(const nlohmann::json& j, const std::string& what);
  // Settings (no counts-free fields are left out: two specs with equal settings describe the same store).
  nlohmann::json settings() const;
  std::string fingerprint() const;  // SHA-256 of settings() + pairs.tsv (the pair list and the shard plan)
  // fingerprint() computed once (by StoreWriter / read_manifest): hashing pairs.tsv of 2M pairs is not free.
  std::string fingerprint_value;
  const std::string& fp() const;
};

struct SkippedPair {
  int64_t pair_index;
  std::string image, reason;
};

// Only the labels of a labelled store (pair_index, heading, range; every shard validated, features not read), for
// `airalign eval`. tsv_line: each row's line in pairs.tsv. Fails for a store without labels.
struct StoreLabels {
  std::vector<int64_t> pair_index;
  std::vector<double> heading, range;
  std::vector<size_t> tsv_line;
};
StoreLabels load_store_labels(const std::string& dir);

StoreSpec read_manifest(const std::string& dir);
std::string shard_path(const std::string& dir, const std::string& name);
std::vector<PairRow> read_pairs_tsv(const std::string& path);
// pairs.tsv's text; `what` names the file in errors.
std::vector<PairRow> parse_pairs_tsv(std::string_view text, const std::string& what);

}  // namespace airalign::features
