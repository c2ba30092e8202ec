#include "airalign/pipeline/predict.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include <filesystem>
#include <utility>

#include "airalign/align/ensemble.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/progress.h"
#include "airalign/common/runtime.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/eval/report.h"
#include "airalign/eval/result_txt.h"
#include "airalign/eval/submission.h"
#include "airalign/features/store.h"
#include "airalign/io/json.h"
#include "airalign/metric.h"

namespace airalign::pipeline {

using namespace align;  // the heads, folds, ensemble and run folder this controller drives

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// The store must describe the same features the models were trained on: other widths can never work, and another
// recipe, image size, resize method, backbone (weights or config), compute dtype or storage dtype gives other
// numbers that the heads would take without a word. Every one of these is recorded by training (the fold's `store`
// record) and compared here; a record without one of them is refused rather than assumed to match.
void check_features_match(const Ensemble& ens, const features::FeatureTable& t, const std::string& store) {
  const auto& s = t.spec;
  if (s.cam_dim != ens.cam_dim() || s.pts_dim != ens.pts_dim())
    fail(
        "{}: the store's features have widths f_cam {} / f_pts {}, but the models in {} were trained on f_cam {} / "
        "f_pts {}: extract features with the training store's settings",
        store, s.cam_dim, s.pts_dim, ens.run_dir(), ens.cam_dim(), ens.pts_dim());
  const json rec = ens.feature_settings(store);
  const std::vector<std::pair<const char*, json>> mine = {{"feature_recipe", s.feature_recipe},
                                                          {"recipe", s.recipe_detail},
                                                          {"image_size", json::array({s.image_height, s.image_width})},
                                                          {"resize_method", s.resize_method},
                                                          {"backbone_sha256", s.backbone_sha256},
                                                          {"backbone_config", s.backbone_config},
                                                          {"compute_dtype", s.compute_dtype},
                                                          {"store_dtype", s.store_dtype}};
  std::string diff;
  for (const auto& [key, value] : mine)
    if (rec.at(key) != value)
      diff +=
          fmt::format("{}{} (model: {}, store: {})", diff.empty() ? "" : ", ", key, rec.at(key).dump(), value.dump());
  if (!diff.empty())
    fail(
        "{}: the store's features were made with other settings than the training store of {}: {}; extract them "
        "with the training store's settings",
        store, ens.run_dir(), diff);
}

// A result.txt row is a pair of the split in the official order (docs/pairuav.md §5): the store must hold every row.
void check_covers_split(const features::FeatureTable& t, const std::string& store) {
  const std::string why = "no result.txt can be made: it needs one line for every pair of the split, in order";
  if (!t.skipped.empty())
    fail("{}: {} pair(s) were skipped at extraction (first: pair {}, {}: {}); {}", store, t.skipped.size(),
         t.skipped[0].pair_index, t.skipped[0].image, t.skipped[0].reason, why);
  const auto& sel = t.spec.selection;
  if (sel.is_object()) {
    if (sel.contains("scenes") && sel["scenes"].is_array() && !sel["scenes"].empty())
      fail("{}: the store holds a selection of {} scene(s) of the split, not all of it; {}", store,
           sel["scenes"].size(), why);
    if (sel.contains("pairs_per_scene") && sel["pairs_per_scene"].is_number() &&
        sel["pairs_per_scene"].get<double>() > 0)
      fail("{}: the store holds a subsample ({} pairs per scene); {}", store, sel["pairs_per_scene"].dump(), why);
    for (const char* k : {"total_pairs", "split_pairs"})
      if (sel.contains(k) && sel[k].is_number_integer() && sel[k].get<int64_t>() != t.size())
        fail("{}: the store holds {} of the split's {} pairs; {}", store, t.size(), sel[k].get<int64_t>(), why);
  }
  if (t.size() == 0) fail("{}: the store holds no pairs; {}", store, why);
  auto pi = t.pair_index.contiguous();
  const int64_t* p = pi.data_ptr<int64_t>();
  for (int64_t i = 0; i < t.size(); ++i)
    if (p[i] != i)
      fail("{}: pair {} is missing (row {} holds pair {}{}); {}", store, i, i, p[i],
           i == 0 ? ", the store does not start at pair 0" : fmt::format(", after pair {}", p[i - 1]), why);
}

// A temp folder beside DIR, removed unless committed.
class Staging {
 public:
  explicit Staging(fs::path out) : out_(std::move(out)) {
    auto parent = out_.parent_path().empty() ? fs::path(".") : out_.parent_path();
    fs::create_directories(parent);
    // Named as temp files are (temp_path_for: pid and host tag), so that only a killed run's of this host is
    // removed (is_stale_temp): a pid alone removed a live run's folder on another host of a shared filesystem.
    const std::string target = out_.filename().string();
    std::error_code ec;
    const std::string legacy = fmt::format(".{}.tmp.", temp_stem(target));  // ".<name>.tmp.<pid>" before the tag
    auto legacy_stale = [&](const std::string& n) {
      if (n.size() <= legacy.size() || n.compare(0, legacy.size(), legacy) != 0) return false;
      if (n.find_first_not_of("0123456789", legacy.size()) != std::string::npos) return false;
      return local_process_gone(std::strtol(n.c_str() + legacy.size(), nullptr, 10));
    };
    for (const auto& e : fs::directory_iterator(parent, ec)) {  // staging folders of killed runs
      const std::string n = e.path().filename().string();
      if (!is_stale_temp(n, target) && !legacy_stale(n)) continue;
      std::error_code rm;
      fs::remove_all(e.path(), rm);
    }
    dir_ = temp_path_for(parent / target);
    fs::remove_all(dir_);
    fs::create_directory(dir_);
  }
  ~Staging() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path path(const std::string& name) const { return dir_ / name; }
  // Moves the staged files into DIR (each rename is atomic), and removes `stale` outputs of an earlier run that
  // this run does not produce, so DIR never mixes two runs.
  void commit(const std::vector<std::string>& files, const std::vector<std::string>& stale) {
    if (fs::exists(out_) && !fs::is_directory(out_)) fail("{}: exists and is not a folder", out_.string());
    fs::create_directories(out_);
    for (const auto& s : stale) {
      std::error_code ec;
      if (fs::exists(out_ / s)) {
        spdlog::info("predict: removing {} of an earlier run (this store gives none)", (out_ / s).string());
        fs::remove(out_ / s, ec);
      }
    }
    for (const auto& f : files) fs::rename(dir_ / f, out_ / f);
    fsync_path(out_, true);
  }

