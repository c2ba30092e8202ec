// airalign pi3 | make-weights | reconstruct: the frozen backbone on its own (inspect: inspect_cmd.cpp).
#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include <filesystem>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/config_resolve.h"
#include "airalign/pi3/model.h"
#include "airalign/pi3/reconstruct.h"

namespace airalign::cli {
namespace {

namespace fs = std::filesystem;

struct ModelArgs {
  std::string weights, config, dtype = "auto", device = "cpu";
};

void add_model_options(CLI::App* c, ModelArgs& a, bool weights_required = true) {
  auto* w = add_weights_flag(c, a.weights);
  if (weights_required) w->required();
  add_pi3_config_flag(c, a.config);
  add_dtype_flag(c, a.dtype);
  add_device_flag(c, a.device);
}

pi3::LoadedPi3 load_model(const ModelArgs& a) {
  auto device = parse_device(a.device);
  auto dtype = choose_compute_dtype(a.dtype, device, "pi3");
  auto loaded = pi3::load_pi3(a.weights, a.config, pi3::Precision::make(dtype, device));
  spdlog::info(
      "pi3: {} ({} parameters, config from {}), {} on {}, loaded in {:.2f}s ({} tensors zero-copy, {} converted)",
      a.weights, loaded.stats.parameters, loaded.config.source, dtype_name(dtype), device.str(), loaded.stats.seconds,
      loaded.stats.zero_copy, loaded.stats.converted);
  return loaded;
}

at::Tensor load_images_arg(const std::vector<std::string>& paths, int64_t size, const std::string& resize) {
  if (paths.empty()) usage_fail("--images needs at least one image");
  auto method = io::parse_resize_method(resize);
  std::vector<at::Tensor> views;
  for (const auto& p : paths) views.push_back(io::load_image(p, {size, size}, method));
  return at::stack(views).unsqueeze(0);  // [1, N, 3, H, W]
}

at::Tensor load_input_tensor(const std::string& path) {
  auto f = io::SafetensorsFile::open(path);
  if (!f->contains("images")) fail("{}: no tensor named \"images\" (expected [B, N, 3, H, W] in [0, 1])", path);
  auto t = io::tensor(*f, "images");
  if (t.dim() != 5 || t.size(2) != 3) fail("{}: \"images\" must be [B, N, 3, H, W], got {}", path, c10::str(t.sizes()));
  if (!t.is_floating_point()) fail("{}: \"images\" must be floating point, got {}", path, dtype_name(t.scalar_type()));
  return t.clone();  // detach from the mapping
}

// ---- pi3 ----------------------------------------------------------------------------------------------------------

}  // namespace

void setup_pi3(CLI::App& app) {
  auto* c = app.add_subcommand("pi3", "Run pi3 on images or an image tensor and dump its intermediates");
  auto a = std::make_shared<ModelArgs>();
  auto input = std::make_shared<std::string>();
  auto images = std::make_shared<std::vector<std::string>>();
  auto dump = std::make_shared<std::string>();
  auto size = std::make_shared<int64_t>(448);
  auto resize = std::make_shared<std::string>("area");
  add_model_options(c, *a);
  auto* in = c->add_option("--input", *input, "safetensors with key `images` [B, N, 3, H, W] in [0, 1]");
  auto* im = c->add_option("--images", *images, "image files, one view each (one view-set)");
  in->excludes(im);
  c->add_option("--image-size", *size, "square size images are resized to (multiple of 14)")->capture_default_str();
  c->add_option("--resize", *resize, "area | bicubic-aa")->capture_default_str();
  c->add_option("--dump", *dump, "output safetensors of intermediates and outputs")->required();
  c->callback([=] {
    if (input->empty() && images->empty()) usage_fail("pi3: give --input IN.safetensors or --images A B ...");
    at::Tensor imgs = input->empty() ? load_images_arg(*images, *size, *resize) : load_input_tensor(*input);
    auto loaded = load_model(*a);
    const auto& prec = loaded.model->precision();
    at::NoGradGuard ng;
    pi3::Taps taps;
    auto t0 = std::chrono::steady_clock::now();
    loaded.model->forward(imgs.to(prec.device), &taps);
    double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    io::NamedTensors out;
    for (auto& [k, v] : taps) out.emplace_back(k, v.cpu());
    io::write_safetensors(
        *dump, out,
        {{"B", std::to_string(imgs.size(0))},
         {"N", std::to_string(imgs.size(1))},
         {"H", std::to_string(imgs.size(3))},
         {"W", std::to_string(imgs.size(4))},
         {"dtype", dtype_name(prec.compute)},
         {"device", prec.device.str()},
         {"weights", fs::path(a->weights).filename().string()},
         {"weights_size", std::to_string(fs::file_size(a->weights))},
         {"config_source", loaded.config.source},
         {"input", input->empty() ? fmt::format("{} image(s) resized to {} ({})", images->size(), *size, *resize)
                                  : "--input " + fs::path(*input).filename().string()},
         {"airalign_config", loaded.config.config.to_json().dump()}});
    spdlog::info("pi3: forward of {} view(s) took {:.3f}s; wrote {} tensors to {}", imgs.size(0) * imgs.size(1), sec,
                 out.size(), *dump);
  });
}

// ---- make-weights -------------------------------------------------------------------------------------------------

void setup_make_weights(CLI::App& app) {
  auto* c = app.add_subcommand(
      "make-weights", "Write seeded random pi3 weights in the real checkpoint layout (tests, benchmarks, demo)");
  auto config = std::make_shared<std::string>();
  auto preset = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto seed = std::make_shared<uint64_t>(0);
  auto dtype = std::make_shared<std::string>("f32");
  auto* co = c->add_option("--config", *config, "pi3 config JSON");
  c->add_option("--preset", *preset, "full (the published size) instead of --config")->excludes(co);
  c->add_option("--out", *out, "output .safetensors")->required();
  c->add_option("--seed", *seed, "random seed")->capture_default_str();
  c->add_option("--dtype", *dtype, "stored dtype: f32 | bf16 | f16 | f64")->capture_default_str();
  c->callback([=] {
    pi3::Pi3Config cfg;
    if (!config->empty())
      cfg = pi3::Pi3Config::from_file(*config);
    else if (*preset == "full" || preset->empty())
      cfg = pi3::Pi3Config::full();
    else
      usage_fail("unknown --preset '{}': use full, or pass --config", *preset);
    auto st = parse_dtype(*dtype);
    pi3::Pi3 model(cfg);
    pi3::init_random_weights(*model, *seed);
    io::NamedTensors ts;
    for (const auto& kv : model->named_parameters(true)) ts.emplace_back(kv.key(), kv.value().to(st));
    for (const auto& kv : model->named_buffers(true)) ts.emplace_back(kv.key(), kv.value());  // float32, as published
    io::write_safetensors(*out, ts,
                          {{"airalign_config", cfg.to_json().dump()},
                           {"airalign_random_seed", std::to_string(*seed)},
                           {"note", "random weights in the pi3 layout, not a trained model"}});
    spdlog::info("make-weights: wrote {} ({} tensors, {} parameters, seed {})", *out, ts.size(),
                 pi3::count_parameters(*model), *seed);
  });
}

// ---- reconstruct --------------------------------------------------------------------------------------------------

void setup_reconstruct(CLI::App& app) {
  auto* c = app.add_subcommand("reconstruct", "pi3's own job: coloured point cloud (PLY) and camera poses (JSON)");
  auto a = std::make_shared<ModelArgs>();
  auto images = std::make_shared<std::vector<std::string>>();
  auto out = std::make_shared<std::string>();
  auto size = std::make_shared<int64_t>(448);
  auto thr = std::make_shared<double>(0.1);
  auto resize = std::make_shared<std::string>("area");
  add_model_options(c, *a);
  c->add_option("--images", *images, "two or more views of one scene")->required();
  c->add_option("--out", *out, "output folder (points.ply, cameras.json)")->required();
  c->add_option("--image-size", *size, "square size images are resized to (multiple of 14)")->capture_default_str();
  c->add_option("--resize", *resize, "area | bicubic-aa")->capture_default_str();
  c->add_option("--conf-threshold", *thr, "keep points with sigmoid(conf) above this")->capture_default_str();
  c->callback([=] {
    auto imgs = load_images_arg(*images, *size, *resize);
    auto loaded = load_model(*a);
    const auto& prec = loaded.model->precision();
    at::NoGradGuard ng;
    auto t0 = std::chrono::steady_clock::now();
    auto o = loaded.model->forward(imgs.to(prec.device));
    double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const io::json made_with = {{"weights", fs::absolute(a->weights).lexically_normal().string()},
                                {"weights_size", fs::file_size(a->weights)},
                                {"config_source", loaded.config.source},
                                {"image_size", *size},
                                {"resize_method", *resize},
                                {"dtype", dtype_name(prec.compute)},
                                {"device", prec.device.str()}};
    auto r = pi3::write_reconstruction(*out, *images, imgs[0], o, *thr, made_with);
    spdlog::info("reconstruct: {} views in {:.2f}s; kept {} of {} points (sigmoid(conf) > {}); wrote {} and {}",
                 images->size(), sec, r.kept, r.total, *thr, r.ply, r.cameras);
  });
}

}  // namespace airalign::cli
