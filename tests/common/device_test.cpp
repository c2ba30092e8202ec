// What a build runs on (common/device_info.h, `airalign info`) and the device vocabulary (common/runtime.h): both
// stacks, Debian's CPU libtorch 1.13 and PyTorch's CUDA libtorch 2.x, run these; each asserts what its own build
// must be.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/cuda.h>
#include <torch/version.h>

#include <cstdio>
#include <memory>
#include <string>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/runtime.h"
#include "airalign/config.h"
#include "airalign/io/json.h"
#include "test_util.h"

namespace airalign {
namespace {

std::string run_command(const std::string& cmd) {
  std::unique_ptr<FILE, int (*)(FILE*)> p(::popen(cmd.c_str(), "r"), ::pclose);
  std::string out;
  char buf[4096];
  size_t n;
  while (p && (n = std::fread(buf, 1, sizeof buf, p.get())) > 0) out.append(buf, n);
  return out;
}

TEST(Info, JsonIsOneObjectWithTheDocumentedKeys) {
  auto r = test::run_cli("info --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = io::parse_json_strict(r.out, "info --json stdout");  // one value and nothing after it
  ASSERT_TRUE(j.is_object());
  for (const char* k : {"version", "libtorch", "cuda_compiled", "cudnn_compiled", "cuda_devices", "threads",
                        "attention", "blas", "onednn", "cpu", "dtypes", "auto_dtype"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_EQ(j["version"], AIRALIGN_VERSION);
  EXPECT_EQ(j["libtorch"].get<std::string>().substr(0, 2), std::to_string(TORCH_VERSION_MAJOR) + ".");
  // CUDA is compiled in exactly in the CUDA build, and then names its versions.
  EXPECT_EQ(j["cuda_compiled"].is_string(), AIRALIGN_HAVE_CUDA == 1) << j["cuda_compiled"];
  EXPECT_EQ(j["cudnn_compiled"].is_string(), AIRALIGN_HAVE_CUDA == 1) << j["cudnn_compiled"];
  ASSERT_TRUE(j["cuda_devices"].is_array());
  EXPECT_EQ(j["cuda_devices"].size(), torch::cuda::device_count());
  for (const auto& d : j["cuda_devices"])
    for (const char* k : {"name", "memory_bytes", "compute_capability", "multiprocessors"}) EXPECT_TRUE(d.contains(k));
  EXPECT_GE(j["threads"]["intra_op"].get<int>(), 1);
  // f32 runs everywhere; the attention path is the fused kernel on 2.x, the math fallback on 1.13.
  EXPECT_TRUE(j["dtypes"]["cpu"]["f32"]["runs"].get<bool>());
  const std::string att = j["attention"];
  EXPECT_EQ(att.rfind("sdpa:", 0) == 0, TORCH_VERSION_MAJOR >= 2) << att;
  EXPECT_EQ(j["auto_dtype"]["cpu"], cpu_info().native_bf16 ? "bf16" : "f32");
  // the human form carries the same facts
  auto t = test::run_cli("info");
  ASSERT_EQ(t.exit_code, 0) << t.err;
  EXPECT_NE(t.out.find("libtorch " + j["libtorch"].get<std::string>()), std::string::npos) << t.out;
}

TEST(CudaBuild, LibtorchCudaIsLinkedExactlyInTheCudaBuild) {
  const std::string torch_bin = std::string(AIRALIGN_CLI) + "-torch";
  const auto needed = run_command("readelf -d " + test::shell_quote(torch_bin) + " 2>&1");
  ASSERT_NE(needed.find("(NEEDED)"), std::string::npos) << needed;
  EXPECT_NE(needed.find("libtorch_cpu"), std::string::npos) << needed;
  EXPECT_EQ(needed.find("[libtorch_cuda.so]") != std::string::npos, AIRALIGN_HAVE_CUDA == 1) << needed;
  EXPECT_EQ(torch_build_info().cuda.has_value(), AIRALIGN_HAVE_CUDA == 1);
}

TEST(Devices, NamesParseAndBadNamesAreUsageErrors) {
  EXPECT_TRUE(parse_device("cpu").is_cpu());
  EXPECT_THROW(parse_device("tpu"), UsageError);
  EXPECT_THROW(parse_device("cuda:x"), UsageError);
  if (!torch::cuda::is_available()) {
    // A valid name this machine cannot serve is an input error (exit 1), naming the device and why.
    const auto msg = test::error_of([] { parse_device("cuda"); });
    EXPECT_NE(msg.find("--device cuda"), std::string::npos) << msg;
    EXPECT_NE(msg.find(AIRALIGN_HAVE_CUDA ? "no CUDA GPU is visible" : "without CUDA"), std::string::npos) << msg;
    bool usage = false, input = false;
    try {
      parse_device("cuda:1");
    } catch (const UsageError&) {
      usage = true;
    } catch (const Error&) {
      input = true;
    }
    EXPECT_TRUE(input && !usage);
  } else {
    EXPECT_TRUE(parse_device("cuda").is_cuda());
    EXPECT_THROW(parse_device("cuda:" + std::to_string(torch::cuda::device_count())), Error);
  }
}

TEST(Dtypes, AutoPicksNativeBf16OrFloat32) {
  EXPECT_EQ(resolve_dtype("auto", c10::kCPU), cpu_info().native_bf16 ? c10::kBFloat16 : c10::kFloat);
  EXPECT_EQ(resolve_dtype("f64", c10::kCPU), c10::kDouble);
  EXPECT_THROW(resolve_dtype("f8", c10::kCPU), UsageError);
  for (const auto& d : cuda_devices())
    EXPECT_EQ(resolve_dtype("auto", c10::Device(c10::kCUDA, d.index)), d.major >= 8 ? c10::kBFloat16 : c10::kHalf);
}

}  // namespace
}  // namespace airalign
