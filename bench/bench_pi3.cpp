// π³ forward benchmark: the full-size architecture (random weights in the real layout, or a checkpoint given with
// --weights) on one pair at 448x448, f32 and bf16: seconds per pair, achieved GFLOP/s from the analytic FLOP count
// (pi3/flops.h) and its ratio to a GEMM of the decoder's MLP shape ([2058 x 1024] · [1024 x 4096]) measured in the
// same run; the feature path (decoder + camera/point decoders, encoder excluded); peak RSS; checkpoint load time.
//
//   build/bench/bench_pi3 [--weights W.safetensors] [--size 448] [--dtype f32|bf16|both] [--no-load]
//                         [google-benchmark flags]
//   build/bench/bench_pi3 --load-memory [--weights W.safetensors]
//
// --load-memory measures what a load costs and nothing else: for f32 (zero-copy, the file's pages mapped) and bf16
// (converted copies), one child process loads the whole model and one only the feature path (pi3::Parts::Features,
// what `extract`, `align` and `follow` load); each child's peak RSS, load seconds and bytes of the file paged in.
//
// Without --weights a full-size random checkpoint is written to $TMPDIR (3.8 GB) to time a real load. The GEMM is
// measured before and after the model runs and the faster of the two is the reference (this VM's speed drifts).
// Peak RSS is per process: run with --dtype f32 and --dtype bf16 separately for each precision's own peak.
#include <ATen/ATen.h>
#include <benchmark/benchmark.h>
#include <spdlog/spdlog.h>
#include <torch/version.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>

#include "airalign/common/runtime.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/flops.h"
#include "airalign/pi3/model.h"

using namespace airalign;

namespace {

int64_t g_size = 448;
std::string g_weights;
pi3::Pi3 g_f32{nullptr}, g_bf16{nullptr};

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void gemm(benchmark::State& st, c10::ScalarType dt) {
  const int64_t M = 2 * (g_size / 14) * (g_size / 14) + 10, K = 1024, N = 4096;
  auto a = at::randn({M, K}).to(dt), b = at::randn({K, N}).to(dt), c = at::empty({M, N}, dt);
  at::mm_out(c, a, b);
  for (auto _ : st) {
    at::mm_out(c, a, b);
    benchmark::DoNotOptimize(c.data_ptr());
  }
  double flops = 2.0 * M * K * N;
  st.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_GemmF32(benchmark::State& st) {
  gemm(st, at::kFloat);
}
void BM_GemmBF16(benchmark::State& st) {
  gemm(st, at::kBFloat16);
}

at::Tensor pair_images() {
  auto g = at::make_generator<at::CPUGeneratorImpl>(42);
  return at::rand({1, 2, 3, g_size, g_size}, g);
}

void forward(benchmark::State& st, pi3::Pi3& m) {
  if (m.is_empty()) {
    st.SkipWithError("model not loaded");
    return;
  }
  at::NoGradGuard ng;
  auto imgs = pair_images();
  for (auto _ : st) benchmark::DoNotOptimize(m->forward(imgs).points.data_ptr());
  double flops = pi3::forward_flops(m->config(), 1, 2, g_size, g_size).total();
  st.counters["TFLOP/pair"] = flops * 1e-12;
  st.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["pairs/s"] = benchmark::Counter(1, benchmark::Counter::kIsIterationInvariantRate);
  st.counters["peak_rss_GB"] = static_cast<double>(peak_rss_bytes()) / 1e9;
}

void features(benchmark::State& st, pi3::Pi3& m) {
  if (m.is_empty()) {
    st.SkipWithError("model not loaded");
    return;
  }
  at::NoGradGuard ng;
  auto imgs = pair_images()[0];
  auto tokens = m->encode(imgs);
  const int64_t ph = g_size / 14;
  for (auto _ : st) benchmark::DoNotOptimize(m->features(tokens, 1, 2, ph, ph).cam.data_ptr());
  double flops = pi3::feature_flops_per_pair(m->config(), g_size, g_size).total();
  st.counters["TFLOP/pair"] = flops * 1e-12;
  st.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_Pi3ForwardF32(benchmark::State& st) {
  forward(st, g_f32);
}
void BM_Pi3ForwardBF16(benchmark::State& st) {
  forward(st, g_bf16);
}
void BM_Pi3FeaturePathF32(benchmark::State& st) {
  features(st, g_f32);
}
void BM_Pi3FeaturePathBF16(benchmark::State& st) {
  features(st, g_bf16);
}

// Prints the ratio lines after the run, from the reporter's results.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const auto& r : runs) {
      if (r.aggregate_name != "median") continue;  // medians of 3 repetitions
      auto it = r.counters.find("GFLOP/s");
      if (it == r.counters.end()) continue;
      double v = it->second.value;
      std::string name = r.benchmark_name();
      if (name.find("Gemm") != std::string::npos) {
        double& g = name.find("BF16") != std::string::npos ? gemm_bf16 : gemm_f32;
        g = std::max(g, v);
      } else {
        model_runs.emplace_back(name, v);
      }
    }
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    for (const auto& [name, v] : model_runs) {
      double g = name.find("BF16") != std::string::npos ? gemm_bf16 : gemm_f32;
      if (g > 0)
        std::cout << fmt::format(
            "{}: {:.1f} GFLOP/s = {:.1f}% of the same-run GEMM ({:.1f} GFLOP/s, best of before/after)\n", name, v,
            100.0 * v / g, g);
    }
  }
  double gemm_f32 = 0, gemm_bf16 = 0;
  std::vector<std::pair<std::string, double>> model_runs;
};

}  // namespace

