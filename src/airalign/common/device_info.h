// What this build of airalign and this machine can run: the libtorch it links, the CUDA and cuDNN compiled into
// that libtorch, the GPUs it sees, the CPU and its BLAS, the attention path, and which dtypes run on which device.
// `airalign info` prints it (pipeline/runtime_info.h puts the pieces together); benchmarks and tests use them.
#pragma once

#include "airalign/types.h"

#include <c10/core/Device.h>
#include <c10/core/ScalarType.h>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace airalign {

struct CudaDeviceInfo {
  int index = 0;
  std::string name;
  int64_t total_memory_bytes = 0;
  int major = 0, minor = 0;  // compute capability
  int multiprocessors = 0;
};

// The CUDA devices libtorch sees (empty without a CUDA build or without a GPU). common/cuda_devices_cuda.cpp.
std::vector<CudaDeviceInfo> cuda_devices();

// Waits until `device` has finished its queued work (no-op on the CPU): honest wall times on a GPU.
void device_synchronize(c10::Device device);
// Peak memory allocated on `device` since the last reset: the CUDA caching allocator's peak of allocated bytes;
// on the CPU the process's peak resident set (which cannot be reset).
int64_t device_peak_memory_bytes(c10::Device device);
void reset_device_peak_memory(c10::Device device);
// Bytes a new allocation on `device` can still get: on CUDA the driver's free memory plus what the caching
// allocator holds unused; on the CPU MemAvailable of /proc/meminfo.
int64_t device_free_memory_bytes(c10::Device device);
// Bytes currently allocated on `device` (CUDA caching allocator); 0 on the CPU.
int64_t device_allocated_bytes(c10::Device device);

struct CpuInfo {
  std::string model;               // /proc/cpuinfo "model name"
  std::vector<std::string> flags;  // the ones that decide speed: avx2, avx512f, avx512_bf16, amx_bf16, ...
  bool native_bf16 = false;        // avx512_bf16 or amx_bf16: bf16 matrix products run in hardware
};
CpuInfo cpu_info();

// Versions compiled into the libtorch this binary runs (from libtorch's own build description); nullopt when none.
struct TorchBuildInfo {
  std::string libtorch;               // "2.11.0", "1.13.0"
  std::optional<std::string> cuda;    // "13.0"
  std::optional<std::string> cudnn;   // "9.19.0"
  std::string blas_info;              // libtorch's BLAS_INFO (mkl, generic = the system libblas)
  std::optional<std::string> onednn;  // "v3.10.2"
  std::string cpu_capability;         // "AVX512", "AVX2"
};
TorchBuildInfo torch_build_info();

// The BLAS libraries mapped into this process (real paths) and OpenBLAS's own description when it is one of them.
struct BlasInUse {
  std::vector<std::string> libraries;
  std::optional<std::string> openblas_config;  // openblas_get_config()
  std::optional<std::string> openblas_core;    // openblas_get_corename()
};
BlasInUse blas_in_use();

// The scalar type of a compute dtype; Auto: bf16 where `device` runs it natively (a CPU with avx512_bf16 or AMX;
// CUDA compute capability >= 8.0), f16 on an older CUDA GPU, else f32.
c10::ScalarType resolve_dtype(ComputeDtype dtype, c10::Device device);

// The π³ compute dtype of a command: resolve_dtype, checked to run on `device`, with the choice said in the log (for
// auto) and a warning when bf16 is asked for on a CPU without native bf16 (it is emulated there, about 3x slower than
// f32). `who` names the command in the messages.
c10::ScalarType choose_compute_dtype(ComputeDtype dtype, c10::Device device, const char* who);

}  // namespace airalign
