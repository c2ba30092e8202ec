// π³'s global attention alone, at the sizes of 2 and 8 frames (one view-set of F x 1029 tokens at 448, 16 heads of
// 64): the plain form that makes the whole T x T score matrix, the query-blocked form (libtorch 1.13's fallback),
// airalign's fused float32 kernel that `attention` runs on a CPU with AVX2 and FMA or AVX-512 with either libtorch
// (pi3/layers.h attention_plain / attention_blocked, pi3/attention_cpu.h attention_kernel; kernel-avx2 /
// kernel-avx512 / kernel-avx512bf16 pick its instruction set, kernel-copies runs bf16 on float32 copies as a CPU
// without avx512_bf16 does), and on libtorch 2.x the fused scaled_dot_product_attention (its fallback, and the GPU's
// form).
// Per case: median seconds of --reps calls after one warm-up, GFLOP/s (4 T^2 d per head: the scores and their product
// with v), the fraction of the same run's GEMM rate, and the peak memory the call adds.
//
//   build/bench/bench_attention [--frames 2,8] [--dtype f32] [--forms plain,blocked,kernel,fused] [--rows 0]
//                               [--reps 3] [--device cpu] [--json out.json]
//
// On the CPU each case runs in a child process of its own (this binary again, --child), so that the peak resident
// set it reports (VmHWM minus the resident set before the call, q/k/v already made) is that case's alone. On CUDA
// the caching allocator's peak is reset between cases. A case that does not fit in memory is reported as such.
#include <ATen/ATen.h>
#include <fmt/format.h>
#include <spawn.h>
#include <sys/wait.h>
#include <torch/version.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iostream>
#include <sstream>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/pi3/attention_cpu.h"
#include "airalign/pi3/layers.h"
#include "airalign/pipeline/runtime_info.h"
#include "bench_timing.h"

extern char** environ;

using namespace airalign;

