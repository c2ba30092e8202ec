// π³ throughput on one device (cpu or cuda) at several batch sizes, as the GPU check needs it: the full forward of
// B pairs (2B views) and the feature path of B unordered pairs (decoder + camera/point decoders on B view-pairs whose
// encoder tokens are ready), in each dtype, with seconds per call, pairs/s, TFLOP/s from the analytic counts
// (pi3/flops.h), the fraction of the same run's bf16 GEMM rate (and of the dtype's own), and the device's peak
// memory. A configuration that does not fit is reported as such, not fatal.
//
//   build/bench/bench_device [--device cuda] [--config full|tiny] [--size 448] [--dtypes bf16,f32]
//                            [--batches 1,4,16,64] [--reps 3] [--json out.json]
//
// It also times one decoder block of a pair (frame: 2 sequences of 1029 tokens at 448; global: 1 of 2058).
//
// Random weights in the real layout (the numbers do not depend on the weights). Medians of --reps timed calls after
// one warm-up call; every timed call ends with a device synchronisation.
#include <ATen/ATen.h>
#include <fmt/format.h>
#include <torch/version.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <fstream>
#include <iostream>
#include <sstream>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/pi3/flops.h"
#include "airalign/pi3/model.h"
#include "airalign/pipeline/runtime_info.h"
#include "bench_timing.h"

using namespace airalign;

namespace {

using bench::median_seconds;

// The reference GEMM (bench_timing.h) in TFLOP/s.
double gemm_tflops(c10::ScalarType dt, c10::Device dev, int64_t m) {
  return bench::reference_gemm_flops(dt, dev, m) * 1e-12;
}

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> v;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');) v.push_back(x);
  return v;
}

std::vector<int64_t> parse_list(const std::string& s) {
  std::vector<int64_t> out;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');) out.push_back(std::stoll(x));
  return out;
}

}  // namespace

// The GEMM rates both timings are measured against, TFLOP/s.
struct Gemms {
  double bf16 = 0, f32 = 0;
};

// One decoder block of a pair at this size, frame (2 sequences of L tokens) and global (1 of 2L), as the
// attention-heavy unit of the backbone: 24 C^2 per token for the projections and the MLP, 4 T^2 C per sequence
// for the scores and their product with v.
void time_blocks(const pi3::Pi3Config& cfg, c10::Device dev, int64_t size, int reps, const std::string& dtypes_s,
                 const Gemms& g, nlohmann::json& j) {
  const int64_t ph = size / 14;
  const double gemm_bf16 = g.bf16, gemm_f32 = g.f32;
  pi3::Pi3 blk_model(cfg);  // only its first decoder block is used
  auto& blk = blk_model->decoder->at<pi3::BlockImpl>(0);
  for (auto& t : blk.parameters()) t.normal_(0.0, 0.02);
  const int64_t C = cfg.decoder.dim, R = cfg.decoder.num_register_tokens, L = R + ph * ph;
  auto pos = at::zeros({2, L, 2}, at::kLong);
  for (int64_t y = 0; y < ph; ++y)
    for (int64_t x = 0; x < ph; ++x) {
      pos.select(1, R + y * ph + x).select(1, 0).fill_(y + 1);
      pos.select(1, R + y * ph + x).select(1, 1).fill_(x + 1);
    }
  pos = pos.to(dev);
  for (const auto& dts : split_list(dtypes_s)) {
    const auto dt = parse_dtype(dts);
    blk_model->set_precision(pi3::Precision::make(dt, dev));
    const auto prec = blk_model->precision();
    auto rope = pi3::make_rope_tables(pos, C / cfg.decoder.num_heads, cfg.rope.freq, prec.compute);
    auto x = at::randn({2, L, C}, at::TensorOptions().device(dev).dtype(prec.act));
    at::NoGradGuard ng;
    for (bool global : {false, true}) {
      const int64_t S = global ? 1 : 2, T = global ? 2 * L : L;
      auto xs = x.reshape({S, T, C});
      auto rs = rope.reshaped(S, T);
      const double s = median_seconds(reps, dev, [&] { (void)blk.forward(xs, &rs); });
      const double flops = 24.0 * S * T * C * C + 4.0 * S * static_cast<double>(T) * T * C;
      const double tf = flops / s * 1e-12;
      const double own = dt == c10::kBFloat16 ? gemm_bf16 : gemm_f32;
      std::cout << fmt::format("block    {:>4} {}: {:.4f} s, {:.2f} TFLOP/s = {:.1f}% of {} GEMM\n", dts,
                               global ? "global (1 x 2L)" : "frame (2 x L)  ", s, tf, 100 * tf / own, dts);
      j["blocks"].push_back({{"dtype", dts},
                             {"kind", global ? "global" : "frame"},
                             {"tokens", T},
                             {"sequences", S},
                             {"seconds", s},
                             {"tflops", tf},
                             {"fraction_of_own_gemm", tf / own},
                             {"fraction_of_bf16_gemm", tf / gemm_bf16}});
    }
  }
}