// The child of --load-memory: loads `path` with `parts` in `dtype`, prints one line "load-child {json}".
int load_child(const std::string& path, const std::string& parts, const std::string& dtype) {
  const long long rss0 = rss_bytes();
  auto t0 = std::chrono::steady_clock::now();
  auto l = pi3::load_pi3(path, "", pi3::Precision::make(dtype == "bf16" ? at::kBFloat16 : at::kFloat, at::kCPU),
                         parts == "features" ? pi3::Parts::Features : pi3::Parts::All);
  const double secs = seconds_since(t0);
  std::cout << fmt::format(
                   "load-child {{\"parts\": \"{}\", \"dtype\": \"{}\", \"seconds\": {:.3f}, \"rss_before\": {}, "
                   "\"peak_rss\": {}, \"rss\": {}, \"bytes_paged\": {}, \"bytes_released\": {}, \"parameters\": {}, "
                   "\"skipped_parameters\": {}}}",
                   parts, dtype, secs, rss0, peak_rss_bytes(), rss_bytes(), l.stats.bytes_paged, l.stats.bytes_released,
                   l.stats.parameters, l.stats.skipped_parameters)
            << std::endl;
  return 0;
}

// --load-memory: the four children, one after another, and their figures side by side.
int load_memory(const std::string& path) {
  std::cout << fmt::format("load memory: {} ({:.2f} GB); each row is a fresh process that only loads it\n", path,
                           std::filesystem::file_size(path) / 1e9);
  std::cout << fmt::format("{:<6} {:<9} {:>9} {:>14} {:>14} {:>13} {:>13}\n", "dtype", "parts", "load s",
                           "peak RSS MiB", "RSS after MiB", "paged in MiB", "parameters");
  for (const char* dtype : {"f32", "bf16"}) {
    long long whole = 0;
    for (const char* parts : {"all", "features"}) {
      const std::string cmd = fmt::format("'{}' --load-child {} {} '{}'",
                                          std::filesystem::read_symlink("/proc/self/exe").string(), parts, dtype, path);
      FILE* f = ::popen(cmd.c_str(), "r");
      if (!f) throw std::runtime_error("bench_pi3: cannot start " + cmd);
      std::string out;
      char buf[4096];
      while (std::fgets(buf, sizeof buf, f)) out += buf;
      const int rc = ::pclose(f);
      const auto at = out.find("load-child ");
      if (rc != 0 || at == std::string::npos) {
        std::cerr << "bench_pi3: the load child failed (" << cmd << "):\n" << out;
        return 1;
      }
      auto j = nlohmann::json::parse(out.substr(at + 11, out.find('\n', at) - at - 11));
      const long long peak = j["peak_rss"].get<long long>();
      if (std::string(parts) == "all") whole = peak;
      std::cout << fmt::format("{:<6} {:<9} {:>9.2f} {:>14.0f} {:>14.0f} {:>13.0f} {:>13}{}\n", dtype, parts,
                               j["seconds"].get<double>(), peak / 1048576.0, j["rss"].get<long long>() / 1048576.0,
                               j["bytes_paged"].get<double>() / 1048576.0, j["parameters"].get<long long>(),
                               whole > 0 && peak != whole
                                   ? fmt::format("  ({:+.1f}% peak)", 100.0 * (double(peak) / double(whole) - 1))
                                   : "");
    }
  }
  return 0;
}

