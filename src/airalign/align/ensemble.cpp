#include "airalign/align/ensemble.h"

#include <cstdlib>
#include <filesystem>
#include <limits>
#include <map>
#include <set>

#include "airalign/align/heads.h"
#include "airalign/align/run_layout.h"
#include "airalign/common/circular.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"

namespace airalign::align {

namespace fs = std::filesystem;
using nlohmann::json;

Combined combine_members(const at::Tensor& unit_in, const at::Tensor& range_in) {
  if (unit_in.dim() != 3 || unit_in.size(2) != 2 || range_in.dim() != 2 || range_in.size(0) != unit_in.size(0) ||
      range_in.size(1) != unit_in.size(1) || unit_in.size(0) < 1)
    fail("ensemble: member outputs must be unit [M, N, 2] and range [M, N] with M >= 1, got {} and {}",
         c10::str(unit_in.sizes()), c10::str(range_in.sizes()));
  auto unit = unit_in.to(at::kCPU, at::kDouble);
  auto range = range_in.to(at::kCPU, at::kDouble);
  Combined c;
  auto mean = unit.mean(0);  // [N, 2]
  c.heading = at::atan2(mean.select(1, 1), mean.select(1, 0)) * (180.0 / M_PI);
  auto member_heading = at::atan2(unit.select(2, 1), unit.select(2, 0)) * (180.0 / M_PI);  // [M, N]
  auto mod = [](const at::Tensor& deg) { return at::where(deg < 0, deg + 360.0, deg); };
  c.heading_spread_deg = angles::circular_distance(mod(member_heading), mod(c.heading).unsqueeze(0)).mean(0);
  c.range = range.mean(0);
  c.range_std = range.std(0, /*unbiased=*/false);
  return c;
}

struct Ensemble::Impl {
  std::string run_dir;
  c10::Device device{c10::kCPU};
  std::vector<AirAlignHeads> models;
  std::vector<double> t_min, t_max;
  std::vector<EnsembleMember> members;
  int64_t cam_dim = 0, pts_dim = 0;
  json store, summary;
};

namespace {
constexpr int64_t kMaxFolds = std::numeric_limits<int>::max();  // fold numbers are ints (fold_N folders)

// The settings a fold's weights were trained as (their metadata, written beside the weights since airalign recorded
// them) against its config.json: an edited t_max or activation would load and give other numbers without a word.
void check_config_against_weights(const json& cfg, const std::string& cfg_path,
                                  const std::map<std::string, std::string>& meta, const std::string& weights) {
  auto differs = [&](const std::string& field, const std::string& config_says, const std::string& weights_say) {
    fail("{}: field \"{}\" is {}, but {} was trained with {} (an edited config?)", cfg_path, field, config_says,
         weights, weights_say);
  };
  if (auto h = meta.find("heads"); h != meta.end()) {
    json trained;
    try {
      trained = json::parse(h->second);
    } catch (const json::exception&) {
      fail("{}: metadata \"heads\" is not JSON (a damaged file)", weights);
    }
    if (io::require_field(cfg, "heads", cfg_path) != trained) differs("heads", cfg["heads"].dump(), trained.dump());
  }
  for (const char* key : {"t_min", "t_max"})
    if (auto t = meta.find(key); t != meta.end()) {
      char* end = nullptr;
      const double v = std::strtod(t->second.c_str(), &end);
      if (!end || *end != '\0') fail("{}: metadata \"{}\" is not a number (a damaged file)", weights, key);
      if (io::require_number(cfg, key, cfg_path) != v)
        differs(key, fmt::format("{}", cfg[key].get<double>()), t->second);
    }
}
}  // namespace

Ensemble Ensemble::load(const std::string& run_dir, c10::Device device) {
  auto impl = std::make_shared<Impl>();
  impl->run_dir = run_dir;
  impl->device = device;
  const fs::path run(run_dir);
  if (!fs::is_directory(run)) fail("{}: no such model folder (expected the --out folder of `airalign train`)", run_dir);
  const auto summary_path = (run / kSummaryFile).string();
  if (!fs::exists(summary_path))
    fail(
        "{}: no {}: the training run is incomplete (not finished, or not an airalign run); finish it by rerunning "
        "`airalign train` with the same --out",
        run_dir, kSummaryFile);
  auto summary = io::read_json_file(summary_path);
  impl->summary = summary;
  const auto& folds = io::require_field(summary, "folds", summary_path);
  if (!folds.is_array() || folds.empty()) fail("{}: \"folds\" must be a non-empty list", summary_path);
  // A finished run lists each of its k folds: fewer would silently average fewer models.
  if (summary.contains("k")) {
    const int64_t k = io::require_int(summary, "k", summary_path);
    if (k != static_cast<int64_t>(folds.size()))
      fail("{}: lists {} folds, but the run has k = {} (a damaged summary)", summary_path, folds.size(), k);
  }
  std::set<int64_t> listed;
  for (const auto& f : folds) {
    const int64_t fold_n = io::require_int(f, "fold", summary_path);
    if (fold_n < 0 || fold_n >= kMaxFolds)
      fail("{}: fold {} is outside 0..{} (a damaged summary)", summary_path, fold_n, kMaxFolds - 1);
    if (!listed.insert(fold_n).second)
      fail("{}: fold {} is listed twice (a damaged summary: the ensemble would count one model twice)", summary_path,
           fold_n);
    const int fold = static_cast<int>(fold_n);
    const fs::path dir = run / fold_dir_name(fold);
    const auto cfg_path = (dir / "config.json").string();
    if (!fs::exists(cfg_path)) fail("{}: missing: the fold {} model of {} is incomplete", cfg_path, fold, run_dir);
    auto cfg = io::read_json_file(cfg_path);
    if (io::get_string(cfg, "format", "", cfg_path) != kModelFormat) fail("{}: not an airalign heads config", cfg_path);
    if (io::require_int(cfg, "format_version", cfg_path) != kModelFormatVersion)
      fail("{}: format_version {} is not supported", cfg_path, io::require_int(cfg, "format_version", cfg_path));
    auto spec = HeadsSpec::from_json(io::require_field(cfg, "heads", cfg_path), cfg_path + " heads");
    const std::string weights_name = io::require_string(cfg, "weights", cfg_path);
    // A file of the fold's own folder (what train writes), not a path that reaches out of the run.
    if (weights_name.empty() || weights_name.find('/') != std::string::npos || weights_name == "." ||
        weights_name == "..")
      fail("{}: weights \"{}\" is not a file name in the fold's folder (a damaged or edited config)", cfg_path,
           weights_name);
    const auto weights = (dir / weights_name).string();
    if (!fs::exists(weights)) fail("{}: missing: the fold {} weights named by {}", weights, fold, cfg_path);
    if (sha256_file(weights) != io::require_string(cfg, "weights_sha256", cfg_path))
      fail("{}: its SHA-256 differs from the one {} records (file replaced or damaged)", weights, cfg_path);
    auto file = io::SafetensorsFile::open(weights);
    // The config's widths size the model built below: they must be those of the tensors the file holds (whose
    // sizes the file's own length bounds), checked before anything of theirs is allocated.
    double held = 0;
    for (const auto& e : file->tensors()) held += static_cast<double>(e.numel);
    if (spec.parameter_count() != held)
      fail(
          "{}: its heads (cam_dim {}, pts_dim {}, hidden {}) have {:.0f} parameters, but {} holds {:.0f} (config "
          "and weights do not belong together)",
          cfg_path, spec.cam_dim, spec.pts_dim, spec.hidden, spec.parameter_count(), weights, held);
    std::vector<std::pair<std::string, at::Tensor>> ts;
    for (const auto& e : file->tensors()) ts.emplace_back(e.name, io::tensor(*file, e.name));
    AirAlignHeads m(spec);
    load_named_state(m, ts, weights);
    m->to(device);
    m->eval();
    if (impl->models.empty()) {
      impl->cam_dim = spec.cam_dim;
      impl->pts_dim = spec.pts_dim;
      impl->store = cfg.value("store", json::object());
    } else if (cfg.value("store", json::object()).value("fingerprint", "") != impl->store.value("fingerprint", "")) {
      // The ensemble averages models of one training store; folds of different runs cannot be mixed.
      fail("{}: fold {} was trained on another feature store (fingerprint {}) than fold {} ({})", run_dir, fold,
           cfg.value("store", json::object()).value("fingerprint", "(none)"), impl->members[0].fold,
           impl->store.value("fingerprint", "(none)"));
    } else if (spec.cam_dim != impl->cam_dim || spec.pts_dim != impl->pts_dim) {
      fail("{}: fold {} expects features of widths {} / {}, fold {} {} / {}", run_dir, fold, spec.cam_dim, spec.pts_dim,
           impl->members[0].fold, impl->cam_dim, impl->pts_dim);
    }
    impl->models.push_back(m);
    const double t_min = io::require_number(cfg, "t_min", cfg_path), t_max = io::require_number(cfg, "t_max", cfg_path);
    if (!(t_min < t_max)) fail("{}: t_min {} must be below t_max {} (the translation's range)", cfg_path, t_min, t_max);
    // After the checks of the config on its own, which name the problem more exactly than a mismatch would.
    check_config_against_weights(cfg, cfg_path, file->metadata(), weights);
    impl->t_min.push_back(t_min);
    impl->t_max.push_back(t_max);
    impl->members.push_back(
        {fold, io::require_int(cfg, "epoch", cfg_path), io::require_number(cfg, "score", cfg_path), dir.string()});
  }
  Ensemble e;
  e.impl_ = impl;
  return e;
}

BatchPrediction Ensemble::predict_batch(const at::Tensor& f_cam, const at::Tensor& f_pts, int64_t chunk) const {
  const auto& I = *impl_;
  if (f_cam.dim() != 2 || f_pts.dim() != 2 || f_cam.size(0) != f_pts.size(0))
    fail("ensemble: f_cam and f_pts must be [N, width] with the same N, got {} and {}", c10::str(f_cam.sizes()),
         c10::str(f_pts.sizes()));
  if (f_cam.size(1) != I.cam_dim || f_pts.size(1) != I.pts_dim)
    fail(
        "ensemble: the features have widths f_cam {} / f_pts {}, but the models in {} were trained on f_cam {} / "
        "f_pts {}",
        f_cam.size(1), f_pts.size(1), I.run_dir, I.cam_dim, I.pts_dim);
  if (chunk < 1) fail("ensemble: chunk must be positive");
  at::NoGradGuard ng;
  const int64_t n = f_cam.size(0);
  BatchPrediction out;
  for (int64_t b = 0; b < n; b += chunk) {
    const int64_t e = std::min(n, b + chunk);
    auto c = f_cam.slice(0, b, e).to(I.device).to(at::kFloat);
    auto p = f_pts.slice(0, b, e).to(I.device).to(at::kFloat);
    std::vector<at::Tensor> units, ranges;
    for (size_t m = 0; m < I.models.size(); ++m) {
      auto o = I.models[m]->forward(c, p);
      units.push_back(o.heading_unit.to(at::kDouble));
      ranges.push_back(denormalize_translation(o.trans_norm.to(at::kDouble), I.t_min[m], I.t_max[m]));
    }
    auto comb = combine_members(at::stack(units), at::stack(ranges));
    auto push = [&](std::vector<double>& v, const at::Tensor& t) {
      auto x = t.contiguous();
      v.insert(v.end(), x.data_ptr<double>(), x.data_ptr<double>() + x.numel());
    };
    push(out.heading_deg, comb.heading);
    push(out.range_m, comb.range);
    push(out.heading_spread_deg, comb.heading_spread_deg);
    push(out.range_std, comb.range_std);
  }
  return out;
}

Prediction Ensemble::predict(const at::Tensor& f_cam, const at::Tensor& f_pts) const {
  auto c = f_cam.dim() == 1 ? f_cam.unsqueeze(0) : f_cam;
  auto p = f_pts.dim() == 1 ? f_pts.unsqueeze(0) : f_pts;
  if (c.size(0) != 1 || p.size(0) != 1)
    fail("ensemble: predict() takes one pair ([width] or [1, width]); use predict_batch for {} rows", c.size(0));
  auto b = predict_batch(c, p, 1);
  return {b.heading_deg[0], b.range_m[0], b.heading_spread_deg[0], b.range_std[0]};
}

int64_t Ensemble::cam_dim() const {
  return impl_->cam_dim;
}
int64_t Ensemble::pts_dim() const {
  return impl_->pts_dim;
}
size_t Ensemble::size() const {
  return impl_->models.size();
}
const std::vector<EnsembleMember>& Ensemble::members() const {
  return impl_->members;
}
const nlohmann::json& Ensemble::store_info() const {
  return impl_->store;
}
nlohmann::json Ensemble::feature_settings(const std::string& context) const {
  const auto& i = impl_->store;
  nlohmann::json out = nlohmann::json::object();
  std::string missing;
  for (const char* key : {"feature_recipe", "recipe", "image_size", "resize_method", "backbone_sha256",
                          "backbone_config", "compute_dtype", "store_dtype"}) {
    const nlohmann::json* rec = nullptr;
    if (std::string(key) == "backbone_config") {
      if (i.contains("backbone") && i["backbone"].is_object() && i["backbone"].contains("config"))
        rec = &i["backbone"]["config"];
    } else if (i.contains(key)) {
      rec = &i[key];
    }
    if (rec)
      out[key] = *rec;
    else
      missing += (missing.empty() ? "" : ", ") + std::string(key);
  }
  if (!missing.empty())
    fail("{}: the training store record of {} lacks {}: it was made by an older airalign; train the heads again",
         context, impl_->run_dir, missing);
  return out;
}
const nlohmann::json& Ensemble::summary() const {
  return impl_->summary;
}
const std::string& Ensemble::run_dir() const {
  return impl_->run_dir;
}
c10::Device Ensemble::device() const {
  return impl_->device;
}

}  // namespace airalign::align
