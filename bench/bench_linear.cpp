// π³'s block products with their bias: where the bias goes (pi3/layers.h BiasForm). For each of a block's four
// Linears at full width (qkv C -> 3C, proj C -> C, fc1 C -> 4C, fc2 4C -> C) on `rows` tokens, the bias inside the
// product (at::linear) and after it (the plain product, then the bias added), the two timed alternately call by call
// so that this VM's drift falls on both alike; each as ms and as a fraction of the reference GEMM measured in the
// same run (bench_timing.h), with the CPU model.
//
//   build/bench/bench_linear [--dtype bf16|f32] [--rows 2058] [--dim 1024] [--reps 15] [--json out.json]
#include <ATen/ATen.h>
#include <fmt/format.h>
#include <torch/version.h>

#include <CLI/CLI.hpp>
#include <iostream>
#include <nlohmann/json.hpp>
#include <vector>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/common/stats.h"
#include "airalign/pi3/layers.h"
#include "bench_timing.h"

using namespace airalign;
using json = nlohmann::json;

int main(int argc, char** argv) {
  CLI::App app{"bench_linear: a block's products with the bias inside and after them"};
  std::string dtype = "bf16", json_out;
  int64_t rows = 2058, dim = 1024;
  int reps = 15;
  app.add_option("--dtype", dtype, "bf16 | f32")->capture_default_str();
  app.add_option("--rows", rows, "tokens (2,058: a pair at 448 px)")->capture_default_str();
  app.add_option("--dim", dim, "block width C")->capture_default_str();
  app.add_option("--reps", reps, "timed calls of each form")->capture_default_str();
  app.add_option("--json", json_out, "also write the results as JSON here");
  CLI11_PARSE(app, argc, argv);
  try {
    if (dtype != "bf16" && dtype != "f32") usage_fail("--dtype '{}' must be bf16 or f32", dtype);
    if (rows < 1 || dim < 1 || reps < 3) usage_fail("--rows, --dim must be >= 1 and --reps >= 3");
    const int threads = configure_threads();
    fix_threads();
    const auto dt = dtype == "bf16" ? at::kBFloat16 : at::kFloat;
    const c10::Device cpu(c10::kCPU);
    const auto cpu_model = cpu_info().model;
    std::cout << fmt::format("bench_linear: cpu ({}), libtorch {}, {} threads, {}, {} x {} rows\n", cpu_model,
                             TORCH_VERSION, threads, bench::openblas_env_text(), dtype, rows);
    at::NoGradGuard ng;
    bench::GemmOperands gemm(dt, cpu, rows);
    const double gemm_before = gemm.rate(cpu, 5);
    struct Shape {
      const char* name;
      int64_t in, out;
    };
    const std::vector<Shape> shapes = {
        {"qkv", dim, 3 * dim}, {"proj", dim, dim}, {"fc1", dim, 4 * dim}, {"fc2", 4 * dim, dim}};
    json results = json::array();
    struct Row {
      const Shape* s;
      double in_ms, after_ms;
    };
    std::vector<Row> measured;
    for (const auto& s : shapes) {
      auto gen = at::make_generator<at::CPUGeneratorImpl>(7);
      pi3::Linear in_product(s.in, s.out, true, pi3::BiasForm::InProduct);
      pi3::Linear after(s.in, s.out, true, pi3::BiasForm::AfterProduct);
      const auto w = (at::randn({s.out, s.in}, gen) / std::sqrt(static_cast<double>(s.in))).to(dt);
      const auto b = at::randn({s.out}, gen).to(dt);
      for (auto* l : {&in_product, &after}) (*l)->weight = w, (*l)->bias = b;
      const auto x = at::randn({1, rows, s.in}, gen).to(dt);
      (void)in_product->forward(x), (void)after->forward(x);  // warm-up
      std::vector<double> t_in, t_after;
      for (int i = 0; i < reps; ++i) {
        for (int k = 0; k < 2; ++k) {
          const bool first = (i + k) % 2 == 0;  // alternate which form goes first
          const double t0 = bench::now_seconds();
          (void)(first ? in_product : after)->forward(x);
          (first ? t_in : t_after).push_back(1000.0 * (bench::now_seconds() - t0));
        }
      }
      measured.push_back({&s, percentile(t_in, 0.5), percentile(t_after, 0.5)});
    }
    const double gemm_after = gemm.rate(cpu, 5);
    const double ref = std::max(gemm_before, gemm_after);
    std::cout << fmt::format("reference GEMM ([{} x 1024] · [1024 x 4096], {}): {:.1f} GFLOP/s before, {:.1f} after\n",
                             rows, dtype, gemm_before * 1e-9, gemm_after * 1e-9);
    std::cout << fmt::format("bias after the product takes effect here: {}\n",
                             pi3::bias_after_product_applies(at::empty({1}, at::TensorOptions().dtype(dt))));
    for (const auto& r : measured) {
      const double flops = 2.0 * static_cast<double>(rows * r.s->in * r.s->out);
      const double f_in = flops / (r.in_ms / 1000.0) / ref, f_after = flops / (r.after_ms / 1000.0) / ref;
      std::cout << fmt::format(
          "  {:<4} [{} -> {}]: bias in the product {:.2f} ms ({:.0f}% of GEMM), after it {:.2f} ms ({:.0f}%): "
          "{:+.1f}%\n",
          r.s->name, r.s->in, r.s->out, r.in_ms, 100 * f_in, r.after_ms, 100 * f_after,
          100 * (r.after_ms / r.in_ms - 1));
      results.push_back({{"name", r.s->name},
                         {"in", r.s->in},
                         {"out", r.s->out},
                         {"in_product_ms", r.in_ms},
                         {"after_product_ms", r.after_ms},
                         {"in_product_fraction_of_gemm", f_in},
                         {"after_product_fraction_of_gemm", f_after}});
    }
    if (!json_out.empty()) {
      json j = {{"cpu", cpu_model},
                {"libtorch", TORCH_VERSION},
                {"threads", threads},
                {"dtype", dtype},
                {"rows", rows},
                {"dim", dim},
                {"reps", reps},
                {"openblas_env", bench::openblas_env()},
                {"gemm_gflops", ref * 1e-9},
                {"products", results}};
      write_file_atomic(json_out, j.dump(1) + "\n");
    }
  } catch (const std::exception& e) {
    std::cerr << "bench_linear: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
