// What a build runs on (common/device_info.h, `airalign info`) and the device vocabulary (common/runtime.h): both
// stacks, Debian's CPU libtorch 1.13 and PyTorch's CUDA libtorch 2.x, run these; each asserts what its own build
// must be.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/cuda.h>
#include <torch/version.h>

#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <memory>
#include <string>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/runtime.h"
#include "airalign/config.h"
#include "airalign/io/json.h"
#include "airalign/pi3/attention_cpu.h"
#include "airalign/pi3/fused_cpu.h"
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
  EXPECT_EQ(j["threads"]["kernels"], intraop_backend());
  // f32 runs everywhere; the CPU's attention path is airalign's kernel where the CPU has its instruction sets, else
  // the fused kernel on 2.x and the math fallback on 1.13.
  EXPECT_TRUE(j["dtypes"]["cpu"]["f32"]["runs"].get<bool>());
  const std::string att = j["attention"];
  const bool kernel = pi3::attention_kernel_supported();
  EXPECT_EQ(att.rfind("airalign fused kernel", 0) == 0, kernel) << att;
  EXPECT_EQ(att.rfind("sdpa:", 0) == 0, !kernel && TORCH_VERSION_MAJOR >= 2) << att;
  // the fused element-wise passes: the same answer as the library's, for both dtypes, and none for the others
  EXPECT_EQ(j["fused_passes"]["f32"], pi3::fused_passes_form(c10::kFloat));
  EXPECT_EQ(j["fused_passes"]["bf16"], pi3::fused_passes_form(c10::kBFloat16));
  EXPECT_EQ(pi3::fused_passes_form(c10::kDouble), "");
  EXPECT_EQ(pi3::fused_passes_form(c10::kFloat).empty(), pi3::fused_passes_form(c10::kBFloat16).empty());
  EXPECT_EQ(j["auto_dtype"]["cpu"], cpu_info().native_bf16 ? "bf16" : "f32");
  // the human form carries the same facts
  auto t = test::run_cli("info");
  ASSERT_EQ(t.exit_code, 0) << t.err;
  EXPECT_NE(t.out.find("libtorch " + j["libtorch"].get<std::string>()), std::string::npos) << t.out;
}

// A thread count that cannot be used is said and left out (the user believed it in force); a usable one is taken.
TEST(Threads, AnUnusableCountIsSaidAndIgnored) {
  for (const char* bad : {"two", "0", "-3", "4096", "99999999999999999999", "2,1"}) {
    auto r = test::run_cli("info --json", std::string("OMP_NUM_THREADS= AIRALIGN_THREADS=") + test::shell_quote(bad));
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.err.find("AIRALIGN_THREADS=\"" + std::string(bad) + "\" is not a thread count from 1 to 4095: ignored"),
              std::string::npos)
        << r.err;
  }
  auto r = test::run_cli("info --json", "OMP_NUM_THREADS= AIRALIGN_THREADS=1");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("not a thread count"), std::string::npos) << r.err;
  EXPECT_EQ(io::parse_json_strict(r.out, "info --json stdout")["threads"]["intra_op"], 1);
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
  EXPECT_EQ(resolve_dtype(ComputeDtype::Auto, c10::kCPU), cpu_info().native_bf16 ? c10::kBFloat16 : c10::kFloat);
  EXPECT_EQ(resolve_dtype(parse_compute_dtype("f64"), c10::kCPU), c10::kDouble);
  EXPECT_THROW(parse_compute_dtype("f8"), UsageError);
  for (const auto& d : cuda_devices())
    EXPECT_EQ(resolve_dtype(ComputeDtype::Auto, c10::Device(c10::kCUDA, d.index)),
              d.major >= 8 ? c10::kBFloat16 : c10::kHalf);
}

// The adaptive thread count (docs/cpu.md §2) from two readings: the usable cores minus what the others kept busy.
TEST(Threads, BesideOthersTakesTheCoresTheyLeaveFree) {
  auto at = [](double wall, int64_t busy, int64_t self) { return CpuSample{wall, busy, self}; };
  const double hz = 100;
  // 2 cores, 1 s: the others kept one core busy (100 ticks) while this process used the other one
  EXPECT_EQ(threads_beside_others(2, at(0, 0, 0), at(1, 200, 100), hz), 1);
  // nobody else: all cores; this process alone at full load counts as nothing
  EXPECT_EQ(threads_beside_others(2, at(0, 0, 0), at(1, 200, 200), hz), 2);
  EXPECT_EQ(threads_beside_others(2, at(0, 0, 0), at(1, 0, 0), hz), 2);
  // others keep both cores busy: still one thread, never zero
  EXPECT_EQ(threads_beside_others(2, at(0, 0, 0), at(1, 200, 0), hz), 1);
  // 16 cores, 2 s, others used 5.4 cores -> 11
  EXPECT_EQ(threads_beside_others(16, at(10, 1000, 50), at(12, 1000 + 1080 + 600, 50 + 600), hz), 11);
  // a core counts as taken from 0.75 of it on: 0.7 of one keeps the thread, 0.8 gives it up
  EXPECT_EQ(threads_beside_others(2, at(0, 0, 0), at(1, 70, 0), hz), 2);
  EXPECT_EQ(threads_beside_others(2, at(0, 0, 0), at(1, 80, 0), hz), 1);
  // no time passed, or one core: the core count as it is
  EXPECT_EQ(threads_beside_others(4, at(5, 0, 0), at(5, 400, 0), hz), 4);
  EXPECT_EQ(threads_beside_others(1, at(0, 0, 0), at(1, 100, 0), hz), 1);
}

// A reading counts this process's own CPU time, and the cores' busy time includes it.
TEST(Threads, SampleCountsThisProcesssOwnTime) {
  auto cpu_seconds = [] {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
  };
  const auto a = sample_cpu();
  const double c0 = cpu_seconds();
  volatile double x = 0;
  // 0.3 s of this process's CPU time, however busy the machine is (ctest runs other tests beside this one)
  const auto t0 = std::chrono::steady_clock::now();
  while (cpu_seconds() - c0 < 0.3 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20)) x = x + 1.0;
  const auto b = sample_cpu();
  const double hz = static_cast<double>(sysconf(_SC_CLK_TCK));
  EXPECT_GE(b.wall_seconds - a.wall_seconds, 0.3);
  EXPECT_GE(static_cast<double>(b.self_ticks - a.self_ticks), 0.25 * hz) << "0.3 s of CPU time spent spinning";
  EXPECT_GE(b.busy_ticks - a.busy_ticks, b.self_ticks - a.self_ticks - 2) << "the cores were busy at least as long";
}

}  // namespace
}  // namespace airalign
