// The feature store: what extraction writes once and training, prediction and evaluation read.
//
//   STORE/manifest.json          settings that define the features (recipe, image size and resize method,
//                                backbone checkpoint name/size/SHA-256 and config, compute and store dtypes, dims,
//                                split, counts, the shard plan, tool version). Identical whichever worker writes it.
//   STORE/pairs.tsv              pair_index, scene, json path, image_a, image_b for every planned pair.
//   STORE/shards/<name>.safetensors
//                                pair_index (I64, the pair's row in the split's official order), f_cam [n, 2·Dc],
//                                f_pts [n, 2·Dp] (F16 by default, or F32), heading and range (F64) when labelled,
//                                skipped_pair_index (I64) for pairs left out by --on-bad-image skip. Its
//                                __metadata__ records what made it: device, compute_dtype, libtorch (workers of
//                                one store may run on other devices or builds; the manifest holds what they share).
//
// Shards are written atomically (temp + rename) and carry the manifest's fingerprint, so a shard file is either
// complete and consistent with the manifest or absent; a rerun skips complete shards and leaves them untouched.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <string>
#include <vector>

#include "airalign/features/store_read.h"

namespace airalign::features {

struct ShardData {
  std::string name;
  at::Tensor pair_index;      // [n] int64
  at::Tensor f_cam, f_pts;    // [n, cam_dim], [n, pts_dim] any float dtype; stored in spec.store_dtype
  at::Tensor heading, range;  // [n] float64 or undefined
  std::vector<SkippedPair> skipped;
  std::string device;  // the device that computed the features ("cpu", "cuda:0"): recorded in the shard, required
};

class StoreWriter {
 public:
  // Creates STORE (manifest.json, pairs.tsv, shards/) or joins an existing one. An existing manifest made with
  // other settings is refused (other weights, image size, recipe, split, selection, ...); stale temp files of
  // killed runs are removed.
  StoreWriter(std::string dir, StoreSpec spec);
  const StoreSpec& spec() const { return spec_; }
  const std::string& dir() const { return dir_; }
  // A shard counts as complete when its file exists, validates, carries this store's fingerprint and holds the
  // planned pairs. Complete shards are never rewritten.
  bool shard_complete(const std::string& name) const;
  void write_shard(const ShardData& d) const;
  // Removes temp files a killed run left for this shard (only this shard's: other workers may be writing theirs).
  void remove_stale_temp(const std::string& name) const;

 private:
  std::string dir_;
  StoreSpec spec_;
};

// The whole store in memory, rows sorted by pair_index.
struct FeatureTable {
  StoreSpec spec;
  at::Tensor pair_index;      // [n] int64
  at::Tensor f_cam, f_pts;    // [n, cam_dim], [n, pts_dim] in the store dtype, CPU
  at::Tensor heading, range;  // [n] float64, undefined without labels
  std::vector<PairRow> rows;  // aligned with pair_index
  std::vector<SkippedPair> skipped;
  // SHA-256 of every shard's name and content checksum, in the plan's order: what the features are, byte for byte
  // (the fingerprint says only what they were made with). A training run records it and a resume compares it. ""
  // in a build without OpenSSL (which cannot check the shards' checksums either).
  std::string content_sha256;
  int64_t size() const { return pair_index.defined() ? pair_index.size(0) : 0; }
  bool has_labels() const { return heading.defined(); }
};

// Loads every shard fully validated (safetensors rules, the manifest's dims/dtype/fingerprint, the planned pair
// set, finite features and labels); refuses a store with missing or inconsistent shards, naming what is wrong.
FeatureTable load_store(const std::string& dir);
// The same with the store's manifest already read (read_manifest(dir)): a store opened once reads it once.
FeatureTable load_store(const std::string& dir, const StoreSpec& spec);

// One shard of a store, validated as load_store validates it (against the manifest, finite values, its content
// checksum), its tensors aliasing the memory-mapped file where their alignment allows (no copy), rows in the
// shard's own order. `name` is a shard of the manifest's plan (the file stem under shards/).
ShardData read_shard(const std::string& dir, const std::string& name);
// The same with the store's manifest already read (read_manifest(dir)), for callers that read several shards.
ShardData read_shard(const std::string& dir, const StoreSpec& spec, const std::string& name);

struct StoreCheck {
  int64_t shards_planned = 0, shards_complete = 0, pairs_planned = 0, pairs_present = 0, pairs_skipped = 0;
  std::vector<std::string> problems;  // one line each; empty = complete and consistent
};
StoreCheck check_store(const std::string& dir);

}  // namespace airalign::features
