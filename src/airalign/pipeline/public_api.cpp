// The public API (include/airalign/) on top of the controllers: typed options in, the controllers' options out;
// results copied into the public structs. Nothing here computes: each function calls one controller.
#include <ATen/ATen.h>

#include <fmt/format.h>

#include "airalign/align/config.h"
#include "airalign/aligner.h"
#include "airalign/common/error.h"
#include "airalign/extract.h"
#include "airalign/feature_store.h"
#include "airalign/features/store.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/pipeline/aligner.h"
#include "airalign/pipeline/extract.h"
#include "airalign/pipeline/predict.h"
#include "airalign/pipeline/train.h"
#include "airalign/predict.h"
#include "airalign/train.h"

namespace airalign {

// ---- Aligner ----------------------------------------------------------------------------------------------------

struct Aligner::Impl {
  pipeline::Aligner aligner;
};

namespace {

AlignTimings public_timings(const nlohmann::json& t) {
  AlignTimings o;
  o.decode_resize_ms = t.value("decode_resize_ms", 0.0);
  o.encoder_ms = t.value("encoder_ms", 0.0);
  o.decoder_features_ms = t.value("decoder_features_ms", 0.0);
  o.heads_ms = t.value("heads_ms", 0.0);
  o.total_ms = o.decode_resize_ms + o.encoder_ms + o.decoder_features_ms + o.heads_ms;
  return o;
}

AlignResult public_result(const pipeline::AlignResult& r) {
  AlignResult o;
  o.heading_deg = r.prediction.heading_deg;
  o.range_m = r.prediction.range_m;
  o.heading_spread_deg = r.prediction.heading_spread_deg;
  o.range_std_m = r.prediction.range_std;
  o.self_pair = r.self_pair;
  o.timings = public_timings(r.timings);
  o.timings.total_ms = r.total_ms;
  return o;
}

io::PixelView pixel_view(const Pixels& p) {
  return {p.data, p.width, p.height, p.stride,
          p.order == Pixels::Order::RGB ? io::ChannelOrder::RGB : io::ChannelOrder::BGR};
}

}  // namespace

Aligner::Aligner(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Aligner::Aligner(const Aligner& o) : impl_(std::make_unique<Impl>(*o.impl_)) {}
Aligner& Aligner::operator=(const Aligner& o) {
  if (this != &o) impl_ = std::make_unique<Impl>(*o.impl_);
  return *this;
}
Aligner::Aligner(Aligner&&) noexcept = default;
Aligner& Aligner::operator=(Aligner&&) noexcept = default;
Aligner::~Aligner() = default;

Aligner Aligner::load(const AlignerOptions& options) {
  pipeline::AlignerOptions o;
  o.weights = options.weights.string();
  o.config = options.config.string();
  o.model = options.model.string();
  o.device = options.device;
  o.dtype = options.dtype;
  o.verify_weights = options.verify_weights;
  return Aligner(std::make_unique<Impl>(Impl{pipeline::Aligner::load(o)}));
}

AlignResult Aligner::align(const std::filesystem::path& source, const std::filesystem::path& target) const {
  return public_result(impl_->aligner.align(source.string(), target.string()));
}

AlignTimings Aligner::set_target(const std::filesystem::path& image) {
  return public_timings(impl_->aligner.set_target(image.string()));
}

AlignTimings Aligner::set_target(const Pixels& image) {
  return public_timings(impl_->aligner.set_target(pixel_view(image)));
}

bool Aligner::has_target() const {
  return impl_->aligner.has_target();
}

AlignResult Aligner::align(const std::filesystem::path& frame) const {
  return public_result(impl_->aligner.align(frame.string()));
}

AlignResult Aligner::align(const Pixels& frame) const {
  return public_result(impl_->aligner.align(pixel_view(frame)));
}

AlignerProvenance Aligner::provenance() const {
  const nlohmann::json& j = impl_->aligner.provenance();
  AlignerProvenance p;
  // The record holds the canonical text forms the loader wrote from these very types.
  p.device = Device::parse(j.at("device").get<std::string>());
  p.dtype = parse_recorded_dtype(j.at("dtype").get<std::string>());
  p.training_dtype = parse_recorded_dtype(j.at("training_dtype").get<std::string>());
  p.store_dtype = parse_store_dtype(j.at("feature_rounding").get<std::string>());
  p.resize = parse_resize(j.at("resize_method").get<std::string>());
  const auto size = impl_->aligner.image_size();
  p.image_height = size.height;
  p.image_width = size.width;
  p.backbone_sha256 = j.value("backbone_sha256", "");
  if (j.contains("run_identity") && j["run_identity"].is_string()) p.run_id = j["run_identity"].get<std::string>();
  p.models = impl_->aligner.models();
  p.json = j.dump();
  return p;
}

std::pair<int64_t, int64_t> Aligner::image_size() const {
  const auto s = impl_->aligner.image_size();
  return {s.height, s.width};
}

// ---- extract, train, predict --------------------------------------------------------------------------------------

ExtractSummary extract(const ExtractOptions& options) {
  pipeline::ExtractOptions o;
  o.data_root = options.data_root.string();
  o.split = options.split;
  o.weights = options.weights.string();
  o.config = options.config.string();
  o.out = options.out.string();
  o.image_size = options.image_size;
  o.resize = options.resize;
  o.dtype = options.dtype;
  o.store_dtype = options.store_dtype;
  o.device = options.device;
  o.batch = options.batch;
  o.shard = options.shard;
  o.scenes = options.scenes;
  o.pairs_per_scene = options.pairs_per_scene;
  o.subsample = options.subsample == ExtractOptions::Subsample::Uniform ? data::SubsampleMode::Uniform
                                                                        : data::SubsampleMode::Balanced;
  o.seed = options.seed;
  o.on_bad_image = options.on_bad_image == ExtractOptions::OnBadImage::Error
                       ? pipeline::ExtractOptions::OnBadImage::Error
                       : pipeline::ExtractOptions::OnBadImage::Skip;
  o.shard_pairs = options.shard_pairs;
  o.loader_threads = options.loader_threads;
  o.overlap = options.overlap;
  o.verify_weights = options.verify_weights;
  const pipeline::ExtractSummary s = pipeline::run_extract(o);
  ExtractSummary out;
  out.rank = s.rank;
  out.world = s.world;
  out.shards_total = s.shards_total;
  out.shards_mine = s.shards_mine;
  out.shards_already = s.shards_already;
  out.shards_written = s.shards_written;
  out.pairs_written = s.pairs_written;
  out.pairs_skipped = s.pairs_skipped;
  out.seconds = s.seconds;
  out.pairs_per_second = s.pairs_per_second;
  out.batch = s.batch;
  return out;
}

TrainSummary train(const TrainOptions& options) {
  align::TrainConfig cfg;
  if (!options.config.empty()) cfg = align::read_train_config(options.config.string());
  for (const auto& s : options.set) cfg.set(s);
  // The typed options last, each copied into its config key and checked (as `airalign train`'s named flags).
  align::TrainOverrides given;
  given.folds = options.folds;
  given.epochs = options.epochs;
  given.lr = options.lr;
  given.batch = options.batch;
  if (options.device) given.device = options.device->str();
  given.hidden = options.hidden;
  given.fold_batched = options.fold_batched;
  given.seed = options.seed;
  given.apply_to(cfg);
  const align::TrainSummary s = pipeline::train_from_store(options.features.string(), options.out.string(), cfg);
  TrainSummary out;
  for (const auto& f : s.folds)
    out.folds.push_back({f.fold, f.best_epoch, f.score, f.dist, f.ang, f.train_rows, f.val_rows, f.scenes});
  out.cv_score = s.cv_score;
  out.cv_dist = s.cv_dist;
  out.cv_ang = s.cv_ang;
  out.mean_fold_score = s.mean_fold_score;
  return out;
}

PredictSummary predict(const PredictOptions& options) {
  pipeline::PredictOptions o;
  o.features = options.features.string();
  o.model = options.model.string();
  o.out = options.out.string();
  o.snap = options.snap == PredictOptions::Snap::PairUAV ? pipeline::PredictOptions::Snap::PairUAV
                                                         : pipeline::PredictOptions::Snap::Off;
  o.snap_options.sigma_heading_deg = options.snap_sigma_heading_deg;
  o.snap_options.sigma_range_m = options.snap_sigma_range_m;
  o.device = options.device;
  o.batch = options.batch;
  const pipeline::PredictResult r = pipeline::run_predict(o);
  return {r.rows, r.self_pairs, r.wrote_result_txt, r.score};
}

// ---- the feature store's features ---------------------------------------------------------------------------------

StoreFeatures read_store_features(const std::filesystem::path& store) {
  features::FeatureTable t = features::load_store(store.string());
  StoreFeatures f;
  f.cam_dim = t.spec.cam_dim;
  f.pts_dim = t.spec.pts_dim;
  const int64_t n = t.size();
  if (n == 0) return f;
  // Rows in pair-index order, whatever order the shards hold them in.
  const at::Tensor order = at::argsort(t.pair_index);
  auto take = [&](const at::Tensor& x, auto tag) {
    using T = decltype(tag);
    at::Tensor y = x.index_select(0, order).contiguous();
    const T* p = y.data_ptr<T>();
    return std::vector<T>(p, p + y.numel());
  };
  f.pair_index = take(t.pair_index, int64_t{});
  f.cam = take(t.f_cam.to(at::kFloat), float{});
  f.pts = take(t.f_pts.to(at::kFloat), float{});
  if (t.has_labels()) {
    f.heading_deg = take(t.heading.to(at::kDouble), double{});
    f.range_m = take(t.range.to(at::kDouble), double{});
  }
  return f;
}

}  // namespace airalign