 private:
  fs::path out_, dir_;
};

}  // namespace

PredictOptions::Snap parse_snap(const std::string& text) {
  if (text == "pairuav") return PredictOptions::Snap::PairUAV;
  if (text.empty() || text == "off") return PredictOptions::Snap::Off;
  usage_fail("predict: --snap \"{}\": the only snapping rule is pairuav", text);
}

std::string snap_name(PredictOptions::Snap s) {
  return s == PredictOptions::Snap::PairUAV ? "pairuav" : "off";
}

void PredictOptions::validate() const {
  if (features.empty()) usage_fail("predict: --features is required (the feature store)");
  if (model.empty()) usage_fail("predict: --model is required (the training run folder)");
  if (out.empty()) usage_fail("predict: --out is required (the output folder)");
  for (auto [v, name] : {std::pair{snap_options.sigma_heading_deg, "--snap-sigma-heading"},
                         std::pair{snap_options.sigma_range_m, "--snap-sigma-range"}})
    if (!(v >= 0) || !std::isfinite(v))  // inf would weigh that term to nothing: a snap by the other alone
      usage_fail("predict: {} {}: must be finite and >= 0 (0: the run's held-out RMS errors)", name, v);
  if (batch < 1) usage_fail("predict: --batch {}: must be at least 1", batch);
  if (snap == Snap::Off && (snap_options.sigma_heading_deg > 0 || snap_options.sigma_range_m > 0))
    spdlog::warn("predict: --snap-sigma-heading / --snap-sigma-range are used only with --snap pairuav: ignored");
}

