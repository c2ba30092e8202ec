// `airalign extract`: the extraction controller. It reads a PairUAV split, plans its ordered pairs into shards,
// takes this worker's share (--shard, or the launcher's rank and size: docs/cluster.md), decodes each scene's
// images on loader threads, runs the feature engine (features/extract.h) and writes the store
// (docs/feature-store.md). A killed run resumes: shards already written and checked are kept.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "airalign/data/pairuav.h"
#include "airalign/types.h"

namespace airalign::pipeline {

struct ExtractOptions {
  std::string data_root;
  data::Split split = data::Split::Train;
  std::string weights, config, out;
  int64_t image_size = 448;
  Resize resize = Resize::Area;
  ComputeDtype dtype = ComputeDtype::Auto;  // auto: bf16 where native, else f32
  StoreDtype store_dtype = StoreDtype::F16;
  Device device;
  int64_t batch = 4;  // unordered pairs per decoder batch (and images per encoder batch); 0: auto (auto_batch)
  std::optional<std::pair<int, int>> shard;  // {i, N}; none: from the launcher's environment (resolve_rank), else 0/1
  std::vector<std::string> scenes;
  int64_t pairs_per_scene = 0;
  data::SubsampleMode subsample = data::SubsampleMode::Uniform;
  uint64_t seed = 0;
  enum class OnBadImage { Error, Skip };  // skip: record the pairs of a bad image as skipped and go on
  OnBadImage on_bad_image = OnBadImage::Error;
  int64_t shard_pairs = 2916;  // ordered pairs per shard file at most
  int loader_threads = 0;      // threads decoding the next scene's images; 0: 4 on CUDA, 1 on the CPU
  bool overlap = true;         // false (--no-overlap): decode each scene and write each shard in line with the backbone
  bool verify_weights = false;  // hash the whole checkpoint even when the hash cache knows it (common/hash_cache.h)

  // Fails (UsageError) naming the option and the value when one is missing or out of range; run_extract calls it
  // before anything is read or written.
  void validate() const;
};

struct ExtractSummary {
  int rank = 0, world = 1;
  int64_t shards_total = 0, shards_mine = 0, shards_already = 0, shards_written = 0;
  int64_t pairs_written = 0, pairs_skipped = 0, encoder_images = 0, decoder_runs = 0;
  double seconds = 0, pairs_per_second = 0;
  // Where the time went. compute: the encoder and decoder runs, with the host copy of each shard's features (on a
  // GPU the kernels are waited for there); image_wait / store_wait: the backbone idle, waiting for a scene's images
  // or for the previous shard's write; decode / write: the loader and writer threads' own time (hidden behind the
  // compute when they overlap it, in line with --no-overlap).
  // setup: reading the index, loading and hashing the checkpoint, planning, before the first scene.
  double compute_seconds = 0, image_wait_seconds = 0, store_wait_seconds = 0, decode_seconds = 0, write_seconds = 0;
  double setup_seconds = 0;
  int64_t batch = 0;  // pairs per decoder batch that ran (--batch, or what auto picked)
};

// Worker rank/size: --shard i/N, else the launcher's environment (srun, mpirun, MPICH/Intel MPI, torchrun, Slurm job
// arrays, Kubernetes Indexed Jobs with JOB_COMPLETIONS; docs/cluster.md), else 0/1.
std::pair<int, int> resolve_rank(const std::optional<std::pair<int, int>>& shard);
// --shard's text "i/N" (0 <= i < N); else a UsageError naming the value.
std::pair<int, int> parse_shard(const std::string& text);
// The device of this worker: plain "cuda" becomes cuda:<local rank> (LOCAL_RANK, SLURM_LOCALID,
// OMPI_COMM_WORLD_LOCAL_RANK or MPI_LOCALRANKID) when the node shows several GPUs, cuda:0 when it shows one (the
// launcher has isolated them); any other value is returned as given. A local rank beyond the GPUs is refused.
Device worker_device(const Device& device, int64_t cuda_devices);
// "error" | "skip"; else a UsageError naming the value.
ExtractOptions::OnBadImage parse_on_bad_image(const std::string& text);
const char* on_bad_image_name(ExtractOptions::OnBadImage v);

ExtractSummary run_extract(const ExtractOptions& o);

}  // namespace airalign::pipeline
