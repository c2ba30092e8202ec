#include "airalign/common/device_info.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <ATen/Version.h>
#include <dlfcn.h>
#include <link.h>
#include <spdlog/spdlog.h>
#include <torch/version.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>

#include "airalign/common/error.h"
#include "airalign/common/runtime.h"
#include "airalign/config.h"

namespace airalign {

CpuInfo cpu_info() {
  CpuInfo c;
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  std::set<std::string> flags;
  while (std::getline(in, line)) {
    auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    auto key = line.substr(0, line.find_last_not_of(" \t", colon - 1) + 1);
    auto value = line.substr(std::min(line.size(), colon + 2));
    if (key == "model name" && c.model.empty()) c.model = value;
    if (key == "flags" && flags.empty()) {
      std::istringstream ss(value);
      for (std::string f; ss >> f;) flags.insert(f);
    }
  }
  for (const char* f :
       {"avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16", "amx_int8"})
    if (flags.count(f)) c.flags.emplace_back(f);
  c.native_bf16 = flags.count("avx512_bf16") || flags.count("amx_bf16");
  return c;
}

TorchBuildInfo torch_build_info() {
  TorchBuildInfo t;
  t.libtorch = TORCH_VERSION;
  const std::string cfg = at::show_config();
  auto setting = [&](const std::string& key) -> std::optional<std::string> {
    std::smatch m;
    if (std::regex_search(cfg, m, std::regex(key + "=([^,\\s]+)"))) return m[1].str();
    return std::nullopt;
  };
  if (auto v = setting("TORCH_VERSION")) t.libtorch = *v;
  if (setting("USE_CUDA").value_or("OFF") == "ON") t.cuda = setting("CUDA_VERSION");
  if (setting("USE_CUDNN").value_or("OFF") == "ON") t.cudnn = setting("CUDNN_VERSION");
  t.blas_info = setting("BLAS_INFO").value_or("unknown");
  std::smatch m;
  if (std::regex_search(cfg, m, std::regex("MKL-DNN (v[0-9][0-9.]*)"))) t.onednn = m[1].str();
  if (std::regex_search(cfg, m, std::regex("CPU capability usage: ([A-Z0-9_]+)"))) t.cpu_capability = m[1].str();
  return t;
}

BlasInUse blas_in_use() {
  BlasInUse b;
  std::set<std::string> seen;
  dl_iterate_phdr(
      [](dl_phdr_info* info, size_t, void* data) {
        auto* out = static_cast<std::set<std::string>*>(data);
        if (!info->dlpi_name || !*info->dlpi_name) return 0;
        const std::string name = std::filesystem::path(info->dlpi_name).filename().string();
        for (const char* tag : {"blas", "mkl_core", "mkl_rt", "blis"})
          if (name.find(tag) != std::string::npos) {
            std::error_code ec;
            auto real = std::filesystem::weakly_canonical(info->dlpi_name, ec);
            out->insert(ec ? std::string(info->dlpi_name) : real.string());
          }
        return 0;
      },
      &seen);
  b.libraries.assign(seen.begin(), seen.end());
  using cfg_fn = char* (*)();
  auto call = [](const char* sym) -> std::optional<std::string> {
    auto f = reinterpret_cast<cfg_fn>(::dlsym(RTLD_DEFAULT, sym));
    const char* s = f ? f() : nullptr;
    return s ? std::optional<std::string>(s) : std::nullopt;
  };
  b.openblas_config = call("openblas_get_config");
  b.openblas_core = call("openblas_get_corename");
  return b;
}

c10::ScalarType resolve_dtype(ComputeDtype dtype, c10::Device device) {
  switch (dtype) {
    case ComputeDtype::F32:
      return c10::kFloat;
    case ComputeDtype::BF16:
      return c10::kBFloat16;
    case ComputeDtype::F16:
      return c10::kHalf;
    case ComputeDtype::F64:
      return c10::kDouble;
    case ComputeDtype::Auto:
      break;
  }
  if (device.is_cpu()) return cpu_info().native_bf16 ? c10::kBFloat16 : c10::kFloat;
  for (const auto& d : cuda_devices())
    if (d.index == (device.has_index() ? device.index() : 0)) return d.major >= 8 ? c10::kBFloat16 : c10::kHalf;
  return c10::kFloat;
}

c10::ScalarType choose_compute_dtype(ComputeDtype dtype, c10::Device device, const char* who) {
  const auto t = resolve_dtype(dtype, device);
  check_dtype_supported(t, device);
  if (dtype == ComputeDtype::Auto)
    spdlog::info("{}: --dtype auto: {} on {} ({})", who, dtype_name(t), device.str(),
                 t == c10::kBFloat16 ? "native bf16 matrix products" : "no native bf16 here");
  else if (t == c10::kBFloat16 && device.is_cpu() && !cpu_info().native_bf16)
    spdlog::warn(
        "{}: --dtype bf16 on a CPU without avx512_bf16 or AMX: bf16 is emulated, about 3x slower than f32{} "
        "(--dtype auto picks f32 here; docs/pi3.md §5)",
        who,
        TORCH_VERSION_MAJOR < 2 ? ", and libtorch 1.13's emulated bf16 products lose about 5x more precision" : "");
  return t;
}

}  // namespace airalign
