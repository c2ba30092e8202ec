#include "airalign/pipeline/aligner.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/hash_cache.h"
#include "airalign/common/runtime.h"
#include "airalign/features/extract.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/pi3/config_resolve.h"
#include "airalign/pi3/model.h"

namespace airalign::pipeline {

using namespace align;  // the heads, folds, ensemble and run folder this controller drives

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

double ms_since(std::chrono::steady_clock::time_point& t0) {
  auto now = std::chrono::steady_clock::now();
  double ms = std::chrono::duration<double, std::milli>(now - t0).count();
  t0 = now;
  return ms;
}

}  // namespace

void AlignerOptions::validate() const {
  if (weights.empty()) usage_fail("align: --weights is required (the pi3 checkpoint the heads were trained on)");
  if (model.empty()) usage_fail("align: --model is required (the training run folder)");
}

struct Aligner::Impl {
  explicit Impl(Ensemble e) : ens(std::move(e)) {}
  Ensemble ens;
  std::unique_ptr<features::FeatureExtractor> fx;
  c10::Device device = c10::kCPU;
  c10::ScalarType store_dtype = c10::kHalf;
  json provenance, load_timings;
};

Aligner Aligner::load(const AlignerOptions& o) {
  o.validate();
  auto t0 = std::chrono::steady_clock::now();
  const auto device = parse_device(o.device);
  {
    // The backbone's config first (cheap, no model): a checkpoint that would need a guessed one is refused before
    // anything else is loaded (docs/pi3.md §9).
    auto f = io::SafetensorsFile::open(o.weights);
    pi3::resolve_config(o.config, *f);
  }
  auto impl = std::make_shared<Impl>(Ensemble::load(o.model, device));
  impl->device = device;
  const json& info = impl->ens.store_info();
  impl->load_timings["load_heads_ms"] = ms_since(t0);

  // The features must be made the way the training store made them.
  const std::string what = o.model + " (training store record)";
  // The same record `predict` requires: a run without any of it is refused here too, not assumed to match.
  const json rec = impl->ens.feature_settings(o.model);
  if (io::require_field(rec, "recipe", what) != features::feature_recipe_detail())
    fail("{}: the heads were trained on features of another recipe ({}); this airalign makes {}", o.model,
         rec.at("recipe").dump(), features::feature_recipe_detail().dump());
  // Every field read with its type checked and the record named: a damaged record is a message, not a JSON
  // library's exception, and no size read from it is allocated unchecked.
  const auto& isz = io::require_field(info, "image_size", what);
  const auto side = [&](size_t i) {
    return isz.is_array() && isz.size() == 2 && isz[i].is_number_integer() ? isz[i].get<int64_t>() : int64_t{0};
  };
  if (side(0) < 1 || side(1) < 1 || side(0) > io::kMaxImageSide || side(1) > io::kMaxImageSide)
    fail("{}: field \"image_size\" must be [height, width], each 1 to {} pixels, got {}", what, io::kMaxImageSide,
         isz.dump());
  const io::ImageSize size{side(0), side(1)};
  const Resize resize = io::require_choice(info, "resize_method", what, parse_resize);
  const ComputeDtype train_dtype = io::require_choice(info, "compute_dtype", what, parse_recorded_dtype);
  const StoreDtype store_dtype = io::require_choice(info, "store_dtype", what, parse_store_dtype);
  if (io::require_string(info, "feature_recipe", what) != features::kFeatureRecipe)
    fail("{}: the heads were trained on features \"{}\"; this airalign makes \"{}\"", o.model,
         info.at("feature_recipe").get<std::string>(), features::kFeatureRecipe);
  auto dtype = choose_compute_dtype(o.dtype ? *o.dtype : train_dtype, impl->device, "align");
  if (dtype_name(dtype) != to_string(train_dtype))
    spdlog::warn(
        "align: pi3 runs in {} (--dtype), the training features were computed in {}: expect small "
        "differences from predict",
        dtype_name(dtype), to_string(train_dtype));
  impl->store_dtype = store_dtype == StoreDtype::F16 ? at::kHalf : at::kFloat;
  const auto& bb = io::require_field(info, "backbone", what);
  const std::string bb_what = what + " backbone";
  const int64_t bb_size = io::require_int(bb, "size", bb_what);
  const std::string bb_sha = io::require_string(bb, "sha256", bb_what);
  const std::string bb_file = io::require_string(bb, "file", bb_what);
  const uint64_t size_bytes = fs::file_size(o.weights);
  if (bb_size < 0 || size_bytes != static_cast<uint64_t>(bb_size))
    fail("{}: this checkpoint ({} bytes) is not the one the heads in {} were trained on ({}, {} bytes)", o.weights,
         size_bytes, o.model, bb_file, bb_size);
  // The backbone is identified by its content, always: a fine-tune of the same size would give other features.
  // SHA-256 runs at ~1.3 GB/s here (about 3 s for the published checkpoint): a file unchanged since it was last
  // hashed (size, times, inode, device) takes the remembered hash, unless verify_weights.
  const FileHash hash = checkpoint_sha256(o.weights, o.verify_weights);
  const std::string& sha = hash.sha256;
  impl->load_timings["hash_weights_ms"] = ms_since(t0);  // apart from load_pi3_ms: the CLI adds the stages up
  if (sha != bb_sha)
    fail(
        "{}: SHA-256 {} differs from the training backbone's ({}): not the checkpoint the heads in {} were trained "
        "on",
        o.weights, sha, bb_sha, o.model);
  // The feature path only (no confidence decoder, point head or pose layers): less memory, fewer pages read.
  auto loaded = pi3::load_pi3(o.weights, o.config, pi3::Precision::make(dtype, impl->device), pi3::Parts::Features);
  if (loaded.config.config.to_json() != io::require_field(rec, "backbone_config", what))
    fail("{}: the pi3 config ({}) differs from the one the heads were trained with; pass the training --config",
         o.weights, loaded.config.source);
  impl->load_timings["load_pi3_ms"] = ms_since(t0);

  const int64_t patch = loaded.config.config.patch_size;
  if (size.height % patch != 0 || size.width % patch != 0)
    fail("{}: field \"image_size\" {}x{} is not a multiple of the backbone's patch size {}", what, size.height,
         size.width, patch);
  impl->fx = std::make_unique<features::FeatureExtractor>(loaded.model, size, resize);
  if (2 * impl->fx->cam_dim() != impl->ens.cam_dim() || 2 * impl->fx->pts_dim() != impl->ens.pts_dim())
    fail("{}: feature widths {} / {} do not match the heads' {} / {}", o.model, 2 * impl->fx->cam_dim(),
         2 * impl->fx->pts_dim(), impl->ens.cam_dim(), impl->ens.pts_dim());
  impl->provenance = {{"models", impl->ens.size()},
                      {"device", impl->device.str()},
                      {"dtype", dtype_name(dtype)},
                      {"training_dtype", to_string(train_dtype)},
                      {"feature_rounding", to_string(store_dtype)},
                      {"image_size", {size.height, size.width}},
                      {"resize_method", io::resize_method_name(resize)},
                      {"backbone_sha256", sha},
                      {"backbone_sha256_from", hash.from_cache ? "cache" : "file"},
                      {"config_source", loaded.config.source},
                      {"run_identity", impl->ens.summary().value("identity", json(nullptr))}};
  Aligner a;
  a.impl_ = impl;
  return a;
}

