// The controllers of the commands that run π³ on its own: `airalign pi3` (a forward with its intermediates dumped),
// `make-weights` (seeded random weights in the published layout) and `reconstruct` (π³'s own output: a point cloud
// and camera poses).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "airalign/pi3/config.h"
#include "airalign/types.h"

namespace airalign::pipeline {

// Which π³ to load, in which dtype, on which device (the --weights/--config/--dtype/--device flags).
struct Pi3RunOptions {
  std::string weights, config;
  ComputeDtype dtype = ComputeDtype::Auto;
  Device device;
};

struct Pi3DumpOptions {
  Pi3RunOptions model;
  std::string input;                // safetensors with `images` [B, N, 3, H, W] in [0, 1]; or
  std::vector<std::string> images;  // image files, one view each (one view-set)
  int64_t image_size = 448;
  Resize resize = Resize::Area;
  std::string dump;  // output safetensors

  void validate() const;
};

struct Pi3DumpSummary {
  int64_t views = 0, tensors = 0;
  double seconds = 0;  // the forward alone
};

Pi3DumpSummary run_pi3_dump(const Pi3DumpOptions& o);

struct MakeWeightsOptions {
  std::string config;  // π³ config JSON; or
  std::string preset;  // "full" (the published size; also when both are empty)
  std::string out;
  uint64_t seed = 0;
  std::string dtype = "f32";  // stored dtype of the parameters (buffers stay float32, as published)
};

struct MakeWeightsSummary {
  int64_t tensors = 0, parameters = 0;
};

// Writes the weights of pi3::init_random_weights(seed) with the config and seed in the file's metadata.
MakeWeightsSummary make_random_weights(const pi3::Pi3Config& cfg, uint64_t seed, const std::string& out,
                                       const std::string& dtype = "f32");
MakeWeightsSummary run_make_weights(const MakeWeightsOptions& o);

struct ReconstructOptions {
  Pi3RunOptions model;
  std::vector<std::string> images;  // views of one scene (one view gives π³'s single-view point map)
  std::string out;                  // folder: points.ply, cameras.json
  int64_t image_size = 448;
  Resize resize = Resize::Area;
  double conf_threshold = 0.1;  // keep points with sigmoid(conf) above this: in [0, 1)

  void validate() const;
};

struct ReconstructSummary {
  std::string ply, cameras;
  int64_t kept = 0, total = 0, views = 0;
  double seconds = 0;  // the forward alone
};

ReconstructSummary run_reconstruct(const ReconstructOptions& o);

}  // namespace airalign::pipeline