// The whole forward and the feature path per call of B pairs, for each dtype and batch; a size that fails (out of
// memory) is reported and skipped.
void time_batches(const pi3::Pi3Config& cfg, c10::Device dev, int64_t size, int reps, const std::string& dtypes_s,
                  const std::string& batches_s, const Gemms& g, nlohmann::json& j) {
  const int64_t ph = size / 14;
  const double gemm_bf16 = g.bf16, gemm_f32 = g.f32;
  const double fwd_flops = pi3::forward_flops(cfg, 1, 2, size, size).total();
  const double feat_flops = pi3::feature_flops_per_pair(cfg, size, size).total();
  pi3::Pi3 m(cfg);
  pi3::init_random_weights(*m, 0);
  for (const auto& dts : split_list(dtypes_s)) {
    const auto dt = parse_dtype(dts);
    m->set_precision(pi3::Precision::make(dt, dev));
    for (int64_t B : parse_list(batches_s)) {
      for (const char* what : {"forward", "features"}) {
        nlohmann::json r{{"dtype", dts}, {"batch_pairs", B}, {"what", what}};
        try {
          at::NoGradGuard ng;
          reset_device_peak_memory(dev);
          auto imgs = at::rand({B, 2, 3, size, size}, at::TensorOptions().device(dev));
          double s;
          if (std::string(what) == "forward") {
            s = median_seconds(reps, dev, [&] { (void)m->forward(imgs); });
          } else {
            auto tok = m->encode(imgs.flatten(0, 1));
            s = median_seconds(reps, dev, [&] { (void)m->features(tok, B, 2, ph, ph); });
          }
          const double flops = B * (std::string(what) == "forward" ? fwd_flops : feat_flops);
          const double tf = flops / s * 1e-12;
          const double own = dt == c10::kBFloat16 ? gemm_bf16 : gemm_f32;
          r.update({{"seconds", s},
                    {"pairs_per_s", B / s},
                    {"tflop_per_pair", flops / B * 1e-12},
                    {"tflops", tf},
                    {"fraction_of_bf16_gemm", tf / gemm_bf16},
                    {"fraction_of_own_gemm", tf / own},
                    {"peak_memory_gb", static_cast<double>(device_peak_memory_bytes(dev)) / 1e9}});
          std::cout << fmt::format(
              "{:<8} {:>4} {:>3} pairs: {:.4f} s/call, {:.2f} pairs/s, {:.2f} TFLOP/s = {:.1f}% of bf16 GEMM "
              "({:.1f}% of {} GEMM), peak {:.2f} GB\n",
              what, dts, B, s, B / s, tf, 100 * tf / gemm_bf16, 100 * tf / own, dts, r["peak_memory_gb"].get<double>());
        } catch (const std::exception& e) {
          // Out of memory (or any failure) at this size: say so and go on with the next one.
          r["error"] = describe_exception(e).substr(0, 300);
          std::cout << fmt::format("{:<8} {:>4} {:>3} pairs: FAILED: {}\n", what, dts, B,
                                   r["error"].get<std::string>());
        }
        j["runs"].push_back(r);
      }
    }
  }
}