// A full-size checkpoint with seeded random weights in the published layout, written to $TMPDIR (3.8 GB).
std::filesystem::path write_random_checkpoint() {
  const auto tmp = std::filesystem::temp_directory_path() / "airalign-bench-pi3-full.safetensors";
  auto t0 = std::chrono::steady_clock::now();
  pi3::Pi3 m(pi3::Pi3Config::full());
  pi3::init_random_weights(*m, 0);
  io::NamedTensors ts;
  for (const auto& kv : m->named_parameters(true)) ts.emplace_back(kv.key(), kv.value());
  for (const auto& kv : m->named_buffers(true)) ts.emplace_back(kv.key(), kv.value());
  io::write_safetensors(tmp.string(), ts);
  std::cout << fmt::format("wrote a full-size random checkpoint ({:.2f} GB) in {:.1f}s\n",
                           std::filesystem::file_size(tmp) / 1e9, seconds_since(t0));
  return tmp;
}

// The models to time (g_f32, g_bf16 as `which` asks): loaded from `path` with the load timed, or random in memory.
void prepare_models(const std::string& path, const std::string& which) {
  if (!path.empty()) {
    auto t0 = std::chrono::steady_clock::now();
    auto l = pi3::load_pi3(path, "", pi3::Precision::make(at::kFloat, at::kCPU));
    double load = seconds_since(t0);
    std::cout << fmt::format(
        "checkpoint load (f32, mmap): {:.3f}s for {} tensors ({} zero-copy, paged in {:.3f}s), {} parameters\n", load,
        l.stats.tensors, l.stats.zero_copy, l.stats.prefault_seconds, l.stats.parameters);
    if (which != "bf16") g_f32 = l.model;
    l.model = pi3::Pi3(nullptr);
    if (which != "f32") {
      t0 = std::chrono::steady_clock::now();
      auto lb = pi3::load_pi3(path, "", pi3::Precision::make(at::kBFloat16, at::kCPU));
      std::cout << fmt::format("checkpoint load (bf16 trunk, converted): {:.3f}s\n", seconds_since(t0));
      g_bf16 = lb.model;
    }
  } else {
    if (which != "bf16") {
      g_f32 = pi3::Pi3(pi3::Pi3Config::full());
      pi3::init_random_weights(*g_f32, 0);
    }
    if (which != "f32") {
      g_bf16 = pi3::Pi3(pi3::Pi3Config::full());
      pi3::init_random_weights(*g_bf16, 0);
      g_bf16->set_precision(pi3::Precision::make(at::kBFloat16, at::kCPU));
    }
  }
}

void register_benchmarks(const std::string& which) {
  benchmark::RegisterBenchmark("GemmF32", BM_GemmF32)
      ->Unit(benchmark::kMillisecond)
      ->MinTime(2.0)
      ->Repetitions(3)
      ->ReportAggregatesOnly(true)
      ->UseRealTime();
  benchmark::RegisterBenchmark("GemmBF16", BM_GemmBF16)
      ->Unit(benchmark::kMillisecond)
      ->MinTime(2.0)
      ->Repetitions(3)
      ->ReportAggregatesOnly(true)
      ->UseRealTime();
  if (which != "bf16") {
    benchmark::RegisterBenchmark("Pi3ForwardF32", BM_Pi3ForwardF32)
        ->Unit(benchmark::kSecond)
        ->Iterations(1)
        ->Repetitions(3)
        ->ReportAggregatesOnly(true)
        ->UseRealTime();
    benchmark::RegisterBenchmark("Pi3FeaturePathF32", BM_Pi3FeaturePathF32)
        ->Unit(benchmark::kSecond)
        ->Iterations(1)
        ->Repetitions(3)
        ->ReportAggregatesOnly(true)
        ->UseRealTime();
  }
  if (which != "f32") {
    benchmark::RegisterBenchmark("Pi3ForwardBF16", BM_Pi3ForwardBF16)
        ->Unit(benchmark::kSecond)
        ->Iterations(1)
        ->Repetitions(3)
        ->ReportAggregatesOnly(true)
        ->UseRealTime();
    benchmark::RegisterBenchmark("Pi3FeaturePathBF16", BM_Pi3FeaturePathBF16)
        ->Unit(benchmark::kSecond)
        ->Iterations(1)
        ->Repetitions(3)
        ->ReportAggregatesOnly(true)
        ->UseRealTime();
  }
  benchmark::RegisterBenchmark("GemmF32/after", BM_GemmF32)
      ->Unit(benchmark::kMillisecond)
      ->MinTime(2.0)
      ->Repetitions(3)
      ->ReportAggregatesOnly(true)
      ->UseRealTime();
  benchmark::RegisterBenchmark("GemmBF16/after", BM_GemmBF16)
      ->Unit(benchmark::kMillisecond)
      ->MinTime(2.0)
      ->UseRealTime();
}

