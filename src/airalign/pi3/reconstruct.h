// π³'s own output made visible: a confidence-filtered coloured point cloud (binary PLY) and camera poses (JSON).
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "airalign/pi3/model.h"

namespace airalign::pi3 {

struct ReconstructionFiles {
  std::string ply, cameras;
  int64_t kept = 0, total = 0;
};

// images: [N, 3, H, W] in [0, 1] (the colours); out: the forward of one view-set (B = 1).
// `provenance` (weights, config source, image size, resize method, dtype, device, ...) goes into cameras.json.
ReconstructionFiles write_reconstruction(const std::string& out_dir, const std::vector<std::string>& image_names,
                                         const at::Tensor& images, const Pi3Output& out, double conf_threshold,
                                         const nlohmann::json& provenance = nlohmann::json::object());

}  // namespace airalign::pi3
