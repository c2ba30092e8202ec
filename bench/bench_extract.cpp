// Extraction engine vs the naive plan on one synthetic scene: the engine (features/extract.h: encoder once per
// image, decoder once per unordered pair, no conf decoder or pixel heads) against a full π³ forward per ordered
// pair, in the same run, over all N² ordered pairs of N images (self-pairs included). Reports pairs/s, the
// speed-up, achieved GFLOP/s of each plan (analytic counts, pi3/flops.h) and their ratio to a GEMM of the
// decoder's shape measured in the same run. The naive plan gets its images decoded once, so only compute differs.
//
//   build/bench/bench_extract [--config tiny|full|FILE] [--images 54] [--image-size 448] [--dtype f32|bf16]
//                             [--device cpu|cuda] [--batch 4|0=auto] [--no-naive] [--json out.json]
//
// tiny = the fixture's small π³ (tests/data/pi3_tiny/config.json dims); full = the published size (use fewer
// images there: 2916 full-size pairs take hours on 2 cores).
#include <ATen/ATen.h>
#include <spdlog/spdlog.h>
#include <torch/version.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include "airalign/common/device_info.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/data/pairuav.h"
#include "airalign/data/synth.h"
#include "airalign/features/extract.h"
#include "airalign/io/image.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/flops.h"
#include "airalign/pi3/model.h"

using namespace airalign;
namespace fs = std::filesystem;

