// airalign info: what this build and this machine run (common/device_info.h): libtorch and the CUDA/cuDNN compiled
// into it, the GPUs it sees, threads, CPU, BLAS and oneDNN, the attention path, and which dtype runs on which
// device. --json prints one JSON object on stdout and nothing else.
#include <fmt/format.h>

#include <iostream>

#include "airalign/cli/command.h"
#include "airalign/common/device_info.h"
#include "airalign/pipeline/runtime_info.h"

namespace airalign::cli {

namespace {

std::string or_none(const nlohmann::json& v) {
  return v.is_null() ? "none" : v.get<std::string>();
}

void print_text(const nlohmann::json& j) {
  std::cout << fmt::format("airalign {}\n", j["version"].get<std::string>());
  std::cout << fmt::format("libtorch {}  (CUDA compiled in: {}, cuDNN: {})\n", j["libtorch"].get<std::string>(),
                           or_none(j["cuda_compiled"]), or_none(j["cudnn_compiled"]));
  const auto& devs = j["cuda_devices"];
  if (devs.empty()) std::cout << "CUDA devices: none\n";
  for (const auto& d : devs)
    std::cout << fmt::format("CUDA device {}: {}, {:.1f} GiB, compute capability {}, {} multiprocessors\n",
                             d["index"].get<int>(), d["name"].get<std::string>(), d["memory_gib"].get<double>(),
                             d["compute_capability"].get<std::string>(), d["multiprocessors"].get<int>());
  const auto& cpu = j["cpu"];
  std::string flags;
  for (const auto& f : cpu["flags"]) flags += (flags.empty() ? "" : " ") + f.get<std::string>();
  std::cout << fmt::format("CPU: {} ({}; native bf16: {})\n", cpu["model"].get<std::string>(), flags,
                           cpu["native_bf16"].get<bool>() ? "yes" : "no");
  std::cout << fmt::format("threads: {} intra-op, {} inter-op; airalign's kernels on {}\n",
                           j["threads"]["intra_op"].get<int>(), j["threads"]["inter_op"].get<int>(),
                           j["threads"].value("kernels", std::string("?")));
  const auto& b = j["blas"];
  std::string libs;
  for (const auto& l : b["libraries"]) libs += (libs.empty() ? "" : ", ") + l.get<std::string>();
  std::cout << fmt::format("BLAS: libtorch's {} -> {}{}\n", b["torch_blas_info"].get<std::string>(),
                           libs.empty() ? "(none mapped)" : libs,
                           b.contains("openblas_config") ? " [" + b["openblas_config"].get<std::string>() + "]" : "");
  std::cout << fmt::format("oneDNN: {}\n", or_none(j["onednn"]));
  std::cout << fmt::format("attention: {}\n", j["attention"].get<std::string>());
  for (const auto& [dtype, form] : j["fused_passes"].items())
    std::cout << fmt::format(
        "fused passes, {} on the CPU: {}\n", dtype,
        form.get<std::string>().empty() ? "none (libtorch's operations)" : form.get<std::string>());
  for (const auto& [device, table] : j["dtypes"].items()) {
    std::string row;
    for (const auto& [dtype, e] : table.items()) {
      std::string what = e["runs"].get<bool>() ? "yes" : "no";
      if (e.contains("native")) what += e["native"].get<bool>() ? " (native)" : " (emulated)";
      row += fmt::format("  {} {}", dtype, what);
    }
    std::cout << fmt::format("dtypes on {}:{}; --dtype auto = {}\n", device, row,
                             j["auto_dtype"].value(device, std::string("f32")));
  }
}

}  // namespace

void setup_info(CLI::App& app) {
  auto* c = app.add_subcommand("info", "What this build runs: libtorch, CUDA, GPUs, threads, BLAS, attention, dtypes");
  auto json_out = std::make_shared<bool>(false);
  c->add_flag("--json", *json_out, "print one JSON object (and nothing else) on stdout");
  c->callback([json_out] {
    const auto j = pipeline::runtime_info();
    if (*json_out)
      std::cout << j.dump(1) << "\n";
    else
      print_text(j);
  });
}

}  // namespace airalign::cli
