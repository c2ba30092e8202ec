// The on-board loop's figures (docs/follow.md): the Aligner's open time (checkpoint in the page cache or not; hash
// remembered or read in full), set_target, per-frame latency (median, p95) and frames/s of align(frame) on
// in-memory camera frames, the resident memory over the frames, the per-frame FLOP count (one encoder + the
// two-frame decoder + camera/point decoders) and its rate as a fraction of the same run's GEMM rate (sampled all
// through the timed loop, each frame set against the samples around it, for the encoder and decoder stages too),
// and what the stream form saves against the two-image align(source, target) per frame, measured. The thread
// count stays fixed (no adapting to other processes' load).
//
//   build/bench/bench_follow --weights W --model RUN [--frames 30] [--compare 0] [--frame-size 640x480]
//                            [--device cpu] [--dtype ""] [--json out.json]
//
// W and RUN are a checkpoint and a training run made on it (`airalign demo --quick` leaves both in its --out). The
// cold open evicts the checkpoint from the page cache first (posix_fadvise DONTNEED, no root needed).
#include <ATen/ATen.h>
#include <fcntl.h>
#include <fmt/format.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <torch/version.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <vector>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/hash_cache.h"
#include "airalign/common/runtime.h"
#include "airalign/common/stats.h"
#include "airalign/io/image.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/pi3/config.h"
#include "airalign/pi3/config_resolve.h"
#include "airalign/pi3/flops.h"
#include "airalign/pi3/layers.h"
#include "airalign/pipeline/aligner.h"
#include "airalign/pipeline/runtime_info.h"
#include "bench_timing.h"

using namespace airalign;
using nlohmann::json;

namespace {

// Drops the file's pages from the page cache (best effort: says whether the kernel accepted it).
bool evict_from_page_cache(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  ::fdatasync(fd);
  const bool ok = ::posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED) == 0;
  ::close(fd);
  return ok;
}

// The fraction of the file's pages now in the page cache (mincore over a mapping of its own, which faults nothing
// in); -1 when it cannot be told.
double resident_fraction(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return -1;
  struct stat st {};
  if (::fstat(fd, &st) != 0 || st.st_size <= 0) {
    ::close(fd);
    return -1;
  }
  const auto size = static_cast<size_t>(st.st_size);
  void* p = ::mmap(nullptr, size, PROT_READ, MAP_SHARED, fd, 0);
  ::close(fd);
  if (p == MAP_FAILED) return -1;
  const size_t page = static_cast<size_t>(::sysconf(_SC_PAGESIZE));
  std::vector<unsigned char> in((size + page - 1) / page);
  const bool ok = ::mincore(p, size, in.data()) == 0;
  ::munmap(p, size);
  if (!ok) return -1;
  size_t resident = 0;
  for (unsigned char c : in) resident += c & 1;
  return static_cast<double>(resident) / static_cast<double>(in.size());
}

// Opening the Aligner: cold (the checkpoint evicted from the page cache first) and warm, each with the hash
// remembered and read in full. The cold opens come first and each Aligner is gone before the next opens: a live
// one maps the file, and mapped pages stay in the page cache whatever posix_fadvise asks (the fraction of pages
// still cached when each cold open starts is reported). Returns the times and the last, warm Aligner.
std::pair<json, pipeline::Aligner> time_open(const pipeline::AlignerOptions& o) {
  auto timed_open = [&](bool verify) {
    auto oo = o;
    oo.verify_weights = verify;
    const double t0 = bench::now_seconds();
    auto a = pipeline::Aligner::load(oo);
    return std::make_pair(bench::now_seconds() - t0, a);
  };
  json open;
  (void)checkpoint_sha256(o.weights);  // the hash remembered (when the file has settled)
  for (const bool verify : {false, true}) {
    const std::string key = verify ? "cold_verify" : "cold";
    if (!evict_from_page_cache(o.weights)) std::cout << "  (could not evict the checkpoint's pages)\n";
    open[key + "_cached_fraction_before"] = resident_fraction(o.weights);
    open[key + "_s"] = timed_open(verify).first;
  }
  open["warm_verify_s"] = timed_open(true).first;
  auto [warm_s, aligner] = timed_open(false);
  open["warm_s"] = warm_s;
  open["warm_hash_from"] = aligner.provenance().value("backbone_sha256_from", "");
  return {open, aligner};
}

