#include "airalign/pipeline/runtime_info.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <ATen/Version.h>
#include <torch/version.h>

#include <cstdlib>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/runtime.h"
#include "airalign/config.h"
#include "airalign/pi3/fused_cpu.h"
#include "airalign/pi3/layers.h"

namespace airalign::pipeline {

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
  j["threads"] = {{"intra_op", at::get_num_threads()},
                  {"inter_op", at::get_num_interop_threads()},
                  {"kernels", intraop_backend()}};  // where airalign's own CPU kernels (attention) run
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
  // the element-wise passes airalign fuses on this CPU, per compute dtype ("" = libtorch's operations)
  j["fused_passes"] = {{"f32", pi3::fused_passes_form(c10::kFloat)}, {"bf16", pi3::fused_passes_form(c10::kBFloat16)}};
  nlohmann::json dt;
  dt["cpu"] = dtype_table(c10::kCPU, cpu.native_bf16);
  for (const auto& d : gpus)
    dt["cuda:" + std::to_string(d.index)] = dtype_table(c10::Device(c10::kCUDA, d.index), true);
  j["dtypes"] = dt;
  nlohmann::json autod;
  autod["cpu"] = dtype_name(resolve_dtype(ComputeDtype::Auto, c10::kCPU));
  for (const auto& d : gpus)
    autod["cuda:" + std::to_string(d.index)] =
        dtype_name(resolve_dtype(ComputeDtype::Auto, c10::Device(c10::kCUDA, d.index)));
  j["auto_dtype"] = autod;
  j["build"] = {{"opencv", AIRALIGN_HAVE_OPENCV == 1},
                {"video_io", AIRALIGN_HAVE_VIDEOIO == 1},
                {"sanitized", AIRALIGN_SANITIZED == 1}};
  return j;
}

}  // namespace airalign::pipeline
