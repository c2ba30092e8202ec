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
#include "airalign/pi3/layers.h"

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

namespace {

// Runs the operations π³ needs (matmul, softmax, layer norm, GELU, attention) in `dtype` on `device`: "" when they
// run, else the error.
std::string try_dtype(c10::ScalarType dtype, c10::Device device) {
  try {
    at::NoGradGuard ng;
    auto o = at::TensorOptions().dtype(dtype).device(device);
    auto a = at::rand({4, 8, 16}, o);
    auto w = at::rand({16}, o);
    auto x = at::layer_norm(a, {16}, w, w, 1e-6);
    x = at::gelu(at::matmul(x, a.transpose(1, 2)));
    x = at::softmax(x, -1);
    auto q = a.unsqueeze(0);
    auto y = pi3::attention(q, q, q);
    (void)(x.sum() + y.sum()).item<double>();
    return "";
  } catch (const std::exception& e) {
    auto msg = describe_exception(e);
    return msg.substr(0, msg.find('\n'));
  }
}

nlohmann::json dtype_table(c10::Device device, bool native_bf16) {
  nlohmann::json j = nlohmann::json::object();
  for (auto t : {c10::kFloat, c10::kDouble, c10::kBFloat16, c10::kHalf}) {
    nlohmann::json e;
    auto err = try_dtype(t, device);
    e["runs"] = err.empty();
    if (!err.empty()) e["error"] = err;
    if (err.empty() && device.is_cpu() && t == c10::kBFloat16) e["native"] = native_bf16;
    e["attention"] = err.empty() ? nlohmann::json(pi3::attention_backend(device, t)) : nlohmann::json(nullptr);
    j[dtype_name(t)] = e;
  }
  return j;
}

}  // namespace

c10::ScalarType resolve_dtype(const std::string& name, c10::Device device) {
  if (name != "auto") return parse_dtype(name);
  if (device.is_cpu()) return cpu_info().native_bf16 ? c10::kBFloat16 : c10::kFloat;
  for (const auto& d : cuda_devices())
    if (d.index == (device.has_index() ? device.index() : 0)) return d.major >= 8 ? c10::kBFloat16 : c10::kHalf;
  return c10::kFloat;
}

c10::ScalarType choose_compute_dtype(const std::string& name, c10::Device device, const char* who) {
  const auto t = resolve_dtype(name, device);
  check_dtype_supported(t, device);
  if (name == "auto")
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

nlohmann::json runtime_info() {
  nlohmann::json j;
  const auto tb = torch_build_info();
  const auto cpu = cpu_info();
  const auto blas = blas_in_use();
  j["version"] = AIRALIGN_VERSION;
  j["libtorch"] = tb.libtorch;
  j["cuda_compiled"] = tb.cuda ? nlohmann::json(*tb.cuda) : nlohmann::json(nullptr);
  j["cudnn_compiled"] = tb.cudnn ? nlohmann::json(*tb.cudnn) : nlohmann::json(nullptr);
  j["airalign_cuda_build"] = AIRALIGN_HAVE_CUDA == 1;
  nlohmann::json devs = nlohmann::json::array();
  const auto gpus = cuda_devices();
  for (const auto& d : gpus)
    devs.push_back({{"index", d.index},
                    {"name", d.name},
                    {"memory_bytes", d.total_memory_bytes},
                    {"memory_gib", static_cast<double>(d.total_memory_bytes) / (1024.0 * 1024.0 * 1024.0)},
                    {"compute_capability", std::to_string(d.major) + "." + std::to_string(d.minor)},
                    {"multiprocessors", d.multiprocessors}});
  j["cuda_devices"] = devs;
  j["threads"] = {{"intra_op", at::get_num_threads()}, {"inter_op", at::get_num_interop_threads()}};
  j["cpu"] = {{"model", cpu.model},
              {"flags", cpu.flags},
              {"native_bf16", cpu.native_bf16},
              {"torch_capability", tb.cpu_capability}};
  nlohmann::json bj{{"torch_blas_info", tb.blas_info}, {"libraries", blas.libraries}};
  if (blas.openblas_config) bj["openblas_config"] = *blas.openblas_config;
  if (blas.openblas_core) bj["openblas_core"] = *blas.openblas_core;
  for (const char* v : {"OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"}) {
    const char* s = std::getenv(v);
    bj[v] = s ? nlohmann::json(s) : nlohmann::json(nullptr);
  }
  j["blas"] = bj;
  j["onednn"] = tb.onednn ? nlohmann::json(*tb.onednn) : nlohmann::json(nullptr);
  j["attention"] = pi3::attention_backend(c10::kCPU, c10::kFloat);
  nlohmann::json dt;
  dt["cpu"] = dtype_table(c10::kCPU, cpu.native_bf16);
  for (const auto& d : gpus)
    dt["cuda:" + std::to_string(d.index)] = dtype_table(c10::Device(c10::kCUDA, d.index), true);
  j["dtypes"] = dt;
  nlohmann::json autod;
  autod["cpu"] = dtype_name(resolve_dtype("auto", c10::kCPU));
  for (const auto& d : gpus)
    autod["cuda:" + std::to_string(d.index)] = dtype_name(resolve_dtype("auto", c10::Device(c10::kCUDA, d.index)));
  j["auto_dtype"] = autod;
  j["build"] = {{"opencv", AIRALIGN_HAVE_OPENCV == 1},
                {"video_io", AIRALIGN_HAVE_VIDEOIO == 1},
                {"sanitized", AIRALIGN_SANITIZED == 1}};
  return j;
}

}  // namespace airalign
