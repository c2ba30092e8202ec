// The whole `airalign info --json` object: what this build of airalign and this machine can run (the pieces come
// from common/device_info.h), with the attention path and which dtypes run π³'s operations on which device.
#pragma once

#include <nlohmann/json.hpp>

namespace airalign::pipeline {

// Keys version, libtorch, cuda_compiled, cudnn_compiled, cuda_devices, threads, attention, and more (cpu, blas,
// onednn, dtypes per device, build switches).
nlohmann::json runtime_info();

}  // namespace airalign::pipeline