// Camera frames: 8-bit BGR noise (content does not change the cost), two alternating buffers.
struct Frames {
  int width = 0, height = 0;
  std::vector<at::Tensor> bufs;
  io::PixelView view(int i) const {
    const auto& b = bufs[static_cast<size_t>(i % 2)];
    return io::PixelView{b.data_ptr<uint8_t>(), width, height, 0, io::ChannelOrder::BGR};
  }
};

// The stream form over `frames` frames after 3 warm-up frames, the reference GEMM sampled through the loop (before
// the first timed frame, after the last and between frames when due) and each frame's rate set against the samples
// around it.
struct StreamTimes {
  double set_target_ms = 0, wall = 0, median = 0, p95 = 0;
  long long rss_warm = 0, rss_end = 0;
  json stages = json::object();  // mean ms per stage
  // Medians over the frames of each frame's FLOP rate (whole frame, encoder stage, decoder stage) as a fraction of
  // the GEMM rate sampled around it.
  double fraction = 0, encoder_fraction = 0, decoders_fraction = 0;
  std::vector<double> gemm_rates;  // FLOP/s, each sample
};

struct FrameFlops {
  double encoder = 0, decoders = 0;
  double total() const { return encoder + decoders; }
};

StreamTimes time_stream(pipeline::Aligner& aligner, const Frames& fr, int frames, const FrameFlops& flops,
                        bench::GemmSampler& gemm) {
  StreamTimes t;
  const auto st = aligner.set_target(fr.view(1));
  t.set_target_ms = st.at("decode_resize_ms").get<double>() + st.at("encoder_ms").get<double>();
  for (int i = 0; i < 3; ++i) (void)aligner.align(fr.view(i));
  gemm.maybe_sample(true);  // before the warm reading: the samples' buffers are reused from the allocator's cache
  t.rss_warm = rss_bytes();
  std::vector<double> ms, frac, enc_frac, dec_frac;
  std::vector<std::pair<double, pipeline::AlignResult>> done;  // (steady seconds at the end, result)
  double sampling = 0;
  const double t0 = bench::now_seconds();
  for (int i = 0; i < frames; ++i) {
    auto r = aligner.align(fr.view(i));
    done.emplace_back(bench::now_seconds(), r);
    ms.push_back(r.total_ms);
    for (auto it = r.timings.begin(); it != r.timings.end(); ++it)
      t.stages[it.key()] = t.stages.value(it.key(), 0.0) + it.value().get<double>() / frames;
    if (i + 1 < frames) sampling += gemm.maybe_sample();
  }
  t.wall = bench::now_seconds() - t0 - sampling;
  t.rss_end = rss_bytes();
  gemm.maybe_sample(true);
  for (const auto& [end, r] : done) {
    const double g = gemm.around(end);
    frac.push_back(flops.total() / (r.total_ms / 1000.0) / g);
    enc_frac.push_back(flops.encoder / (r.timings.at("encoder_ms").get<double>() / 1000.0) / g);
    dec_frac.push_back(flops.decoders / (r.timings.at("decoder_features_ms").get<double>() / 1000.0) / g);
  }
  t.median = percentile(ms, 0.5);
  t.p95 = percentile(ms, 0.95);
  t.fraction = percentile(frac, 0.5);
  t.encoder_fraction = percentile(enc_frac, 0.5);
  t.decoders_fraction = percentile(dec_frac, 0.5);
  t.gemm_rates = gemm.rates();
  return t;
}

// The two-image form against the stream form on the same input (a frame tensor, nothing to decode), the two
// interleaved call by call so that the machine's drift falls on both alike: medians in ms {two-image, stream}.
std::pair<double, double> two_image_vs_stream(const pipeline::Aligner& aligner, const Frames& fr, int rounds) {
  const auto frame_t = io::image_from_pixels(fr.view(0), aligner.image_size(), aligner.resize_method());
  std::vector<double> pair_ms, stream_ms;
  for (int i = 0; i < rounds; ++i) {
    double p0 = bench::now_seconds();
    (void)aligner.align(frame_t);
    stream_ms.push_back(1000.0 * (bench::now_seconds() - p0));
    auto copy = aligner;
    p0 = bench::now_seconds();
    copy.set_target(frame_t);
    (void)copy.align(frame_t);
    pair_ms.push_back(1000.0 * (bench::now_seconds() - p0));
  }
  return {percentile(pair_ms, 0.5), percentile(stream_ms, 0.5)};
}

