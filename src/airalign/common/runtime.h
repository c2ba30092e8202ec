// Process-wide runtime set-up and the device/dtype vocabulary shared by every command.
#pragma once

#include <c10/core/Device.h>
#include <c10/core/ScalarType.h>

#include <string>

namespace airalign {

// libtorch starts with one thread on these machines (its cpuinfo misreads the CPU): use every core the process
// may run on, unless the user set OMP_NUM_THREADS / AIRALIGN_THREADS. Returns the thread count in use.
int configure_threads();

// Parses "cpu", "cuda", "cuda:1"; fails clearly (exit 1) when this libtorch has no CUDA or no such GPU. For CUDA it
// also turns TF32 off, so that f32 computes in f32.
c10::Device parse_device(const std::string& name);

// Parses f32 | f64 | bf16 | f16 (also float32, float64, bfloat16, float16).
c10::ScalarType parse_dtype(const std::string& name);
std::string dtype_name(c10::ScalarType t);  // f32, f64, bf16, f16, i64, ...

// Fails with a clear message when `dtype` cannot run matrix products on `device` (fp16 GEMM on CPU in 1.13).
void check_dtype_supported(c10::ScalarType dtype, c10::Device device);

// Peak resident set size of this process in bytes (from /proc/self/status VmHWM).
long long peak_rss_bytes();
// MemAvailable of /proc/meminfo in bytes (0 when it cannot be read).
int64_t available_memory_bytes();

}  // namespace airalign