int main(int argc, char** argv) {
  CLI::App app{"bench_device: pi3 forward and feature path per batch of pairs on one device"};
  std::string device_s = "cpu", config = "full", dtypes_s = "bf16,f32", batches_s = "1,4,16,64", json_out;
  int64_t size = 448;
  int reps = 3;
  app.add_option("--device", device_s)->capture_default_str();
  app.add_option("--config", config, "full | tiny | a pi3 config JSON")->capture_default_str();
  app.add_option("--size", size, "input size (square, multiple of 14)")->capture_default_str();
  app.add_option("--dtypes", dtypes_s)->capture_default_str();
  app.add_option("--batches", batches_s, "pairs per call")->capture_default_str();
  app.add_option("--reps", reps)->capture_default_str();
  app.add_option("--json", json_out, "also write the results as JSON here");
  bool blocks_only = false;
  app.add_flag("--blocks-only", blocks_only, "time the decoder blocks and the GEMMs only");
  CLI11_PARSE(app, argc, argv);
  try {
    const int threads = configure_threads();
    const auto dev = parse_device(device_s);
    pi3::Pi3Config cfg = config == "full"   ? pi3::Pi3Config::full()
                         : config == "tiny" ? pi3::Pi3Config::small()
                                            : pi3::Pi3Config::from_file(config);
    const auto info = pipeline::runtime_info();
    const std::string dev_name =
        dev.is_cuda() && !info["cuda_devices"].empty()
            ? info["cuda_devices"][dev.has_index() ? dev.index() : 0]["name"].get<std::string>()
            : info["cpu"]["model"].get<std::string>();
    std::cout << fmt::format("bench_device: {} ({}), libtorch {}, {} threads, config {}, {}x{}\n", dev.str(), dev_name,
                             TORCH_VERSION, threads, config, size, size);
    const int64_t ph = size / 14;
    const int64_t tokens = 2 * (ph * ph + cfg.decoder.num_register_tokens);
    const int64_t gemm_m = dev.is_cuda() ? 16384 : 2 * tokens;
    const double gemm_bf16 = gemm_tflops(c10::kBFloat16, dev, gemm_m);
    const double gemm_f32 = gemm_tflops(c10::kFloat, dev, gemm_m);
    std::cout << fmt::format("GEMM [{} x 1024]·[1024 x 4096]: bf16 {:.2f} TFLOP/s, f32 {:.2f} TFLOP/s\n", gemm_m,
                             gemm_bf16, gemm_f32);
    nlohmann::json j{{"device", dev.str()},
                     {"device_name", dev_name},
                     {"libtorch", TORCH_VERSION},
                     {"threads", threads},
                     {"config", config},
                     {"image_size", size},
                     {"gemm_tflops", {{"bf16", gemm_bf16}, {"f32", gemm_f32}}},
                     {"blocks", nlohmann::json::array()},
                     {"runs", nlohmann::json::array()}};
    time_blocks(cfg, dev, size, reps, dtypes_s, {gemm_bf16, gemm_f32}, j);
    if (blocks_only) {
      if (!json_out.empty()) write_file_atomic(json_out, j.dump(1) + "\n");
      return 0;
    }
    time_batches(cfg, dev, size, reps, dtypes_s, batches_s, {gemm_bf16, gemm_f32}, j);
    if (!json_out.empty()) write_file_atomic(json_out, j.dump(1) + "\n");
  } catch (const std::exception& e) {
    std::cerr << "bench_device: error: " << describe_exception(e) << "\n";
    return 1;
  }
  return 0;
}
