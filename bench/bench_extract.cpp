// Extraction engine vs the naive plan on one synthetic scene: the engine (features/extract.h: encoder once per
// image, decoder once per unordered pair, no conf decoder or pixel heads) against a full π³ forward per ordered
// pair, in the same run, over all N² ordered pairs of N images (self-pairs included). Reports pairs/s, the
// speed-up, achieved GFLOP/s of each plan (analytic counts, pi3/flops.h) and their ratio to a GEMM of the
// decoder's shape measured in the same run. The naive plan gets its images decoded once, so only compute differs.
//
//   build/bench/bench_extract [--config tiny|full|FILE] [--images 54] [--image-size 448] [--dtype f32|bf16]
//                             [--device cpu|cuda] [--batch 4|0=auto] [--no-naive] [--json out.json]
//
// --pipeline: the overlap of decoding and writing with the backbone instead, on --scenes scenes whose images are
// re-encoded as large JPEGs (--source-size, e.g. 4000x3000, a 12 MP drone photo, with sensor-like noise so that they
// do not compress unrealistically well). Three runs per repeat, in the same process: the backbone alone on images
// decoded beforehand (the encoder and decoder runs the engine makes, nothing else), the engine as it runs, and the
// engine with --no-overlap (decoding and writing in line), in an order that rotates per round. Reports the engine's
// time after its setup (index, checkpoint load and hash) against the backbone alone and against its own account of
// its backbone time, the decoding time the overlap hides, and whether the stores of the two
// engine runs are byte-identical.
//
//   build/bench/bench_extract --pipeline --config full --scenes 3 --images 2 --source-size 4000x3000
//
// tiny = the fixture's small π³ (tests/data/pi3_tiny/config.json dims); full = the published size (use fewer
// images there: 2916 full-size pairs take hours on 2 cores).
#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <spdlog/spdlog.h>
#include <torch/version.h>
#include <unistd.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>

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
#include "airalign/pipeline/extract.h"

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

// Every image of the synthetic tree re-encoded at width x height in its own format (JPEG, or PPM without OpenCV):
// bilinear upscaling plus Gaussian noise (sigma 5 of 255, seeded), as a camera's photo carries, at the same quality
// the synthesiser writes.
void enlarge_images(const fs::path& root, int64_t width, int64_t height, int quality) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(7);
  int64_t bytes = 0, n = 0;
  std::string ext;
  for (const auto& e : fs::recursive_directory_iterator(root / "train_tour")) {
    if (e.path().extension() != ".jpeg" && e.path().extension() != ".ppm") continue;
    ext = e.path().extension().string();
    auto img = io::load_image(e.path().string(), {0, 0}).unsqueeze(0);
    auto big = at::upsample_bilinear2d(img, {height, width}, false)[0];
    big = (big + at::randn(big.sizes(), gen) * (5.0 / 255.0)).clamp(0, 1);
    io::save_image(e.path().string(), big, quality);
    bytes += static_cast<int64_t>(fs::file_size(e.path()));
    ++n;
  }
  std::cout << fmt::format("source images: {} {} files of {}x{} (JPEG quality {}), {:.1f} MB each on average\n", n, ext,
                           width, height, quality, n ? bytes / 1e6 / n : 0.0);
}

// The files of a folder tree, relative path -> bytes.
std::map<std::string, std::string> snapshot(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::ifstream f(e.path(), std::ios::binary);
    std::ostringstream ss;
    ss << f.rdbuf();
    out[fs::relative(e.path(), dir).string()] = ss.str();
  }
  return out;
}

// Tokens of one decoder sequence of a pair (2 views of patches + registers): the GEMM shape of the reference.
int64_t L_of(const pi3::Pi3Config& c, int64_t size) {
  const int64_t p = c.patch_size;
  return 2 * ((size / p) * (size / p) + c.decoder.num_register_tokens);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

}  // namespace

// The command line.
struct BenchArgs {
  std::string config = "tiny", dtype_s = "f32", device_s = "cpu", json_out, source_size, image_format;
  int images = 54, scenes = 1, repeats = 1, loader_threads = 0, quality = 92;
  int64_t size = 448, batch = 4, src_w = 0, src_h = 0;
  bool no_naive = false, pipeline = false;
};