namespace {

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double gemm_gflops(c10::ScalarType dt, int64_t M, c10::Device dev) {
  auto o = at::TensorOptions().dtype(dt).device(dev);
  auto a = at::randn({M, 1024}, o), w = at::randn({4096, 1024}, o);
  auto c = at::empty({M, 4096}, o);
  double best = 0;
  for (int rep = 0; rep < 3; ++rep) {
    at::mm_out(c, a, w.t());
    device_synchronize(dev);
    auto t0 = std::chrono::steady_clock::now();
    const int n = 5;
    for (int i = 0; i < n; ++i) at::mm_out(c, a, w.t());
    device_synchronize(dev);
    best = std::max(best, 2.0 * M * 1024 * 4096 * n / since(t0) * 1e-9);
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"extraction engine vs naive per-pair pi3"};
  std::string config = "tiny", dtype_s = "f32";
  int images = 54;
  int64_t size = 448;
  app.add_option("--config", config, "tiny | full | a pi3 config JSON")->capture_default_str();
  app.add_option("--images", images, "images in the scene (all N^2 ordered pairs are extracted)")
      ->capture_default_str();
  app.add_option("--image-size", size, "pi3 input size")->capture_default_str();
  app.add_option("--dtype", dtype_s, "f32 | bf16")->capture_default_str();
  std::string device_s = "cpu", json_out;
  int64_t batch = 4;
  bool no_naive = false;
  app.add_option("--device", device_s)->capture_default_str();
  app.add_option("--batch", batch, "unordered pairs per decoder run of the engine (0: auto, as extract --batch auto)")
      ->capture_default_str();
  app.add_flag("--no-naive", no_naive, "time the engine only (the naive plan is N^2 full forwards)");
  app.add_option("--json", json_out, "also write the results as JSON here");
  CLI11_PARSE(app, argc, argv);
  const auto device = parse_device(device_s);
  spdlog::set_level(spdlog::level::warn);
  int threads = configure_threads();
  const char* ct = std::getenv("OPENBLAS_CORETYPE");
  const char* l2 = std::getenv("OPENBLAS_L2_SIZE");
  std::cout << fmt::format("bench_extract: {} threads, libtorch {}, OPENBLAS_CORETYPE={} OPENBLAS_L2_SIZE={}\n",
                           threads, TORCH_VERSION, ct ? ct : "(unset)", l2 ? l2 : "(unset)");
  pi3::Pi3Config cfg = config == "tiny"   ? pi3::Pi3Config::small()
                       : config == "full" ? pi3::Pi3Config::full()
                                          : pi3::Pi3Config::from_file(config);
  auto dtype = parse_dtype(dtype_s);
  auto tmp = fs::temp_directory_path() / fmt::format("airalign-bench-extract-{}", ::getpid());
  fs::create_directories(tmp);
  data::SynthOptions so;
  so.out_dir = tmp / "data";
  so.train_scenes = 1;
  so.test_scenes = 0;
  so.frames = images;
  so.image_size = static_cast<int>(size);
  so.progress = false;
  data::generate_synth(so);
  auto weights = (tmp / "w.safetensors").string();
  {
    pi3::Pi3 m(cfg);
    pi3::init_random_weights(*m, 0);
    io::NamedTensors ts;
    for (const auto& kv : m->named_parameters(true)) ts.emplace_back(kv.key(), kv.value());
    for (const auto& kv : m->named_buffers(true)) ts.emplace_back(kv.key(), kv.value());
    io::write_safetensors(weights, ts, {{"airalign_config", cfg.to_json().dump()}});
  }
  const int64_t n_pairs = static_cast<int64_t>(images) * images;
  const int64_t unordered = static_cast<int64_t>(images) * (images - 1) / 2 + images;
  const int64_t L = 2 * (size / 14) * (size / 14) + 10;
  std::cout << fmt::format(
      "scene: {} images at {}x{}, {} ordered pairs ({} decoder runs for the engine), {} config, {}\n", images, size,
      size, n_pairs, unordered, config, dtype_s);
  const double gemm_before = gemm_gflops(dtype, L, device);

  // engine
  features::ExtractOptions e;
  e.data_root = so.out_dir.string();
  e.weights = weights;
  e.out = (tmp / "store").string();
  e.image_size = size;
  e.dtype = dtype_s;
  e.device = device_s;
  e.batch = batch;
  e.shard = "0/1";
  auto t0 = std::chrono::steady_clock::now();
  auto s = features::run_extract(e);
  const double t_engine = since(t0);

  // naive: full π³ per ordered pair, images decoded once beforehand
  double t_naive = 0;
  if (!no_naive) {
    auto index = data::load_pair_index(so.out_dir.string(), data::Split::Train);
    auto model = pi3::load_pi3(weights, "", pi3::Precision::make(dtype, device)).model;
    std::map<std::string, at::Tensor> decoded;
    for (const auto& img : index.images()) decoded[img] = io::load_image(index.path(img), {size, size}).to(device);
    at::NoGradGuard ng;
    t0 = std::chrono::steady_clock::now();
    for (const auto& p : index.pairs) {
      auto out = model->forward(at::stack({decoded.at(p.image_a), decoded.at(p.image_b)}).unsqueeze(0));
      (void)out;
    }
    device_synchronize(device);
    t_naive = since(t0);
  }
  const double gemm_after = gemm_gflops(dtype, L, device);
  const double gemm = std::max(gemm_before, gemm_after);

  const double f_naive = n_pairs * pi3::forward_flops(cfg, 1, 2, size, size).total();
  const double f_engine = images * pi3::encoder_flops_per_image(cfg, size, size) +
                          unordered * pi3::feature_flops_per_pair(cfg, size, size).total();
  std::cout << fmt::format("engine: {:.2f}s, {:.2f} pairs/s, {:.1f} GFLOP/s ({:.1f}% of GEMM), {} shards\n", t_engine,
                           n_pairs / t_engine, f_engine / t_engine * 1e-9, 100 * f_engine / t_engine * 1e-9 / gemm,
                           s.shards_written);
  if (!no_naive) {
    std::cout << fmt::format("naive:  {:.2f}s, {:.2f} pairs/s, {:.1f} GFLOP/s ({:.1f}% of GEMM)\n", t_naive,
                             n_pairs / t_naive, f_naive / t_naive * 1e-9, 100 * f_naive / t_naive * 1e-9 / gemm);
    std::cout << fmt::format("speed-up: {:.2f}x (FLOP ratio {:.2f}x)\n", t_naive / t_engine, f_naive / f_engine);
  }
  std::cout << fmt::format(
      "GEMM [{} x 1024]·[1024 x 4096] {} on {}: {:.1f} GFLOP/s (best of before {:.1f} / after "
      "{:.1f})\n",
      L, dtype_s, device.str(), gemm, gemm_before, gemm_after);
  // PairUAV at this rate: 701 training and 951 test scenes of 54 images, every ordered pair (docs/pairuav.md §4)
  const double pairs_per_s = n_pairs / t_engine;
  const double pairuav_pairs = 2044116.0 + 2773116.0;
  const double hours = images == 54 ? pairuav_pairs / pairs_per_s / 3600.0 : 0.0;
  if (images == 54)
    std::cout << fmt::format("projected: all {:.0f} PairUAV train + test pairs in {:.1f} h on this device\n",
                             pairuav_pairs, hours);
  if (!json_out.empty()) {
    nlohmann::json j{{"device", device.str()},
                     {"config", config},
                     {"dtype", dtype_s},
                     {"images", images},
                     {"image_size", size},
                     {"batch", batch},
                     {"batch_used", s.batch},
                     {"ordered_pairs", n_pairs},
                     {"engine_seconds", t_engine},
                     {"engine_pairs_per_s", pairs_per_s},
                     {"engine_gflops", f_engine / t_engine * 1e-9},
                     {"engine_fraction_of_gemm", f_engine / t_engine * 1e-9 / gemm},
                     {"gemm_gflops", gemm},
                     {"pairuav_projected_hours", images == 54 ? nlohmann::json(hours) : nlohmann::json(nullptr)}};
    if (!no_naive) {
      j["naive_seconds"] = t_naive;
      j["speedup"] = t_naive / t_engine;
    }
    write_file_atomic(json_out, j.dump(1) + "\n");
  }
  std::error_code ec;
  fs::remove_all(tmp, ec);
  return 0;
}
