// Analytic floating-point operation counts of π³ (multiply-add = 2 FLOPs; matrix products and attention only:
// norms, activations, RoPE and the SVD are a fraction of a percent). Used by benchmarks to report achieved
// GFLOP/s against the machine's GEMM rate.
#pragma once

#include <cstdint>

#include "airalign/pi3/config.h"

namespace airalign::pi3 {

struct FlopCount {
  double encoder = 0, decoder = 0, point_decoder = 0, conf_decoder = 0, camera_decoder = 0, heads = 0;
  double total() const { return encoder + decoder + point_decoder + conf_decoder + camera_decoder + heads; }
};

// The full forward of B view-sets of N views at H x W.
FlopCount forward_flops(const Pi3Config& c, int64_t B, int64_t N, int64_t H, int64_t W);
// The feature path per unordered pair (decoder + camera and point decoders + camera head to more_mlps), no encoder.
FlopCount feature_flops_per_pair(const Pi3Config& c, int64_t H, int64_t W);
// The encoder of one image.
double encoder_flops_per_image(const Pi3Config& c, int64_t H, int64_t W);

}  // namespace airalign::pi3
