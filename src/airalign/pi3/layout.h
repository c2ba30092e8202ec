// π³'s checkpoint layout (every key with its shape) computed from a config alone, without building the model or
// loading libtorch: what `airalign inspect` compares a file against. The model (pi3/model.h) registers exactly
// these parameters and buffers, in this order; tests/pi3 checks the two agree and match the reference key list.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "airalign/pi3/config.h"

namespace airalign::pi3 {

struct CheckpointLayout {
  // Parameters in the model's registration order (pre-order over modules), then the buffers.
  std::vector<std::pair<std::string, std::vector<int64_t>>> tensors;
  int64_t parameters = 0;  // element count of the parameters (buffers excluded)
  size_t buffers = 0;      // how many of `tensors` (the last ones) are buffers
};

// Validates the config first (throws airalign::Error as Pi3Config::validate does).
CheckpointLayout checkpoint_layout(const Pi3Config& c);

}  // namespace airalign::pi3