struct Aligner::Target {
  at::Tensor tokens;  // [1, hw, C]: the goal image's encoder tokens, on the model's device
  std::string path;   // the file it came from ("" for a buffer or tensor): a frame from the same file is a self-pair
};

namespace {

// An image the caller holds as a tensor, brought to the feature path's input: float [3, H, W] at the store's size.
at::Tensor input_tensor(const at::Tensor& image, const features::FeatureExtractor& fx, const std::string& what) {
  const auto size = fx.image_size();
  if (image.is_floating_point() && !at::isfinite(image).all().item<bool>())
    fail("{}: the image holds NaN or infinite values", what);
  // Values are clamped to [0, 1] as an image file's are; one of another scale is refused (io/image.h).
  if (const auto span = io::float_image_out_of_scale(image))
    fail(
        "{}: a float image holds values in [0, 1]; this one spans [{:g}, {:g}] (8-bit values as floats? divide "
        "by 255, or pass the 8-bit pixels)",
        what, span->first, span->second);
  if (image.dim() == 3 && image.size(1) == size.height && image.size(2) == size.width)
    return io::resize_image(image, size, fx.resize(), what).to(at::kFloat);
  return io::resize_image(image.cpu(), size, fx.resize(), what);
}

// The path a self-pair is recognised by: canonical where it resolves, else as given.
std::string canonical_or_given(const std::string& path) {
  std::error_code ec;
  const auto canon = fs::weakly_canonical(path, ec);
  return ec ? path : canon.string();
}

at::Tensor encode_one(const features::FeatureExtractor& fx, const at::Tensor& image, c10::Device device) {
  at::NoGradGuard ng;
  auto tokens = fx.encode(image.unsqueeze(0).to(device), 1);
  device_synchronize(device);  // honest stage times on a GPU
  return tokens;
}

}  // namespace

json Aligner::set_target_image(const at::Tensor& image, std::string path, double decode_ms) {
  const Impl& I = *impl_;
  auto t0 = std::chrono::steady_clock::now();
  auto t = std::make_shared<Target>();
  t->tokens = encode_one(*I.fx, image, I.device);
  t->path = std::move(path);
  const double encoder_ms = ms_since(t0);
  target_ = std::move(t);
  return {{"decode_resize_ms", decode_ms}, {"encoder_ms", encoder_ms}};
}