PredictResult run_predict(const PredictOptions& o) {
  o.validate();
  auto device = parse_device(o.device);
  auto ens = Ensemble::load(o.model, device);
  spdlog::info("predict: ensemble of {} fold model(s) from {} on {}", ens.size(), o.model, device.str());
  auto t = features::load_store(o.features);
  check_features_match(ens, t, o.features);
  const bool test_store = !t.has_labels();
  if (test_store) check_covers_split(t, o.features);  // before any work or output

  SnapOptions snap = o.snap_options;
  if (o.snap == PredictOptions::Snap::PairUAV && (snap.sigma_heading_deg <= 0 || snap.sigma_range_m <= 0)) {
    const auto& rms = ens.summary().value("heldout_rms", json::object());
    const auto usable = [&](const char* key) {
      return rms.contains(key) && rms[key].is_number() && std::isfinite(rms[key].get<double>());
    };
    if (!usable("heading_deg") || !usable("range_m"))
      fail(
          "{}: summary.json has no finite held-out RMS errors to weigh the snap cost; give --snap-sigma-heading and "
          "--snap-sigma-range",
          o.model);
    // a perfect held-out fit would give 0: keep the cost finite
    if (snap.sigma_heading_deg <= 0) snap.sigma_heading_deg = std::max(1e-6, rms["heading_deg"].get<double>());
    if (snap.sigma_range_m <= 0) snap.sigma_range_m = std::max(1e-6, rms["range_m"].get<double>());
    spdlog::info("predict: snapping to PairUAV's legal frame offsets with σ_h = {:.4g}°, σ_r = {:.4g} m",
                 snap.sigma_heading_deg, snap.sigma_range_m);
  }
  // Batch by batch under a progress bar (the Python module's callback and Ctrl-C check ride on it).
  BatchPrediction b;
  {
    const int64_t n = t.f_cam.size(0);
    Progress bar("predict", n, "pairs");
    for (int64_t s = 0; s < n; s += o.batch) {
      const int64_t e = std::min(n, s + o.batch);
      auto part = ens.predict_batch(t.f_cam.slice(0, s, e), t.f_pts.slice(0, s, e), o.batch);
      for (auto [to, from] :
           {std::pair{&b.heading_deg, &part.heading_deg}, std::pair{&b.range_m, &part.range_m},
            std::pair{&b.heading_spread_deg, &part.heading_spread_deg}, std::pair{&b.range_std, &part.range_std}})
        to->insert(to->end(), from->begin(), from->end());
      bar.advance(e - s);
    }
    bar.finish();
  }
  PredictResult res;
  res.rows = b.size();
  size_t snapped = 0;
  for (size_t i = 0; i < b.size(); ++i) {
    if (t.rows[i].is_self()) {  // same image: no motion (docs/pairuav.md §3.2), exactly 0 0 (§7)
      b.heading_deg[i] = b.range_m[i] = b.heading_spread_deg[i] = b.range_std[i] = 0.0;
      ++res.self_pairs;
      continue;
    }
    if (o.snap == PredictOptions::Snap::PairUAV) {
      auto s = snap_pairuav(b.heading_deg[i], b.range_m[i], snap);
      snapped += (s.heading != b.heading_deg[i] || s.range != b.range_m[i]);
      b.heading_deg[i] = s.heading;
      b.range_m[i] = s.range;
    }
  }
  json info = {{"model", fs::absolute(o.model).lexically_normal().string()},
               {"members", json::array()},
               {"store", fs::absolute(o.features).lexically_normal().string()},
               {"store_fingerprint", t.spec.fp()},
               {"split", t.spec.split},
               {"rows", res.rows},
               {"self_pairs", res.self_pairs},
               {"snap", o.snap == PredictOptions::Snap::Off ? json(nullptr) : json(snap_name(o.snap))},
               {"device", device.str()},
               {"batch", o.batch},
               {"run_identity", ens.summary().value("identity", json(nullptr))}};
  for (const auto& m : ens.members())
    info["members"].push_back({{"fold", m.fold}, {"epoch", m.epoch}, {"score", m.score}});
  if (o.snap != PredictOptions::Snap::Off) {
    info["snap_sigma"] = {{"heading_deg", snap.sigma_heading_deg}, {"range_m", snap.sigma_range_m}};
    // what "pairuav" means: the offsets two of PairUAV's 54 frames can give (docs/pairuav.md §3.2)
    info["snap_frames"] = 54;
    info["snap_offsets"] = pairuav_offsets().size();
  }
  // The rule the run selected its epochs by (summary.json "rule"): recorded for every store, so that `eval` of these
  // predictions scores with it without reaching back to the run folder (which may move).
  const std::string rule = io::require_string(ens.summary(), "rule", o.model + "/summary.json");
  info["rule"] = rule;
  if (!test_store) {
    auto h = t.heading.contiguous(), r = t.range.contiguous();
    std::vector<double> th(h.data_ptr<double>(), h.data_ptr<double>() + h.numel());
    std::vector<double> tr(r.data_ptr<double>(), r.data_ptr<double>() + r.numel());
    // Scored with that rule, so that the score is comparable with the run's own held-out scores.
    auto m = eval::evaluate(b.heading_deg, b.range_m, th, tr, eval::parse_rule(rule));
    res.score = m.score;
    info["metrics"] = eval::metrics_json(m);
    spdlog::info(
        "predict: the store has labels: dist {:.6f}, ang {:.6f}, score {:.6f} (rule {}, the run's selection rule; "
        "{} / {} rows left out of dist / ang)",
        m.dist, m.ang, m.score, rule, m.skipped_dist, m.skipped_ang);
  }

  Staging stage{fs::path(o.out)};
  std::vector<eval::PredictionRow> rows;
  rows.reserve(b.size());
  auto pi = t.pair_index.contiguous();
  for (size_t i = 0; i < b.size(); ++i)
    rows.push_back(
        {pi.data_ptr<int64_t>()[i], b.heading_deg[i], b.range_m[i], b.heading_spread_deg[i], b.range_std[i]});
  eval::write_predictions_csv(stage.path("predictions.csv"), rows);
  std::vector<std::string> files = {"predictions.csv"}, stale;
  if (test_store) {
    eval::write_result_txt(stage.path("result.txt"), b.heading_deg, b.range_m);
    eval::write_submission_zip(stage.path("submission.zip"), stage.path("result.txt"), b.size());
    files.push_back("result.txt");
    files.push_back("submission.zip");
    res.wrote_result_txt = true;
  } else {
    stale = {"result.txt", "submission.zip"};
  }
  write_file_atomic(stage.path("predict.json"), info.dump(2) + "\n");
  files.push_back("predict.json");
  stage.commit(files, stale);
  spdlog::info("predict: {} pairs ({} self-pairs set to 0 0{}) -> {}{}", res.rows, res.self_pairs,
               o.snap == PredictOptions::Snap::Off ? "" : fmt::format(", {} snapped to a legal frame offset", snapped),
               o.out, test_store ? " (predictions.csv, result.txt, submission.zip)" : " (predictions.csv)");
  if (test_store && res.rows != 2773116 && t.spec.split == "test")
    spdlog::warn("predict: result.txt has {} rows; the PairUAV test set has 2,773,116 (docs/pairuav.md §4)", res.rows);
  return res;
}

}  // namespace airalign::pipeline