std::vector<double> gflops_of(const std::vector<double>& rates) {
  std::vector<double> g;
  for (double r : rates) g.push_back(r * 1e-9);
  return g;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"bench_follow: the on-board loop (Aligner stream form) timed"};
  pipeline::AlignerOptions o;
  int frames = 30, compare = 0;
  std::string frame_size = "640x480", json_out, device = "cpu", dtype;
  app.add_option("--weights", o.weights, "pi3 checkpoint")->required();
  app.add_option("--config", o.config, "pi3 config JSON (default: the checkpoint's)");
  app.add_option("--model", o.model, "training run folder made on these weights")->required();
  app.add_option("--device", device, "cpu | cuda[:N]")->capture_default_str();
  app.add_option("--dtype", dtype, "pi3 compute dtype (default: the training store's)");
  app.add_option("--frames", frames, "timed frames (after 3 warm-up frames)")->capture_default_str();
  app.add_option("--compare", compare,
                 "interleaved two-image / stream-form rounds (0: max(10, frames / 5); fewer for the full-size model)")
      ->capture_default_str();
  app.add_option("--frame-size", frame_size, "camera frame WxH (8-bit BGR, resized to the store's size)")
      ->capture_default_str();
  app.add_option("--json", json_out, "also write the results as JSON here");
  CLI11_PARSE(app, argc, argv);
  try {
    // A fixed thread count: the Aligner's loop would otherwise fit it to the load of other processes, and a frame on
    // one thread would be set against a GEMM on two (a benchmark runs alone; docs/cpu.md §2).
    const int threads = configure_threads();
    fix_threads();
    if (frames < 2) usage_fail("--frames {} must be >= 2", frames);
    if (compare < 0) usage_fail("--compare {} must be >= 0", compare);
    if (compare == 0) compare = std::max(10, frames / 5);
    int fw = 0, fh = 0;
    if (std::sscanf(frame_size.c_str(), "%dx%d", &fw, &fh) != 2 || fw <= 0 || fh <= 0)
      usage_fail("--frame-size '{}' must be WxH", frame_size);
    o.device = Device::parse(device);
    if (!dtype.empty()) o.dtype = parse_compute_dtype(dtype);
    const auto dev = parse_device(o.device);
    const auto info = pipeline::runtime_info();
    const std::string dev_name =
        dev.is_cuda() && !info["cuda_devices"].empty()
            ? info["cuda_devices"][dev.has_index() ? dev.index() : 0]["name"].get<std::string>()
            : info["cpu"]["model"].get<std::string>();
    std::cout << fmt::format("bench_follow: {} ({}), libtorch {}, {} threads, {}\n", dev.str(), dev_name, TORCH_VERSION,
                             threads, bench::openblas_env_text());
    const long long rss_start = rss_bytes();
    auto [open, aligner] = time_open(o);
    const double warm_s = open["warm_s"].get<double>();
    const long long rss_open = rss_bytes();
    std::cout << fmt::format(
        "open: warm {:.2f} s (hash from {}), warm with full hash {:.2f} s, cold {:.2f} s, cold "
        "with full hash {:.2f} s ({:.0f}% / {:.0f}% of the checkpoint still cached when they began); resident "
        "{:.0f} MiB after opening\n",
        warm_s, open["warm_hash_from"].get<std::string>(), open["warm_verify_s"].get<double>(),
        open["cold_s"].get<double>(), open["cold_verify_s"].get<double>(),
        100.0 * open["cold_cached_fraction_before"].get<double>(),
        100.0 * open["cold_verify_cached_fraction_before"].get<double>(), rss_open / 1048576.0);

    Frames fr{fw, fh, {at::randint(0, 256, {fh, fw, 3}, at::kByte), at::randint(0, 256, {fh, fw, 3}, at::kByte)}};
    // FLOPs per frame, and the GEMM rate of the same run sampled through the timed loop.
    const auto size = aligner.image_size();
    auto f = io::SafetensorsFile::open(o.weights);
    const auto cfg = pi3::resolve_config(o.config, *f).config;
    const FrameFlops ff{pi3::encoder_flops_per_image(cfg, size.height, size.width),
                        pi3::feature_flops_per_pair(cfg, size.height, size.width).total()};
    const double flops = ff.total();
    const auto dt = parse_dtype(aligner.provenance().at("dtype").get<std::string>());
    std::cout << fmt::format("compute dtype {}, attention: {}\n", dtype_name(dt), pi3::attention_backend(dev, dt));
    const int64_t tokens = (size.height / cfg.patch_size) * (size.width / cfg.patch_size);
    bench::GemmSampler sampler(dt, dev, std::max<int64_t>(2 * tokens, 256));
    const StreamTimes t = time_stream(aligner, fr, frames, ff, sampler);
    const double set_target_ms = t.set_target_ms, wall = t.wall, median = t.median, p95 = t.p95;
    const long long rss_warm = t.rss_warm, rss_end = t.rss_end;
    const json& stages = t.stages;
    const auto [pair_median, stream_median] = two_image_vs_stream(aligner, fr, compare);
    const double gemm = percentile(t.gemm_rates, 0.5);
    const double gemm_min = *std::min_element(t.gemm_rates.begin(), t.gemm_rates.end());
    const double gemm_max = *std::max_element(t.gemm_rates.begin(), t.gemm_rates.end());
    const double rate = flops / (median / 1000.0);
    std::cout << fmt::format(
        "set_target {:.1f} ms; per frame ({}x{} BGR -> {}x{}, {}): median {:.1f} ms, p95 {:.1f} ms, {:.2f} frames/s "
        "({:.2f} with the loop's wall time)\n",
        set_target_ms, fw, fh, size.width, size.height, dtype_name(dt), median, p95, 1000.0 / median, frames / wall);
    std::cout << fmt::format("  stages (mean ms):");
    for (auto it = stages.begin(); it != stages.end(); ++it)
      std::cout << fmt::format(" {} {:.1f}", it.key(), it.value().get<double>());
    std::cout << "\n";
    std::cout << fmt::format(
        "FLOPs per frame {:.3g} (encoder {:.3g}, decoders {:.3g}) -> {:.1f} GFLOP/s at the median frame; each frame "
        "against the reference GEMM ({}) sampled around it: median {:.0f}% (encoder {:.0f}%, decoders {:.0f}%); GEMM "
        "{:.1f} GFLOP/s (median of {} samples through the loop, {:.1f} to {:.1f})\n",
        flops, ff.encoder, ff.decoders, rate * 1e-9, dtype_name(dt), 100.0 * t.fraction, 100.0 * t.encoder_fraction,
        100.0 * t.decoders_fraction, gemm * 1e-9, t.gemm_rates.size(), gemm_min * 1e-9, gemm_max * 1e-9);
    std::cout << fmt::format(
        "two-image align per frame: median {:.1f} ms against {:.1f} ms for the stream form (interleaved, tensor "
        "input): "
        "the stream form saves {:.1f} ms ({:.0f}%)\n",
        pair_median, stream_median, pair_median - stream_median, 100.0 * (pair_median - stream_median) / pair_median);
    std::cout << fmt::format(
        "resident memory: {:.0f} MiB at start, {:.0f} after opening, {:.0f} after warm-up, "
        "{:.0f} after {} frames ({:+.1f} MiB); peak {:.0f} MiB\n",
        rss_start / 1048576.0, rss_open / 1048576.0, rss_warm / 1048576.0, rss_end / 1048576.0, frames,
        (rss_end - rss_warm) / 1048576.0, peak_rss_bytes() / 1048576.0);
    json j{{"device", dev.str()},
           {"device_name", dev_name},
           {"libtorch", TORCH_VERSION},
           {"threads", threads},
           {"dtype", dtype_name(dt)},
           {"frame_size", {fw, fh}},
           {"image_size", {size.height, size.width}},
           {"open", open},
           {"set_target_ms", set_target_ms},
           {"frames", frames},
           {"frame_ms", {{"median", median}, {"p95", p95}}},
           {"stages_mean_ms", stages},
           {"frames_per_second", 1000.0 / median},
           {"flops_per_frame", flops},
           {"gflops", rate * 1e-9},
           {"gemm_gflops", gemm * 1e-9},
           {"gemm_gflops_samples", gflops_of(t.gemm_rates)},
           {"fraction_of_gemm", t.fraction},
           {"stage_fraction_of_gemm", {{"encoder", t.encoder_fraction}, {"decoders", t.decoders_fraction}}},
           {"threads_fixed", true},
           {"openblas_env", bench::openblas_env()},
           {"attention", pi3::attention_backend(dev, dt)},
           {"two_image_ms_median", pair_median},
           {"compare_rounds", compare},
           {"stream_tensor_ms_median", stream_median},
           {"rss_bytes", {{"start", rss_start}, {"opened", rss_open}, {"warm", rss_warm}, {"end", rss_end}}},
           {"peak_rss_bytes", peak_rss_bytes()}};
    if (!json_out.empty()) write_file_atomic(json_out, j.dump(1) + "\n");
  } catch (const std::exception& e) {
    std::cerr << "bench_follow: error: " << describe_exception(e) << "\n";
    return 1;
  }
  return 0;
}
