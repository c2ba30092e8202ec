#include "airalign/common/runtime.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <sched.h>
#include <torch/cuda.h>
#include <torch/version.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"

namespace airalign {

namespace {
int env_int(const char* name) {
  const char* v = std::getenv(name);
  if (!v || !*v) return 0;
  char* end = nullptr;
  long n = std::strtol(v, &end, 10);
  return (end && *end == '\0' && n > 0 && n < 4096) ? static_cast<int>(n) : 0;
}
}  // namespace

int configure_threads() {
  int n = env_int("AIRALIGN_THREADS");
  if (n == 0) n = env_int("OMP_NUM_THREADS");
  if (n == 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    if (sched_getaffinity(0, sizeof(set), &set) == 0) n = CPU_COUNT(&set);
    if (n <= 0) n = static_cast<int>(sysconf(_SC_NPROCESSORS_ONLN));
    if (n <= 0) n = 1;
  }
  at::set_num_threads(n);
  return at::get_num_threads();
}

c10::Device parse_device(const std::string& name) {
  c10::Device d(c10::kCPU);
  try {
    d = c10::Device(name);
  } catch (const std::exception&) {
    usage_fail("unknown device '{}': use cpu or cuda (cuda:N)", name);
  }
  if (d.is_cuda()) {
    // A valid flag the machine cannot serve: exit 1 (like a missing file), checked before any output is made.
    if (!torch::cuda::is_available()) {
      if (!torch_build_info().cuda)
        fail(
            "--device {}: this airalign is built against libtorch {} without CUDA; build it with "
            "scripts/build-cuda.sh (PyTorch's CUDA libtorch) or use --device cpu",
            name, TORCH_VERSION);
      fail(
          "--device {}: no CUDA GPU is visible to libtorch {} (built with CUDA; the driver reports 0 devices); "
          "use --device cpu, or run where a GPU and its driver are present",
          name, TORCH_VERSION);
    }
    const auto n = static_cast<int>(torch::cuda::device_count());
    if (d.has_index() && d.index() >= n)
      fail("--device {}: only {} CUDA device(s) visible (cuda:0..cuda:{})", name, n, n - 1);
    // f32 means f32: libtorch lets cuDNN convolutions (the patch embedding) run in TF32 by default, 10 mantissa
    // bits; matmuls already default to full precision.
    at::globalContext().setAllowTF32CuDNN(false);
    at::globalContext().setFloat32MatmulPrecision("highest");
  } else if (!d.is_cpu()) {
    usage_fail("unsupported device '{}': use cpu or cuda", name);
  }
  return d;
}

c10::ScalarType parse_dtype(const std::string& name) {
  if (name == "f32" || name == "float32" || name == "fp32") return c10::kFloat;
  if (name == "f64" || name == "float64" || name == "fp64") return c10::kDouble;
  if (name == "bf16" || name == "bfloat16") return c10::kBFloat16;
  if (name == "f16" || name == "float16" || name == "fp16" || name == "half") return c10::kHalf;
  usage_fail("unknown dtype '{}': use f32, f64, bf16 or f16", name);
}

std::string dtype_name(c10::ScalarType t) {
  switch (t) {
    case c10::kFloat:
      return "f32";
    case c10::kDouble:
      return "f64";
    case c10::kBFloat16:
      return "bf16";
    case c10::kHalf:
      return "f16";
    case c10::kLong:
      return "i64";
    case c10::kInt:
      return "i32";
    case c10::kShort:
      return "i16";
    case c10::kChar:
      return "i8";
    case c10::kByte:
      return "u8";
    case c10::kBool:
      return "bool";
    default:
      return c10::toString(t);
  }
}

void check_dtype_supported(c10::ScalarType dtype, c10::Device device) {
  if (!device.is_cpu()) return;
  try {
    at::NoGradGuard ng;
    auto a = at::ones({2, 2}, at::TensorOptions().dtype(dtype).device(device));
    (void)at::mm(a, a);
  } catch (const std::exception&) {
    usage_fail(
        "dtype {} cannot run matrix products on the CPU with this libtorch ({}); use bf16 for reduced "
        "precision on CPU, or --device cuda",
        dtype_name(dtype), TORCH_VERSION);
  }
}

namespace {
// The number after `key` in a /proc file of "Key: value kB" lines, times 1024; 0 when absent.
int64_t proc_kib_field(const char* file, const char* key) {
  std::ifstream in(file);
  std::string k;
  while (in >> k) {
    if (k == key) {
      long long kb = 0;
      in >> kb;
      return static_cast<int64_t>(kb) * 1024;
    }
    std::string rest;
    std::getline(in, rest);
  }
  return 0;
}
}  // namespace

int64_t available_memory_bytes() {
  return proc_kib_field("/proc/meminfo", "MemAvailable:");
}

long long peak_rss_bytes() {
  return proc_kib_field("/proc/self/status", "VmHWM:");
}

}  // namespace airalign