// What every mode runs on: the π³ config, device and dtype, the synthetic scenes and a random checkpoint.
struct Prepared {
  pi3::Pi3Config cfg;
  c10::ScalarType dtype = at::kFloat;
  c10::Device device = c10::kCPU;
  fs::path tmp;
  data::SynthOptions so;
  std::string weights;
};

struct BackboneAlone {
  double decode_seconds = 0, seconds = 0;
  int64_t decoder_runs = 0, encoder_images = 0;
};

// The backbone alone on every scene: its images decoded beforehand, then the same encoder and decoder runs as the
// engine's, timed apart. `batch` 0 is replaced by auto_batch's choice (once: every run then uses it).
BackboneAlone backbone_alone(const BenchArgs& a, const Prepared& pr, const data::PairIndex& index, int64_t& batch) {
  const int64_t size = a.size;
  const auto prec = pi3::Precision::make(pr.dtype, pr.device);
  const auto& weights = pr.weights;
  BackboneAlone r;
  features::FeatureExtractor fx(pi3::load_pi3(weights, "", prec).model, {size, size}, io::ResizeMethod::Area);
  if (batch == 0) batch = features::auto_batch(fx);  // once: every run then uses the same batch
  std::map<std::string, std::vector<std::string>> by_scene;
  for (const auto& p : index.pairs) {
    auto& v = by_scene[p.scene];
    for (const auto* img : {&p.image_a, &p.image_b})
      if (std::find(v.begin(), v.end(), *img) == v.end()) v.push_back(*img);
  }
  auto t0 = std::chrono::steady_clock::now();
  std::vector<at::Tensor> decoded;
  for (const auto& [scene, imgs] : by_scene) {
    std::vector<at::Tensor> v;
    for (const auto& img : imgs) v.push_back(fx.load(index.path(img)));
    decoded.push_back(at::stack(v));
  }
  r.decode_seconds = since(t0);
  t0 = std::chrono::steady_clock::now();
  for (const auto& imgs : decoded) {
    auto tokens = fx.encode(imgs, batch);
    std::vector<std::pair<int64_t, int64_t>> runs;
    for (int64_t a = 0; a < imgs.size(0); ++a)
      for (int64_t b = a; b < imgs.size(0); ++b) runs.emplace_back(a, b);
    auto f = fx.decode_pairs(tokens, runs, batch);
    r.decoder_runs += static_cast<int64_t>(runs.size());
    r.encoder_images += imgs.size(0);
  }
  device_synchronize(pr.device);
  r.seconds = since(t0);
  return r;
}

