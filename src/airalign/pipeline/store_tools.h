// The feature store's controller for its own tools: `airalign features check` (is a store complete and consistent)
// and the Python module's FeatureStore (a store opened once, read whole or shard by shard, as tensors). Reads only;
// every read validates what it reads (features/store.h) and fails naming the file.
#pragma once

#include <ATen/core/Tensor.h>
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "airalign/features/store.h"

namespace airalign::pipeline {

// What `features check` reports: the store's counts and its problems, one line each (none: complete).
struct StoreCheckReport {
  std::string store;
  features::StoreCheck check;
  bool complete() const { return check.problems.empty(); }
  // Keys: store, complete, shards_planned, shards_complete, pairs_planned, pairs_present, pairs_skipped, problems.
  nlohmann::json json() const;
  // The counts on one line, each problem on its own, then the verdict; ends with a newline.
  std::string text() const;
};
StoreCheckReport check_features(const std::string& store);

// Rows of a store or of one shard: pair_index [n] int64, f_cam [n, cam_dim] and f_pts [n, pts_dim] in the store's
// dtype, heading and range [n] float64 (undefined in a store without labels). CPU tensors.
struct FeatureRows {
  at::Tensor pair_index, f_cam, f_pts, heading, range;
};

// A store whose manifest and pairs.tsv are read and validated once, at construction.
class StoreReader {
 public:
  explicit StoreReader(std::string store);
  FeatureRows all() const;  // every shard, rows sorted by pair_index (against the manifest read at construction)
  FeatureRows shard(const std::string& name) const;  // one shard of the plan, rows in the shard's order
  const std::vector<features::PairRow>& pairs() const { return spec_.pairs; }
  std::vector<std::string> shard_names() const;

 private:
  std::string dir_;
  features::StoreSpec spec_;
};

}  // namespace airalign::pipeline