namespace {

using bench::timed_calls;

// The reference GEMM at this token count (bench_timing.h), in GFLOP/s.
double gemm_gflops(c10::ScalarType dt, c10::Device dev, int64_t m) {
  return bench::reference_gemm_flops(dt, dev, m) * 1e-9;
}

struct Case {
  std::string form;
  int64_t frames = 2;
};

// One case in this process: a JSON object (seconds, peak bytes added, or "error").
nlohmann::json run_case(const Case& c, c10::ScalarType dt, c10::Device dev, int64_t rows, int reps, int64_t heads,
                        int64_t tokens_per_frame) {
  const int64_t T = c.frames * tokens_per_frame, d = 64;
  nlohmann::json r{{"form", c.form}, {"frames", c.frames}, {"tokens", T}, {"heads", heads}};
  if (rows <= 0) rows = pi3::attention_block_rows(1, heads, T);
  if (c.form == "blocked") r["rows"] = rows;
  try {
    auto o = at::TensorOptions().dtype(dt).device(dev);
    auto q = at::randn({1, heads, T, d}, o), k = at::randn({1, heads, T, d}, o), v = at::randn({1, heads, T, d}, o);
    at::NoGradGuard ng;
    std::function<at::Tensor()> f;
    if (c.form == "plain")
      f = [&] { return pi3::attention_plain(q, k, v); };
    else if (c.form == "blocked")
      f = [&, rows] { return pi3::attention_blocked(q, k, v, rows); };
    else if (c.form == "kernel" || c.form == "kernel-avx2" || c.form == "kernel-avx512" ||
             c.form == "kernel-avx512bf16") {
      const auto isa = c.form == "kernel"          ? pi3::attention_kernel_best_isa()
                       : c.form == "kernel-avx2"   ? pi3::AttentionIsa::kAvx2
                       : c.form == "kernel-avx512" ? pi3::AttentionIsa::kAvx512
                                                   : pi3::AttentionIsa::kAvx512Bf16;
      const bool bf16_isa = isa == pi3::AttentionIsa::kAvx512Bf16;
      if (!pi3::attention_kernel_applies(q, k, v) || !pi3::attention_kernel_supported(isa) ||
          (dt == at::kBFloat16 && !bf16_isa)) {
        r["error"] =
            "airalign's kernel needs float32 on a CPU with AVX2 and FMA (kernel-avx512: AVX-512), or bf16 on one with "
            "AVX-512 BF16 (kernel-copies runs bf16 on float32 copies)";
        return r;
      }
      r["isa"] = pi3::attention_isa_name(dt == at::kFloat && bf16_isa ? pi3::AttentionIsa::kAvx512 : isa);
      f = [&, isa] { return pi3::attention_kernel(q, k, v, isa); };
    } else if (c.form == "kernel-copies") {  // what attention() runs for bf16 / f16 on a CPU without avx512_bf16
      if (!pi3::attention_kernel_applies(q, k, v, /*float32_copies=*/true)) {
        r["error"] = "airalign's kernel needs a CPU with AVX2 and FMA";
        return r;
      }
      f = [&] { return pi3::attention_kernel_on_float32_copies(q, k, v); };
    } else if (c.form == "fused") {
#if TORCH_VERSION_MAJOR >= 2
      f = [&] { return at::scaled_dot_product_attention(q, k, v); };
#else
      r["error"] = "no fused attention in libtorch 1.13";
      return r;
#endif
    } else {
      usage_fail(
          "bench_attention: unknown form \"{}\" (plain, blocked, kernel, kernel-avx2, kernel-avx512, "
          "kernel-avx512bf16, "
          "kernel-copies, fused)",
          c.form);
    }
    device_synchronize(dev);
    const int64_t base = dev.is_cuda() ? device_allocated_bytes(dev) : rss_bytes();
    reset_device_peak_memory(dev);
    auto t = timed_calls(reps, dev, [&] { (void)f(); });
    const int64_t peak = device_peak_memory_bytes(dev);
    const double flops = 4.0 * heads * static_cast<double>(T) * T * d;
    r["seconds"] = t[t.size() / 2];
    r["seconds_all"] = t;
    r["gflops"] = flops / t[t.size() / 2] * 1e-9;
    r["peak_added_bytes"] = std::max<int64_t>(0, peak - base);
  } catch (const std::exception& e) {  // a case that does not fit is a result, not a crash of the benchmark
    r["error"] = describe_exception(e).substr(0, 300);
  }
  return r;
}

// The same case in a child process (the CPU's peak resident set cannot be reset within a process).
nlohmann::json run_child(const std::vector<std::string>& base_args, const Case& c) {
  std::vector<std::string> args = base_args;
  args.insert(args.end(), {"--child", c.form + ":" + std::to_string(c.frames)});
  char tmpl[] = "/tmp/bench_attention.XXXXXX";
  const int fd = mkstemp(tmpl);
  if (fd < 0) fail("bench_attention: cannot make a temp file");
  ::close(fd);
  args.insert(args.end(), {"--child-out", tmpl});
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = 0;
  if (posix_spawn(&pid, "/proc/self/exe", nullptr, nullptr, argv.data(), environ) != 0)
    fail("bench_attention: cannot start a child process");
  int status = 0;
  waitpid(pid, &status, 0);
  nlohmann::json r{{"form", c.form}, {"frames", c.frames}};
  std::ifstream in(tmpl);
  std::stringstream ss;
  ss << in.rdbuf();
  std::remove(tmpl);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0 && !ss.str().empty()) return nlohmann::json::parse(ss.str());
  r["error"] = WIFSIGNALED(status) ? fmt::format("killed by signal {} (out of memory?)", WTERMSIG(status))
                                   : fmt::format("exit {}", WEXITSTATUS(status));
  return r;
}

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> v;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');) v.push_back(x);
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"pi3's global attention alone: plain score matrix vs query blocks (vs fused on libtorch 2.x)"};
  std::string device_s = "cpu", dtype_s = "f32", frames_s = "2,8", json_out, child, child_out;
#if TORCH_VERSION_MAJOR >= 2
  std::string forms_s = "plain,blocked,kernel,fused";
#else
  std::string forms_s = "plain,blocked,kernel";