json Aligner::set_target(const std::string& path) {
  auto t0 = std::chrono::steady_clock::now();
  auto image = impl_->fx->load(path);
  const double decode_ms = ms_since(t0);
  return set_target_image(image, canonical_or_given(path), decode_ms);
}

json Aligner::set_target(const io::PixelView& pixels) {
  auto t0 = std::chrono::steady_clock::now();
  const auto& fx = *impl_->fx;
  auto image = io::image_from_pixels(pixels, fx.image_size(), fx.resize(), "set_target: the goal image");
  return set_target_image(image, "", ms_since(t0));
}

json Aligner::set_target(const at::Tensor& image) {
  auto t0 = std::chrono::steady_clock::now();
  auto input = input_tensor(image, *impl_->fx, "set_target: the goal image");
  return set_target_image(input, "", ms_since(t0));
}

AlignResult Aligner::align_image(const at::Tensor& frame, const std::string& path, double decode_ms) const {
  if (!target_) fail("align: no target set: call set_target(goal image) before align(frame)");
  const Impl& I = *impl_;
  auto t0 = std::chrono::steady_clock::now();
  AlignResult r;
  r.timings["decode_resize_ms"] = decode_ms;
  at::NoGradGuard ng;
  auto frame_tokens = encode_one(*I.fx, frame, I.device);
  r.timings["encoder_ms"] = ms_since(t0);
  // The frame is the source (view 0), the goal the target (view 1), as in the two-image form.
  auto tokens = at::cat({frame_tokens, target_->tokens}, 0);
  auto views = I.fx->decode_pairs(tokens, {{0, 1}}, 1);
  r.timings["decoder_features_ms"] = ms_since(t0);
  auto [f_cam, f_pts] = features::ordered_features(views, 0, false);
  // The heads were trained on features stored in the store's dtype: round these the same way.
  f_cam = f_cam.to(I.store_dtype).to(at::kFloat);
  f_pts = f_pts.to(I.store_dtype).to(at::kFloat);
  // A self-pair (the same file twice) gets exactly 0 0, as in `predict`.
  r.self_pair = !path.empty() && path == target_->path;
  if (!r.self_pair) r.prediction = I.ens.predict(f_cam, f_pts);
  r.timings["heads_ms"] = ms_since(t0);
  for (auto it = r.timings.begin(); it != r.timings.end(); ++it) r.total_ms += it.value().get<double>();
  return r;
}

AlignResult Aligner::align(const std::string& frame) const {
  auto t0 = std::chrono::steady_clock::now();
  auto image = impl_->fx->load(frame);
  const double decode_ms = ms_since(t0);
  return align_image(image, canonical_or_given(frame), decode_ms);
}

AlignResult Aligner::align(const io::PixelView& frame) const {
  auto t0 = std::chrono::steady_clock::now();
  const auto& fx = *impl_->fx;
  auto image = io::image_from_pixels(frame, fx.image_size(), fx.resize(), "align: the frame");
  return align_image(image, "", ms_since(t0));
}

AlignResult Aligner::align(const at::Tensor& frame) const {
  auto t0 = std::chrono::steady_clock::now();
  auto input = input_tensor(frame, *impl_->fx, "align: the frame");
  return align_image(input, "", ms_since(t0));
}

AlignResult Aligner::align_decoded(const at::Tensor& image, const std::string& file, double decode_ms) const {
  const auto size = impl_->fx->image_size();
  if (image.dim() != 3 || image.size(0) != 3 || image.size(1) != size.height || image.size(2) != size.width ||
      image.scalar_type() != at::kFloat)
    fail("align: {}: a decoded frame must be float [3, {}, {}], got {} {}", file, size.height, size.width,
         c10::str(image.sizes()), c10::toString(image.scalar_type()));
  return align_image(image, canonical_or_given(file), decode_ms);
}

AlignResult Aligner::align(const std::string& source, const std::string& target) const {
  // Through the stream form on a copy (this Aligner's own target stays as it is): one code path, the same numbers.
  Aligner pair = *this;
  const json t = pair.set_target(target);
  AlignResult r = pair.align(source);
  for (const char* k : {"decode_resize_ms", "encoder_ms"}) {
    r.timings[k] = r.timings[k].get<double>() + t.at(k).get<double>();
    r.total_ms += t.at(k).get<double>();
  }
  return r;
}

const json& Aligner::provenance() const {
  return impl_->provenance;
}
const json& Aligner::load_timings() const {
  return impl_->load_timings;
}
io::ImageSize Aligner::image_size() const {
  return impl_->fx->image_size();
}
io::ResizeMethod Aligner::resize_method() const {
  return impl_->fx->resize();
}
size_t Aligner::models() const {
  return impl_->ens.size();
}

}  // namespace airalign::pipeline
