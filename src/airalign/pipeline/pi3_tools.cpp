#include "airalign/pipeline/pi3_tools.h"
#include "airalign/pipeline/pi3_runner.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/runtime.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/layout.h"
#include "airalign/pi3/model.h"
#include "airalign/pi3/reconstruct.h"

namespace airalign::pipeline {
namespace {

namespace fs = std::filesystem;

pi3::LoadedPi3 load_model(const Pi3RunOptions& a) {
  auto device = parse_device(a.device);
  auto dtype = choose_compute_dtype(a.dtype, device, "pi3");
  auto loaded = pi3::load_pi3(a.weights, a.config, pi3::Precision::make(dtype, device));
  spdlog::info(
      "pi3: {} ({} parameters, config from {}), {} on {}, loaded in {:.2f}s ({} tensors zero-copy, {} converted)",
      a.weights, loaded.stats.parameters, loaded.config.source, dtype_name(dtype), device.str(), loaded.stats.seconds,
      loaded.stats.zero_copy, loaded.stats.converted);
  return loaded;
}

at::Tensor load_images_arg(const std::vector<std::string>& paths, int64_t size, Resize resize) {
  if (paths.empty()) usage_fail("--images needs at least one image");
  // The bound extract has (0 keeps each image's own size; π³ then checks its patch multiple): a typo must not size
  // a 235 GB resize.
  if (size < 0 || size > io::kMaxImageSide)
    usage_fail("--image-size {}: must be 1..{}, or 0 for the images' own size", size, io::kMaxImageSide);
  std::vector<at::Tensor> views;
  for (const auto& p : paths) views.push_back(io::load_image(p, {size, size}, resize));
  return at::stack(views).unsqueeze(0);  // [1, N, 3, H, W]
}

at::Tensor load_input_tensor(const std::string& path) {
  auto f = io::SafetensorsFile::open(path);
  if (!f->contains("images")) fail("{}: no tensor named \"images\" (expected [B, N, 3, H, W] in [0, 1])", path);
  auto t = io::tensor(*f, "images");
  if (t.dim() != 5 || t.size(2) != 3) fail("{}: \"images\" must be [B, N, 3, H, W], got {}", path, c10::str(t.sizes()));
  if (!t.is_floating_point()) fail("{}: \"images\" must be floating point, got {}", path, dtype_name(t.scalar_type()));
  if (t.numel() && !at::isfinite(t).all().item<bool>()) fail("{}: \"images\" holds NaN or infinite values", path);
  return t.clone();  // detach from the mapping
}

double forward_seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

void Pi3DumpOptions::validate() const {
  if (input.empty() && images.empty()) usage_fail("pi3: give --input IN.safetensors or --images A B ...");
  if (!input.empty() && !images.empty()) usage_fail("pi3: give --input or --images, not both");
}

Pi3DumpSummary run_pi3_dump(const Pi3DumpOptions& o) {
  o.validate();
  at::Tensor imgs = o.input.empty() ? load_images_arg(o.images, o.image_size, o.resize) : load_input_tensor(o.input);
  auto loaded = load_model(o.model);
  const auto& prec = loaded.model->precision();
  at::NoGradGuard ng;
  pi3::Taps taps;
  const auto t0 = std::chrono::steady_clock::now();
  loaded.model->forward(imgs.to(prec.device), &taps);
  Pi3DumpSummary s;
  s.seconds = forward_seconds_since(t0);
  io::NamedTensors out;
  for (auto& [k, v] : taps) out.emplace_back(k, v.cpu());
  io::write_safetensors(o.dump, out,
                        {{"B", std::to_string(imgs.size(0))},
                         {"N", std::to_string(imgs.size(1))},
                         {"H", std::to_string(imgs.size(3))},
                         {"W", std::to_string(imgs.size(4))},
                         {"dtype", dtype_name(prec.compute)},
                         {"device", prec.device.str()},
                         {"weights", fs::path(o.model.weights).filename().string()},
                         {"weights_size", std::to_string(fs::file_size(o.model.weights))},
                         {"config_source", loaded.config.source},
                         {"input", o.input.empty() ? fmt::format("{} image(s) resized to {} ({})", o.images.size(),
                                                                 o.image_size, to_string(o.resize))
                                                   : "--input " + fs::path(o.input).filename().string()},
                         {"airalign_config", loaded.config.config.to_json().dump()}});
  s.views = imgs.size(0) * imgs.size(1);
  s.tensors = static_cast<int64_t>(out.size());
  return s;
}

MakeWeightsSummary make_random_weights(const pi3::Pi3Config& cfg, uint64_t seed, const std::string& out,
                                       const std::string& dtype) {
  const auto st = parse_dtype(dtype);
  pi3::Pi3 model(cfg);
  pi3::init_random_weights(*model, seed);
  io::NamedTensors ts;
  for (const auto& kv : model->named_parameters(true)) ts.emplace_back(kv.key(), kv.value().to(st));
  for (const auto& kv : model->named_buffers(true)) ts.emplace_back(kv.key(), kv.value());  // float32, as published
  io::write_safetensors(out, ts,
                        {{"airalign_config", cfg.to_json().dump()},
                         {"airalign_random_seed", std::to_string(seed)},
                         {"note", "random weights in the pi3 layout, not a trained model"}});
  return {static_cast<int64_t>(ts.size()), pi3::count_parameters(*model)};
}

MakeWeightsSummary run_make_weights(const MakeWeightsOptions& o) {
  pi3::Pi3Config cfg;
  if (!o.config.empty()) {
    if (!o.preset.empty()) usage_fail("make-weights: give --config or --preset, not both");
    cfg = pi3::Pi3Config::from_file(o.config);
  } else if (o.preset == "full" || o.preset.empty()) {
    cfg = pi3::Pi3Config::full();
    if (o.preset.empty()) {  // the default is large: said, since a forgotten --config costs minutes and gigabytes
      const double params = static_cast<double>(pi3::checkpoint_layout(cfg).parameters);
      spdlog::warn(
          "make-weights: no --config or --preset: writing the published pi3 size ({:.0f}M parameters, {:.1f} GB as "
          "{}); --config FILE for another size",
          params / 1e6, params * static_cast<double>(c10::elementSize(parse_dtype(o.dtype))) / 1e9, o.dtype);
    }
  } else if (o.preset == "small") {
    cfg = pi3::Pi3Config::small();  // what `airalign demo` makes without --weights
  } else {
    usage_fail("unknown --preset '{}': use full or small, or pass --config", o.preset);
  }
  return make_random_weights(cfg, o.seed, o.out, o.dtype);
}

void ReconstructOptions::validate() const {
  if (images.empty()) usage_fail("reconstruct: give --images A [B ...]");
  // sigmoid(conf) lies in (0, 1): a threshold of 1 or more keeps nothing, NaN compares false with everything
  if (!(conf_threshold >= 0 && conf_threshold < 1))
    usage_fail("reconstruct: --conf-threshold {}: must be in [0, 1) (it is compared with sigmoid(conf))",
               conf_threshold);
}

ReconstructSummary run_reconstruct(const ReconstructOptions& o) {
  o.validate();
  auto imgs = load_images_arg(o.images, o.image_size, o.resize);
  auto loaded = load_model(o.model);
  const auto& prec = loaded.model->precision();
  at::NoGradGuard ng;
  const auto t0 = std::chrono::steady_clock::now();
  auto out = loaded.model->forward(imgs.to(prec.device));
  ReconstructSummary s;
  s.seconds = forward_seconds_since(t0);
  const io::json made_with = {{"weights", fs::absolute(o.model.weights).lexically_normal().string()},
                              {"weights_size", fs::file_size(o.model.weights)},
                              {"config_source", loaded.config.source},
                              {"image_size", o.image_size},
                              {"resize_method", to_string(o.resize)},
                              {"dtype", dtype_name(prec.compute)},
                              {"device", prec.device.str()}};
  auto r = pi3::write_reconstruction(o.out, o.images, imgs[0], out, o.conf_threshold, made_with);
  s.ply = r.ply;
  s.cameras = r.cameras;
  s.kept = r.kept;
  s.total = r.total;
  s.views = static_cast<int64_t>(o.images.size());
  return s;
}

}  // namespace airalign::pipeline

// ---- Pi3Runner (pi3_runner.h) ----------------------------------------------------------------------------------

namespace airalign::pipeline {

Pi3Runner::Pi3Runner(const Pi3RunOptions& options)
    : loaded_(std::make_shared<const pi3::LoadedPi3>(load_model(options))) {}

at::Tensor Pi3Runner::prepare(const at::Tensor& images) const {
  at::Tensor x = images.dim() == 4 ? images.unsqueeze(0) : images;
  if (x.dim() != 5 || x.size(2) != 3)
    usage_fail("images: expected [B, N, 3, H, W] or [N, 3, H, W], got {}", c10::str(images.sizes()));
  if (!at::isFloatingType(x.scalar_type()))
    usage_fail("images: expected floating-point values in [0, 1], got {}", c10::toString(x.scalar_type()));
  if (x.numel() && !at::isfinite(x).all().item<bool>()) fail("images: NaN or infinite values");
  // The Aligner's bound (io/image.h): values of another scale would run through π³ without a word.
  if (const auto span = io::float_image_out_of_scale(x))
    fail(
        "images: pi3 takes RGB values in [0, 1]; these span [{:g}, {:g}] (8-bit values as floats? divide by 255; "
        "already normalised? pi3 normalises them itself)",
        span->first, span->second);
  const auto& p = loaded_->model->precision();
  return x.to(p.device, p.act);  // no copy when it already is (dtype, device)
}

Pi3Maps Pi3Runner::forward(const at::Tensor& prepared) const {
  at::NoGradGuard ng;
  auto out = loaded_->model->forward(prepared);
  return {out.points, out.local_points, out.conf, out.camera_poses};
}

Pi3PooledFeatures Pi3Runner::features(const at::Tensor& x) const {
  at::NoGradGuard ng;
  const int64_t B = x.size(0), N = x.size(1), H = x.size(3), W = x.size(4), p = loaded_->config.config.patch_size;
  auto tokens = loaded_->model->encode(x.reshape({B * N, 3, H, W}));
  auto f = loaded_->model->features(tokens, B, N, H / p, W / p);
  return {f.cam, f.pts};
}

nlohmann::json Pi3Runner::config_json() const {
  return loaded_->config.config.to_json();
}
const std::string& Pi3Runner::config_source() const {
  return loaded_->config.source;
}
std::string Pi3Runner::device() const {
  return loaded_->model->precision().device.str();
}
std::string Pi3Runner::dtype() const {
  return dtype_name(loaded_->model->precision().compute);
}
int64_t Pi3Runner::parameters() const {
  return loaded_->stats.parameters;
}

}  // namespace airalign::pipeline