#endif
  int64_t rows = 0, heads = 16, tokens_per_frame = 1029;
  int reps = 3;
  app.add_option("--device", device_s)->capture_default_str();
  app.add_option("--dtype", dtype_s, "f32 | f64 | bf16")->capture_default_str();
  app.add_option("--frames", frames_s, "views in the view-set (global attention over all their tokens)")
      ->capture_default_str();
  app.add_option("--forms", forms_s,
                 "plain | blocked | kernel (airalign's: f32, or bf16 on AVX-512 BF16; -avx2 / -avx512 / -avx512bf16 "
                 "to pick its instruction set) | kernel-copies (bf16 on float32 copies) | fused (libtorch 2.x)")
      ->capture_default_str();
  app.add_option("--rows", rows, "query rows per block of the blocked form (0: what the 1.13 path picks)")
      ->capture_default_str();
  app.add_option("--heads", heads)->capture_default_str();
  app.add_option("--tokens-per-frame", tokens_per_frame, "1029 = 32 x 32 patches at 448 + 5 registers")
      ->capture_default_str();
  app.add_option("--reps", reps)->capture_default_str();
  app.add_option("--json", json_out, "also write the results as JSON here");
  app.add_option("--child", child)->group("");  // internal: FORM:FRAMES in this process
  app.add_option("--child-out", child_out)->group("");
  CLI11_PARSE(app, argc, argv);
  try {
    const int threads = configure_threads();
    const auto dev = parse_device(device_s);
    const auto dt = parse_dtype(dtype_s);
    // airalign's kernel is the CPU's float32 path, and its bf16 one on avx512_bf16 (else on float32 copies): not
    // among the default forms elsewhere
    if (app.count("--forms") == 0) {
      if (dev.is_cuda() || dt == at::kDouble || dt == at::kHalf)
        forms_s.erase(forms_s.find(",kernel"), 7);
      else if (dt == at::kBFloat16 && !pi3::attention_kernel_supported(pi3::AttentionIsa::kAvx512Bf16))
        forms_s.replace(forms_s.find(",kernel"), 7, ",kernel-copies");
    }
    if (!child.empty()) {
      const auto colon = child.find(':');
      Case c{child.substr(0, colon), std::stoll(child.substr(colon + 1))};
      write_file_atomic(child_out, run_case(c, dt, dev, rows, reps, heads, tokens_per_frame).dump() + "\n");
      return 0;
    }
    const auto info = pipeline::runtime_info();
    const std::string dev_name =
        dev.is_cuda() && !info["cuda_devices"].empty()
            ? info["cuda_devices"][dev.has_index() ? dev.index() : 0]["name"].get<std::string>()
            : info["cpu"]["model"].get<std::string>();
    std::cout << fmt::format(
        "bench_attention: {} ({}), libtorch {}, {} threads, {}, {} heads of 64, {} tokens/frame, {}\n", dev.str(),
        dev_name, TORCH_VERSION, threads, dtype_name(dt), heads, tokens_per_frame, bench::openblas_env_text());
    const double gemm = gemm_gflops(dt, dev, 2 * tokens_per_frame);
    std::cout << fmt::format("GEMM [{} x 1024]·[1024 x 4096] in {}: {:.1f} GFLOP/s\n", 2 * tokens_per_frame,
                             dtype_name(dt), gemm);
    nlohmann::json j{
        {"device", dev.str()}, {"device_name", dev_name},          {"libtorch", TORCH_VERSION},
        {"threads", threads},  {"dtype", dtype_name(dt)},          {"gemm_gflops", gemm},
        {"rows", rows},        {"cases", nlohmann::json::array()}, {"openblas_env", bench::openblas_env()}};
    std::vector<std::string> base_args = {argv[0],
                                          "--device",
                                          device_s,
                                          "--dtype",
                                          dtype_s,
                                          "--rows",
                                          std::to_string(rows),
                                          "--reps",
                                          std::to_string(reps),
                                          "--heads",
                                          std::to_string(heads),
                                          "--tokens-per-frame",
                                          std::to_string(tokens_per_frame)};
    std::cout << fmt::format("{:>7} {:>13} {:>7} {:>10} {:>9} {:>8} {:>12}\n", "frames", "form", "tokens", "seconds",
                             "GFLOP/s", "of GEMM", "peak added");
    for (const auto& fs : split_list(frames_s))
      for (const auto& form : split_list(forms_s)) {
        Case c{form, std::stoll(fs)};
        auto r = dev.is_cuda() ? run_case(c, dt, dev, rows, reps, heads, tokens_per_frame) : run_child(base_args, c);
        if (r.contains("error")) {
          std::cout << fmt::format("{:>7} {:>13}  {}\n", c.frames, form, r["error"].get<std::string>());
        } else {
          r["fraction_of_gemm"] = r["gflops"].get<double>() / gemm;
          std::cout << fmt::format("{:>7} {:>13} {:>7} {:>10.4f} {:>9.1f} {:>7.0f}% {:>9.1f} MiB\n", c.frames, form,
                                   r["tokens"].get<int64_t>(), r["seconds"].get<double>(), r["gflops"].get<double>(),
                                   100.0 * r["fraction_of_gemm"].get<double>(),
                                   r["peak_added_bytes"].get<int64_t>() / 1048576.0);
        }
        j["cases"].push_back(r);
        if (!json_out.empty()) write_file_atomic(json_out, j.dump(1) + "\n");
      }
    return 0;
  } catch (const UsageError& e) {
    std::cerr << "bench_attention: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "bench_attention: error: " << describe_exception(e) << "\n";
    return 1;
  }
}