// Warm-up outside the timed runs, reported: the first pair after the load (work buffers allocated for the first
// time; the mapped weights were paged in by the load) against the second, warm one.
void report_first_pair() {
  // first time; the mapped weights were paged in by the load) against the second, warm one.
  at::NoGradGuard ng;
  auto imgs = pair_images();
  for (auto [m, name] : {std::pair{&g_f32, "f32"}, std::pair{&g_bf16, "bf16"}}) {
    if (m->is_empty()) continue;
    auto t0 = std::chrono::steady_clock::now();
    (*m)->forward(imgs);
    const double first = seconds_since(t0);
    t0 = std::chrono::steady_clock::now();
    (*m)->forward(imgs);
    const double second = seconds_since(t0);
    std::cout << fmt::format("first pair after start ({}): {:.2f}s, the next (warm): {:.2f}s ({:+.1f}%)\n", name, first,
                             second, 100 * (first / second - 1));
  }
}

int main(int argc, char** argv) {
  if (argc == 5 && std::string(argv[1]) == "--load-child") return load_child(argv[4], argv[2], argv[3]);
  CLI::App app{
      "bench_pi3: the full-size pi3 forward and feature path timed against the same run's GEMM (also takes "
      "Google Benchmark's --benchmark_* flags)"};
  bool no_load = false, load_mem = false;
  std::string which = "both";
  app.add_option("--weights", g_weights, "pi3 checkpoint (default: a full-size random one written to $TMPDIR)");
  app.add_option("--size", g_size, "input side in pixels, a multiple of 14")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--dtype", which, "f32 | bf16 | both")
      ->capture_default_str()
      ->check(CLI::IsMember({"f32", "bf16", "both"}));
  app.add_flag("--no-load", no_load, "random weights in memory: no checkpoint written or loaded");
  app.add_flag("--load-memory", load_mem,
               "only measure loads: peak memory, seconds and bytes paged of the whole model and the feature path, "
               "each in a fresh process");
  bool help = false;
  for (int i = 1; i < argc; ++i) help = help || std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h";
  if (!help) benchmark::Initialize(&argc, argv);  // takes the --benchmark_* flags; the rest are ours
  CLI11_PARSE(app, argc, argv);
  if (g_size % 14 != 0) {
    std::cerr << "bench_pi3: --size " << g_size << " must be a multiple of 14\n";
    return 2;
  }
  const bool do_load = !no_load;
  int threads = configure_threads();
  const char* ct = std::getenv("OPENBLAS_CORETYPE");
  const char* l2 = std::getenv("OPENBLAS_L2_SIZE");
  std::cout << fmt::format("bench_pi3: {} threads, libtorch {}, OPENBLAS_CORETYPE={} OPENBLAS_L2_SIZE={}{}\n", threads,
                           TORCH_VERSION, ct ? ct : "(unset)", l2 ? l2 : "(unset)",
                           (ct || l2) ? "" : "  [unset by the caller: OpenBLAS picks its own kernel]");
  std::string path = g_weights;
  std::filesystem::path tmp;
  if (path.empty() && do_load) {
    tmp = write_random_checkpoint();
    path = tmp.string();
  }
  if (load_mem) {
    if (path.empty()) {
      std::cerr << "bench_pi3: --load-memory needs a checkpoint (--weights, or no --no-load)\n";
      return 2;
    }
    const int rc = load_memory(path);
    if (!tmp.empty()) std::filesystem::remove(tmp);
    return rc;
  }
  prepare_models(path, which);
  register_benchmarks(which);
  report_first_pair();
  RatioReporter rep;
  benchmark::RunSpecifiedBenchmarks(&rep);
  std::cout << fmt::format("peak RSS: {:.2f} GB\n", peak_rss_bytes() / 1e9);
  if (!tmp.empty()) std::filesystem::remove(tmp);
  benchmark::Shutdown();
  return 0;
}
