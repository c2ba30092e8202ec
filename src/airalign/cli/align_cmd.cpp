// airalign align: the on-board use. One pair of images in, the ensemble's heading and range out, with their spread
// across the fold models and the time taken per stage. Same code path as extract + predict: the feature extractor
// of features/extract.h (decode + resize, encoder, decoder with the camera/point feature heads) and the ensemble
// of align/ensemble.h, with the image size, resize method and backbone the models were trained on.
#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <iostream>

#include "airalign/align/ensemble.h"
#include "airalign/cli/command.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/features/extract.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/pi3/model.h"

namespace airalign::cli {
namespace {

namespace fs = std::filesystem;
using io::json;

struct AlignArgs {
  std::string weights, config, model, source, target, device = "cpu", dtype;
  bool json_out = false, verify = false;
};

double ms_since(std::chrono::steady_clock::time_point& t0) {
  auto now = std::chrono::steady_clock::now();
  double ms = std::chrono::duration<double, std::milli>(now - t0).count();
  t0 = now;
  return ms;
}

void run_align(const AlignArgs& a) {
  auto t0 = std::chrono::steady_clock::now();
  json timings = json::object();
  auto device = parse_device(a.device);
  {
    // The backbone's config first (cheap, no model): a checkpoint that would need a guessed one is refused
    // before anything else is loaded (docs/pi3.md §9).
    auto f = io::SafetensorsFile::open(a.weights);
    pi3::resolve_config(a.config, *f);
  }
  auto ens = align::Ensemble::load(a.model, device);
  const json& info = ens.store_info();
  timings["load_heads_ms"] = ms_since(t0);

  // The features must be made the way the training store made them.
  const auto isz = info.at("image_size");
  const io::ImageSize size{isz.at(0).get<int64_t>(), isz.at(1).get<int64_t>()};
  const auto resize = io::parse_resize_method(info.at("resize_method").get<std::string>());
  const std::string what = a.model + " (training store record)";
  const std::string train_dtype = io::require_string(info, "compute_dtype", what);
  const std::string store_dtype = io::require_string(info, "store_dtype", what);
  if (io::require_string(info, "feature_recipe", what) != features::kFeatureRecipe)
    fail("{}: the heads were trained on features \"{}\"; this airalign makes \"{}\"", a.model,
         info.at("feature_recipe").get<std::string>(), features::kFeatureRecipe);
  const std::string dtype_name_s = a.dtype.empty() ? train_dtype : a.dtype;
  auto dtype = parse_dtype(dtype_name_s);
  check_dtype_supported(dtype, device);
  if (dtype_name(dtype) != train_dtype)
    spdlog::warn("align: pi3 runs in {} (--dtype), the training features were computed in {}: expect small "
                 "differences from predict",
                 dtype_name(dtype), train_dtype);
  const auto& bb = info.at("backbone");
  const uint64_t size_bytes = fs::file_size(a.weights);
  if (size_bytes != bb.at("size").get<uint64_t>())
    fail("{}: this checkpoint ({} bytes) is not the one the heads in {} were trained on ({}, {} bytes)", a.weights,
         size_bytes, a.model, bb.at("file").get<std::string>(), bb.at("size").get<uint64_t>());
  // The backbone is identified by its content, always: a fine-tune of the same size would give other features.
  // (SHA-256 runs at ~1.3 GB/s here: about 3 s for the published checkpoint, once per process.)
  const std::string sha = sha256_file(a.weights);
  if (sha != bb.at("sha256").get<std::string>())
    fail("{}: SHA-256 {} differs from the training backbone's ({}): not the checkpoint the heads in {} were trained "
         "on",
         a.weights, sha, bb.at("sha256").get<std::string>(), a.model);
  auto loaded = pi3::load_pi3(a.weights, a.config, pi3::Precision::make(dtype, device));
  if (bb.contains("config") && loaded.config.config.to_json() != bb.at("config"))
    fail("{}: the pi3 config ({}) differs from the one the heads were trained with; pass the training --config",
         a.weights, loaded.config.source);
  timings["load_pi3_ms"] = ms_since(t0);

  features::FeatureExtractor fx(loaded.model, size, resize);
  if (2 * fx.cam_dim() != ens.cam_dim() || 2 * fx.pts_dim() != ens.pts_dim())
    fail("{}: feature widths {} / {} do not match the heads' {} / {}", a.model, 2 * fx.cam_dim(), 2 * fx.pts_dim(),
         ens.cam_dim(), ens.pts_dim());
  auto imgs = at::stack({fx.load(a.source), fx.load(a.target)});
  timings["decode_resize_ms"] = ms_since(t0);
  at::NoGradGuard ng;
  auto tokens = fx.encode(imgs, 2);
  if (device.is_cuda()) tokens.cpu();  // synchronise for honest stage times
  timings["encoder_ms"] = ms_since(t0);
  auto views = fx.decode_pairs(tokens, {{0, 1}}, 1);
  timings["decoder_features_ms"] = ms_since(t0);
  auto [f_cam, f_pts] = features::ordered_features(views, 0, false);
  // The heads were trained on features stored in the store's dtype: round these the same way.
  const auto st = parse_dtype(store_dtype);
  f_cam = f_cam.to(st).to(at::kFloat);
  f_pts = f_pts.to(st).to(at::kFloat);
  align::Prediction p;
  // A self-pair (the same file twice) gets exactly 0 0, as in `predict`.
  const bool self = fs::weakly_canonical(a.source) == fs::weakly_canonical(a.target);
  if (!self) p = ens.predict(f_cam, f_pts);
  timings["heads_ms"] = ms_since(t0);
  double total = 0;
  for (auto it = timings.begin(); it != timings.end(); ++it) total += it.value().get<double>();
  timings["total_ms"] = total;

  json out = {{"source", a.source},
              {"target", a.target},
              {"heading_deg", p.heading_deg},
              {"range_m", p.range_m},
              {"heading_spread_deg", p.heading_spread_deg},
              {"range_std", p.range_std},
              {"self_pair", self},
              {"models", ens.size()},
              {"device", device.str()},
              {"dtype", dtype_name(dtype)},
              {"training_dtype", train_dtype},
              {"feature_rounding", store_dtype},
              {"backbone_sha256", sha},
              {"run_identity", ens.summary().value("identity", json(nullptr))},
              {"image_size", {size.height, size.width}},
              {"timings", timings}};
  if (a.json_out) {
    std::cout << out.dump(1) << "\n";
    return;
  }
  std::cout << fmt::format("heading {:+.3f} deg (spread {:.3f} deg), range {:+.3f} m (std {:.3f} m) from {} models\n",
                           p.heading_deg, p.heading_spread_deg, p.range_m, p.range_std, ens.size());
  std::cout << fmt::format(
      "time: heads {:.0f} ms + pi3 load {:.0f} ms (once per process) | decode {:.0f} ms, encoder "
      "{:.0f} ms, decoder+features {:.0f} ms, heads {:.1f} ms\n",
      timings["load_heads_ms"].get<double>(), timings["load_pi3_ms"].get<double>(),
      timings["decode_resize_ms"].get<double>(), timings["encoder_ms"].get<double>(),
      timings["decoder_features_ms"].get<double>(), timings["heads_ms"].get<double>());
}

}  // namespace

void setup_align(CLI::App& app) {
  auto* c = app.add_subcommand("align", "One image pair in: relative heading and range from the trained ensemble");
  auto a = std::make_shared<AlignArgs>();
  c->add_option("--weights", a->weights, "pi3 checkpoint the heads were trained on")->required();
  c->add_option("--config", a->config, pi3::kConfigOptionHelp);
  c->add_option("--model", a->model, "training run folder (the --out of `airalign train`)")->required();
  c->add_option("source", a->source, "source image (current view)")->required();
  c->add_option("target", a->target, "target image")->required();
  c->add_option("--device", a->device, "cpu | cuda[:N]")->capture_default_str();
  c->add_option("--dtype", a->dtype, "pi3 compute dtype (default: the training store's)");
  c->add_flag("--verify-weights", a->verify,
              "compare the checkpoint's SHA-256 with the training backbone's (always done now; kept for scripts)");
  c->add_flag("--json", a->json_out, "print one JSON object");
  c->callback([a] { run_align(*a); });
}

}  // namespace airalign::cli