// --pipeline: the backbone alone, the engine and the engine with --no-overlap, in a rotating order per round.
int run_pipeline_mode(const BenchArgs& a, const Prepared& pr) {
  const int loader_threads = a.loader_threads;
  const std::string &config = a.config, &dtype_s = a.dtype_s, &device_s = a.device_s, &json_out = a.json_out;
  const std::string &source_size = a.source_size, &image_format = a.image_format;
  const int images = a.images, scenes = a.scenes, repeats = a.repeats;
  const int64_t size = a.size, batch = a.batch;
  const bool no_naive = a.no_naive;
  const auto& cfg = pr.cfg;
  const auto dtype = pr.dtype;
  const auto device = pr.device;
  const auto& tmp = pr.tmp;
  const auto& so = pr.so;
  const auto& weights = pr.weights;
  std::cout << fmt::format("CPU: {}; device {}; {} scenes of {} images at {}x{}, {} config, {}, batch {}\n",
                           cpu_info().model, device.str(), scenes, images, size, size, config, dtype_s, batch);
  auto index = data::load_pair_index(so.out_dir.string(), data::Split::Train);
  pipeline::ExtractOptions e;
  e.data_root = so.out_dir.string();
  e.weights = weights;
  e.image_size = size;
  e.dtype = parse_compute_dtype(dtype_s);
  e.device = Device::parse(device_s);
  e.batch = batch;
  e.shard = std::make_pair(0, 1);
  e.loader_threads = loader_threads;
  std::vector<double> t_alone, t_decode, t_over, t_over_compute, t_over_wait, t_serial, t_serial_decode, t_serial_write;
  bool identical = true;
  int64_t decoder_runs = 0, encoder_images = 0;
  for (int rep = 0; rep < repeats; ++rep) {
    // The three runs in a rotating order (this machine's speed drifts over minutes; no run always goes first).
    for (int slot = 0; slot < 3; ++slot) {
      const int which = (slot + rep) % 3;
      if (which == 0) {  // the backbone alone: images decoded beforehand, the same encoder and decoder runs
        const auto r = backbone_alone(a, pr, index, e.batch);
        t_decode.push_back(r.decode_seconds);
        t_alone.push_back(r.seconds);
        decoder_runs = r.decoder_runs;
        encoder_images = r.encoder_images;
      } else {
        const bool overlap = which == 1;
        e.overlap = overlap;
        e.out = (tmp / fmt::format("store-{}-{}", rep, overlap ? "overlap" : "serial")).string();
        auto s = pipeline::run_extract(e);
        if (s.decoder_runs != decoder_runs || s.encoder_images != encoder_images)
          std::cerr << "bench_extract: the engine ran " << s.decoder_runs << " decoder runs and " << s.encoder_images
                    << " encoder images, the backbone-alone run " << decoder_runs << " and " << encoder_images << "\n";
        const double loop = s.seconds - s.setup_seconds;  // the scenes, without loading and hashing the checkpoint
        if (overlap) {
          t_over.push_back(loop);
          t_over_compute.push_back(s.compute_seconds);
          t_over_wait.push_back(s.image_wait_seconds + s.store_wait_seconds);
        } else {
          t_serial.push_back(loop);
          t_serial_decode.push_back(s.decode_seconds);
          t_serial_write.push_back(s.write_seconds);
        }
      }
    }
    const auto a = snapshot(tmp / fmt::format("store-{}-overlap", rep)),
               b = snapshot(tmp / fmt::format("store-{}-serial", rep));
    identical = identical && a == b && !a.empty();
    for (const char* k : {"overlap", "serial"}) fs::remove_all(tmp / fmt::format("store-{}-{}", rep, k));
    std::cout << fmt::format(
        "round {}: backbone alone {:.2f}s (decoding beforehand {:.2f}s); engine {:.2f}s (its backbone {:.2f}s, "
        "idle {:.2f}s); --no-overlap {:.2f}s (decoding {:.2f}s, writing {:.2f}s in line); engine times after its "
        "setup\n",
        rep + 1, t_alone.back(), t_decode.back(), t_over.back(), t_over_compute.back(), t_over_wait.back(),
        t_serial.back(), t_serial_decode.back(), t_serial_write.back());
  }
  const double alone = median(t_alone), over = median(t_over), serial = median(t_serial);
  const double flops = encoder_images * pi3::encoder_flops_per_image(cfg, size, size) +
                       decoder_runs * pi3::feature_flops_per_pair(cfg, size, size).total();
  const double gemm = gemm_gflops(dtype, L_of(cfg, size), device);
  std::cout << fmt::format(
      "median of {}: backbone alone {:.2f}s ({:.1f} GFLOP/s, {:.1f}% of the GEMM's {:.1f}); engine {:.2f}s = "
      "{:+.1f}% over the backbone alone ({:+.1f}% over its own backbone time); --no-overlap {:.2f}s = {:+.1f}%; "
      "decoding the images costs {:.2f}s\n",
      repeats, alone, flops / alone * 1e-9, 100 * flops / alone * 1e-9 / gemm, gemm, over, 100 * (over / alone - 1),
      100 * (over / median(t_over_compute) - 1), serial, 100 * (serial / alone - 1), median(t_decode));
  std::cout << fmt::format("batch {}; stores of the engine and of --no-overlap: {}\n", e.batch,
                           identical ? "byte-identical" : "DIFFERENT");
  if (!json_out.empty()) {
    nlohmann::json j{{"mode", "pipeline"},
                     {"cpu", cpu_info().model},
                     {"device", device.str()},
                     {"config", config},
                     {"dtype", dtype_s},
                     {"scenes", scenes},
                     {"images", images},
                     {"image_size", size},
                     {"source_size", source_size},
                     {"image_format", image_format},
                     {"batch", batch},
                     {"batch_used", e.batch},
                     {"repeats", repeats},
                     {"backbone_alone_seconds", alone},
                     {"decode_seconds", median(t_decode)},
                     {"engine_seconds", over},
                     {"engine_backbone_seconds", median(t_over_compute)},
                     {"engine_idle_seconds", median(t_over_wait)},
                     {"no_overlap_seconds", serial},
                     {"engine_over_backbone", over / alone - 1},
                     {"no_overlap_over_backbone", serial / alone - 1},
                     {"backbone_fraction_of_gemm", flops / alone * 1e-9 / gemm},
                     {"gemm_gflops", gemm},
                     {"stores_identical", identical}};
    write_file_atomic(json_out, j.dump(1) + "\n");
  }
  std::error_code ec;
  fs::remove_all(tmp, ec);
  return identical ? 0 : 1;
}

