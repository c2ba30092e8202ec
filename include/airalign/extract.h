// Feature extraction (`airalign extract`, docs/feature-store.md): π³'s camera and point features of every ordered
// pair of a PairUAV split, written as a feature store. Resumable: a rerun keeps the shards already written. Under a
// cluster launcher each worker takes its share (docs/cluster.md). Needs airalign::airalign.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "airalign/types.h"

namespace airalign {

struct ExtractOptions {
  std::filesystem::path data_root;  // the PairUAV root (docs/pairuav.md)
  Split split = Split::Train;
  std::filesystem::path weights;  // π³ checkpoint
  std::filesystem::path config;   // π³ config JSON; empty: read off the checkpoint
  std::filesystem::path out;      // the store
  int64_t image_size = 448;       // π³ input side, a multiple of 14
  Resize resize = Resize::Area;
  ComputeDtype dtype = ComputeDtype::Auto;
  StoreDtype store_dtype = StoreDtype::F16;
  Device device;
  int64_t batch = 4;  // unordered pairs per decoder batch; 0: the largest that fits the GPU (4 on the CPU)
  // This worker's share {rank, size}; none: from the launcher's environment, else the whole split.
  std::optional<std::pair<int, int>> shard;
  std::vector<std::string> scenes;  // only these scenes (empty: all)
  int64_t pairs_per_scene = 0;      // a subset of each scene's pairs (0: all)
  enum class Subsample { Uniform, Balanced };
  Subsample subsample = Subsample::Uniform;
  uint64_t seed = 0;  // of the subset
  enum class OnBadImage { Error, Skip };
  OnBadImage on_bad_image = OnBadImage::Error;
  int64_t shard_pairs = 2916;  // ordered pairs per shard file at most
  int loader_threads = 0;      // 0: 4 on CUDA, 1 on the CPU
  bool overlap = true;         // decode the next scene and write shards beside the backbone
  bool verify_weights = false;
};

struct ExtractSummary {
  int rank = 0, world = 1;
  int64_t shards_total = 0, shards_mine = 0, shards_already = 0, shards_written = 0;
  int64_t pairs_written = 0, pairs_skipped = 0;
  double seconds = 0, pairs_per_second = 0;
  int64_t batch = 0;  // pairs per decoder batch that ran
};

// Fails (UsageError naming the option) before anything is read or written, airalign::Error on bad input.
ExtractSummary extract(const ExtractOptions& options);

}  // namespace airalign