// The engine against the naive plan (a full π³ forward per ordered pair) on one scene.
int run_engine_vs_naive(const BenchArgs& a, const Prepared& pr) {
  const std::string &config = a.config, &dtype_s = a.dtype_s, &device_s = a.device_s, &json_out = a.json_out;
  const std::string &source_size = a.source_size, &image_format = a.image_format;
  const int images = a.images, scenes = a.scenes, repeats = a.repeats;
  const int64_t size = a.size, batch = a.batch;
  const bool no_naive = a.no_naive;
  const auto& cfg = pr.cfg;
  const auto dtype = pr.dtype;
  const auto device = pr.device;
  const auto& tmp = pr.tmp;
  const auto& so = pr.so;
  const auto& weights = pr.weights;
  const int64_t n_pairs = static_cast<int64_t>(images) * images;
  const int64_t unordered = static_cast<int64_t>(images) * (images - 1) / 2 + images;
  const int64_t L = L_of(cfg, size);
  std::cout << fmt::format(
      "scene: {} images at {}x{}, {} ordered pairs ({} decoder runs for the engine), {} config, {}\n", images, size,
      size, n_pairs, unordered, config, dtype_s);
  const double gemm_before = gemm_gflops(dtype, L, device);

  // engine
  pipeline::ExtractOptions e;
  e.data_root = so.out_dir.string();
  e.weights = weights;
  e.out = (tmp / "store").string();
  e.image_size = size;
  e.dtype = parse_compute_dtype(dtype_s);
  e.device = Device::parse(device_s);
  e.batch = batch;
  e.shard = std::make_pair(0, 1);
  auto t0 = std::chrono::steady_clock::now();
  auto s = pipeline::run_extract(e);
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
                     {"image_format", image_format},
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

int main(int argc, char** argv) {
  BenchArgs args;
  std::string &config = args.config, &dtype_s = args.dtype_s, &device_s = args.device_s, &json_out = args.json_out;
  std::string &source_size = args.source_size, &image_format = args.image_format;
  int &images = args.images, &scenes = args.scenes, &repeats = args.repeats, &loader_threads = args.loader_threads,
      &quality = args.quality;
  int64_t &size = args.size, &batch = args.batch, &src_w = args.src_w, &src_h = args.src_h;
  bool &no_naive = args.no_naive, &pipeline = args.pipeline;
  CLI::App app{"extraction engine vs naive per-pair pi3"};
  app.add_option("--config", config, "tiny | full | a pi3 config JSON")->capture_default_str();
  app.add_option("--images", images, "images in the scene (all N^2 ordered pairs are extracted)")
      ->capture_default_str();
  app.add_option("--image-size", size, "pi3 input size")->capture_default_str();
  app.add_option("--dtype", dtype_s, "f32 | bf16")->capture_default_str();
  app.add_option("--device", device_s)->capture_default_str();
  app.add_option("--batch", batch, "unordered pairs per decoder run of the engine (0: auto, as extract --batch auto)")
      ->capture_default_str();
  app.add_flag("--no-naive", no_naive, "time the engine only (the naive plan is N^2 full forwards)");
  app.add_option("--json", json_out, "also write the results as JSON here");
  // Without OpenCV the scenes are lossless PPM files, which every build reads (the decoder path then measured is
  // airalign's own PNM reader, not JPEG decoding).
  image_format = io::image_support_built() ? "pairuav" : "ppm";
  app.add_flag("--pipeline", pipeline,
               "measure the overlap of image decoding and store writing with the backbone (see the file's header)");
  app.add_option("--scenes", scenes, "training scenes of --images images each")->capture_default_str();
  app.add_option("--source-size", source_size,
                 "re-encode the scenes' images at WIDTHxHEIGHT (e.g. 4000x3000), JPEG or PPM as --image-format");
  app.add_option("--jpeg-quality", quality, "quality of the re-encoded JPEGs")->capture_default_str();
  app.add_option("--image-format", image_format,
                 "images of the synthetic scenes: pairuav (JPEG, needs OpenCV) or ppm (default without OpenCV)")
      ->capture_default_str();
  app.add_option("--repeats", repeats, "--pipeline: rounds of the three runs (medians reported)")
      ->capture_default_str();
  app.add_option("--loader-threads", loader_threads, "as extract --loader-threads (0: 4 on CUDA, 1 on the CPU)")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (!source_size.empty() && (std::sscanf(source_size.c_str(), "%ldx%ld", &src_w, &src_h) != 2 || src_w < 16 ||
                               src_h < 16 || src_w > 20000 || src_h > 20000)) {
    std::cerr << "bench_extract: --source-size \"" << source_size << "\": expected WIDTHxHEIGHT, 16..20000 each\n";
    return 2;
  }
  if (scenes < 1 || repeats < 1) {
    std::cerr << "bench_extract: --scenes and --repeats must be at least 1\n";
    return 2;
  }
  Prepared pr;
  pr.device = parse_device(device_s);
  const auto device = pr.device;
  spdlog::set_level(spdlog::level::warn);
  int threads = configure_threads();
  const char* ct = std::getenv("OPENBLAS_CORETYPE");
  const char* l2 = std::getenv("OPENBLAS_L2_SIZE");
  std::cout << fmt::format("bench_extract: {} threads, libtorch {}, OPENBLAS_CORETYPE={} OPENBLAS_L2_SIZE={}\n",
                           threads, TORCH_VERSION, ct ? ct : "(unset)", l2 ? l2 : "(unset)");
  pr.cfg = config == "tiny"   ? pi3::Pi3Config::small()
           : config == "full" ? pi3::Pi3Config::full()
                              : pi3::Pi3Config::from_file(config);
  pr.dtype = parse_dtype(dtype_s);
  const auto& cfg = pr.cfg;
  pr.tmp = fs::temp_directory_path() / fmt::format("airalign-bench-extract-{}", ::getpid());
  const auto& tmp = pr.tmp;
  fs::create_directories(tmp);
  auto& so = pr.so;
  so.out_dir = tmp / "data";
  so.train_scenes = scenes;
  so.test_scenes = 0;
  so.frames = images;
  so.image_size = static_cast<int>(size);
  so.progress = false;
  so.image_format = image_format;
  std::cout << fmt::format("bench_extract: images as {} ({})\n", image_format,
                           image_format == "ppm" ? "binary PPM, airalign's own reader" : "JPEG, through OpenCV");
  data::generate_synth(so);
  if (src_w > 0) enlarge_images(so.out_dir, src_w, src_h, quality);
  pr.weights = (tmp / "w.safetensors").string();
  const auto& weights = pr.weights;
  {
    pi3::Pi3 m(cfg);
    pi3::init_random_weights(*m, 0);
    io::NamedTensors ts;
    for (const auto& kv : m->named_parameters(true)) ts.emplace_back(kv.key(), kv.value());
    for (const auto& kv : m->named_buffers(true)) ts.emplace_back(kv.key(), kv.value());
    io::write_safetensors(weights, ts, {{"airalign_config", cfg.to_json().dump()}});
  }
  return pipeline ? run_pipeline_mode(args, pr) : run_engine_vs_naive(args, pr);
}
