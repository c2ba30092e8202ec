#include "airalign/pipeline/demo.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/data/synth.h"
#include "airalign/data/synth_approach.h"
#include "airalign/eval/pair_table.h"
#include "airalign/eval/plot.h"
#include "airalign/eval/report.h"
#include "airalign/eval/result_txt.h"
#include "airalign/features/extract.h"
#include "airalign/features/store.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/metric.h"
#include "airalign/pi3/config_resolve.h"
#include "airalign/pi3/model.h"
#include "airalign/pipeline/ablation.h"
#include "airalign/pipeline/aligner.h"
#include "airalign/pipeline/extract.h"
#include "airalign/pipeline/follow.h"
#include "airalign/pipeline/pi3_tools.h"
#include "airalign/pipeline/predict.h"
#include "airalign/pipeline/train.h"

namespace airalign::pipeline {

namespace fs = std::filesystem;
using io::json;

void DemoOptions::validate() const {
  if (out.empty()) usage_fail("demo: --out must not be empty");
  for (auto [v, name] : {std::pair{train_scenes, "--train-scenes"}, std::pair{test_scenes, "--test-scenes"},
                         std::pair{frames, "--frames"}, std::pair{synth_size, "--synth-size"}})
    if (v < 0) usage_fail("demo: {} {}: must be >= 0 (0: the preset's)", name, v);
  // A multiple of the backbone's patch size too: checked once the backbone is known (make_backbone).
  if (image_size < 0 || image_size > io::kMaxImageSide)
    usage_fail("demo: --image-size {}: must be 0 (the preset's) to {}", image_size, io::kMaxImageSide);
  if (epochs < 0) usage_fail("demo: --epochs {}: must be >= 0 (0: the preset's)", epochs);
  if (ablate_seeds < 1 || ablate_seeds > 1000) usage_fail("demo: --ablate-seeds {}: expected 1..1000", ablate_seeds);
  if (ablate_seeds != 1 && !ablate) usage_fail("demo: --ablate-seeds {} needs --ablate", ablate_seeds);
}

namespace {

struct Preset {
  int train_scenes, test_scenes, frames, synth_size;
  int64_t image_size, epochs, hidden, batch;
};

// Sized for the 2-core machines this project is built on, build included: full within 10 min of a fresh clone
// (the README gives the figures), quick < 1 min once built (the test suite runs quick).
Preset preset(bool quick) {
  if (quick) return {8, 2, 10, 128, 112, 60, 256, 256};
  return {16, 4, 14, 256, 224, 120, 256, 512};
}

double demo_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

json demo_metric_json(const eval::Metrics& m) {
  return {{"dist", m.dist}, {"ang", m.ang}, {"score", m.score}};
}

// What the demo's steps make and the later steps use.
struct Demo {
  explicit Demo(const DemoOptions& options) : o(options) {}
  const DemoOptions& o;
  Preset p;
  fs::path out;
  json timings = json::object();
  data::SynthOptions so;
  data::SynthResult synth;
  std::string weights, backbone_note, run_dir;
  align::TrainConfig tc;
  align::TrainSummary ts;
  fs::path result_txt, truth_txt, baseline_txt;
  json align_example;
  double mean_h = 0, mean_r = 0;  // the baseline: the training mean
  eval::ResultRows truth_rows;
  eval::Metrics ens, base;
  // the approach flight
  fs::path flight_input;
  int64_t flight_frames = 0;
  FollowSummary followed;
  std::vector<double> fh, fr, th, tr, fx;
  eval::Metrics flight_m, flight_base;
  std::string ablation_md;
};

// The preset with the options' overrides.
Preset demo_preset(const DemoOptions& o) {
  Preset p = preset(o.quick);
  if (o.train_scenes) p.train_scenes = o.train_scenes;
  if (o.test_scenes) p.test_scenes = o.test_scenes;
  if (o.frames) p.frames = o.frames;
  if (o.synth_size) p.synth_size = o.synth_size;
  if (o.image_size) p.image_size = o.image_size;
  if (o.epochs) p.epochs = o.epochs;
  return p;
}

// 1. synthetic PairUAV-style data
void make_data(Demo& d) {
  const auto& o = d.o;
  const auto& p = d.p;
  auto& so = d.so;
  const auto t0 = std::chrono::steady_clock::now();
  so.out_dir = d.out / "data";
  so.train_scenes = p.train_scenes;
  so.test_scenes = p.test_scenes;
  so.frames = p.frames;
  so.image_size = p.synth_size;
  so.seed = o.seed;
  d.synth = data::generate_synth(so);
  d.timings["synth_s"] = demo_since(t0);
  spdlog::info(
      "demo: [1/6] synthesised {} train + {} test scenes x {} frames at {} px ({} train pairs, {} test pairs) "
      "in {:.1f}s",
      p.train_scenes, p.test_scenes, p.frames, p.synth_size, d.synth.train_pairs, d.synth.test_pairs, demo_since(t0));
}

// 2. the backbone: the given checkpoint, or a small π³ with seeded random weights (made once, reused by a rerun)
void make_backbone(Demo& d) {
  const auto& o = d.o;
  const auto& out = d.out;
  auto& weights = d.weights;
  auto& backbone_note = d.backbone_note;
  weights = o.weights;
  if (weights.empty()) {
    weights = (out / "pi3-small-random.safetensors").string();
    auto cfg = pi3::Pi3Config::small();
    if (fs::exists(weights)) {
      // A rerun reuses the backbone it made, which must be the one this --seed makes.
      auto f = io::SafetensorsFile::open(weights);
      auto it = f->metadata().find("airalign_random_seed");
      if (it == f->metadata().end() || it->second != std::to_string(o.seed))
        fail(
            "{}: made with random seed {}, not --seed {}: remove it (or the whole {}) or pass the seed it was made "
            "with",
            weights, it == f->metadata().end() ? "(none recorded)" : it->second, o.seed, out.string());
    } else {
      make_random_weights(cfg, o.seed, weights);
    }
    backbone_note = fmt::format(
        "NO CHECKPOINT GIVEN: a small pi3 of the real architecture (same modules, keys and code path; encoder dim 64, "
        "decoder 4 blocks) with SEEDED RANDOM WEIGHTS ({}), not the trained pi3. Its features carry image "
        "statistics but no learned geometry, so expect scores far from the paper's. Pass --weights model.safetensors "
        "(the official pi3 checkpoint) for the real method.",
        weights);
  } else {
    backbone_note = "pi3 checkpoint: " + weights;
  }
  // The input size (the preset's unless --image-size) must fit the backbone's patch: said before extraction, with
  // where the size came from (a patch-10 checkpoint met the preset's 112 deep in extraction).
  const int64_t patch = o.weights.empty()
                            ? pi3::Pi3Config::small().patch_size
                            : pi3::resolve_config(o.config, *io::SafetensorsFile::open(weights)).config.patch_size;
  if (d.p.image_size % patch != 0)
    usage_fail(
        "demo: the pi3 input size {} ({}) is not a multiple of the patch size {} of {}: pass --image-size N, N "
        "a multiple of {}",
        d.p.image_size, o.image_size ? "--image-size" : "the preset's", patch, weights, patch);
  spdlog::warn("demo: [2/6] {}", backbone_note);
}

// 3. features of both splits
void extract_features(Demo& d) {
  const auto& o = d.o;
  const auto& p = d.p;
  const auto& out = d.out;
  const auto& so = d.so;
  const auto& weights = d.weights;
  const auto t0 = std::chrono::steady_clock::now();
  for (const auto split : {data::Split::Train, data::Split::Test}) {
    pipeline::ExtractOptions e;
    e.data_root = so.out_dir.string();
    e.split = split;
    e.weights = weights;
    e.config = o.config;
    e.out = (out / "features" / data::split_name(split)).string();
    e.image_size = p.image_size;
    e.device = o.device;
    e.dtype = o.dtype;
    e.batch = 8;
    e.shard = std::make_pair(0, 1);
    auto s = pipeline::run_extract(e);
    spdlog::info("demo: [3/6] {} features: {} pairs written ({} decoder runs, {} encoder images) at {:.1f} pairs/s{}",
                 data::split_name(split), s.pairs_written, s.decoder_runs, s.encoder_images, s.pairs_per_second,
                 s.shards_already ? fmt::format("; {} shard(s) were already complete", s.shards_already) : "");
  }
  d.timings["extract_s"] = demo_since(t0);
}

// 4. train the K folds
void train_heads(Demo& d) {
  const auto& o = d.o;
  const auto& p = d.p;
  const auto& out = d.out;
  auto& tc = d.tc;
  const auto t0 = std::chrono::steady_clock::now();
  tc.epochs = p.epochs;
  tc.heads.hidden = p.hidden;
  tc.batch = p.batch;
  tc.seed = o.seed;
  tc.device = o.device.str();
  d.run_dir = (out / "run").string();
  d.ts = pipeline::train_from_store((out / "features" / "train").string(), d.run_dir, tc);
  d.timings["train_s"] = demo_since(t0);
  spdlog::info("demo: [4/6] trained {} folds x {} epochs in {:.1f}s; cross-validated score {:.6f}", d.ts.folds.size(),
               p.epochs, demo_since(t0), d.ts.cv_score);
}

// 5. predict the test split
void predict_test(Demo& d) {
  const auto& o = d.o;
  const auto& out = d.out;
  const auto& run_dir = d.run_dir;
  const auto t0 = std::chrono::steady_clock::now();
  pipeline::PredictOptions po;
  po.features = (out / "features" / "test").string();
  po.model = run_dir;
  po.out = (out / "predict").string();
  po.device = o.device;
  pipeline::run_predict(po);
  d.result_txt = out / "predict" / "result.txt";
  d.truth_txt = d.synth.test_truth;
  d.timings["predict_s"] = demo_since(t0);
}

// The on-board path: one test pair through the library entry point that `airalign align` uses.
void align_one_pair(Demo& d) {
  const auto& o = d.o;
  const auto& out = d.out;
  const auto& so = d.so;
  const auto& weights = d.weights;
  const auto& run_dir = d.run_dir;
  auto& align_example = d.align_example;
  auto rows = features::read_pairs_tsv((out / "features" / "test" / "pairs.tsv").string());
  auto it = std::find_if(rows.begin(), rows.end(), [](const auto& r) { return !r.is_self(); });
  if (it != rows.end()) {
    pipeline::AlignerOptions ao;
    ao.weights = weights;
    ao.config = o.config;
    ao.model = run_dir;
    ao.device = o.device;
    auto aligner = pipeline::Aligner::load(ao);
    auto r = aligner.align((so.out_dir / it->image_a).string(), (so.out_dir / it->image_b).string());
    align_example = {{"source", it->image_a},
                     {"target", it->image_b},
                     {"heading_deg", r.prediction.heading_deg},
                     {"range_m", r.prediction.range_m},
                     {"heading_spread_deg", r.prediction.heading_spread_deg},
                     {"range_std", r.prediction.range_std},
                     {"timings", r.timings}};
    spdlog::info("demo: align {} -> {}: heading {:+.2f} deg (spread {:.2f}), range {:+.2f} m (std {:.2f}) in {:.0f} ms",
                 it->image_a, it->image_b, r.prediction.heading_deg, r.prediction.heading_spread_deg,
                 r.prediction.range_m, r.prediction.range_std,
                 r.timings["decode_resize_ms"].get<double>() + r.timings["encoder_ms"].get<double>() +
                     r.timings["decoder_features_ms"].get<double>() + r.timings["heads_ms"].get<double>());
  }
}

// The baseline: the training mean (circular mean of the headings, arithmetic mean of the ranges), every test row.
void write_baseline(Demo& d) {
  const auto& out = d.out;
  const auto& truth_txt = d.truth_txt;
  auto train_table = eval::load_pair_table(out / "features" / "train");
  double sx = 0, sy = 0, sr = 0;
  for (size_t i = 0; i < train_table.size(); ++i) {
    sx += std::cos(train_table.heading[i] * M_PI / 180.0);
    sy += std::sin(train_table.heading[i] * M_PI / 180.0);
    sr += train_table.range[i];
  }
  d.mean_h = std::atan2(sy, sx) * 180.0 / M_PI;
  d.mean_r = sr / static_cast<double>(train_table.size());
  d.truth_rows = eval::read_result_txt(truth_txt);
  d.baseline_txt = out / "baseline" / "result.txt";
  fs::create_directories(d.baseline_txt.parent_path());
  eval::write_result_txt(d.baseline_txt, std::vector<double>(d.truth_rows.size(), d.mean_h),
                         std::vector<double>(d.truth_rows.size(), d.mean_r));
}

// The on-board loop over a flight: an approach around the first test scene, from orbit frame 1 to the last, as a
// video (frames where the build has no video I/O), followed against its goal image with `follow`'s library loop.
void follow_approach(Demo& d) {
  const auto& o = d.o;
  const auto& p = d.p;
  const auto& out = d.out;
  const auto& weights = d.weights;
  const auto& run_dir = d.run_dir;
  auto &fh = d.fh, &fr = d.fr, &th = d.th, &tr = d.tr, &fx = d.fx;
  const auto t0 = std::chrono::steady_clock::now();
  data::ApproachOptions ap;
  ap.out_dir = out / "approach";
  ap.seed = o.seed;
  ap.split = "test";
  ap.scene = 0;
  ap.start_frame = 1;
  ap.goal_frame = p.frames;
  ap.frames = o.quick ? 20 : 40;
  ap.image_size = p.synth_size;
  const auto flight = data::generate_approach(ap);
  pipeline::FollowOptions fo;
  fo.aligner.weights = weights;
  fo.aligner.config = o.config;
  fo.aligner.model = run_dir;
  fo.aligner.device = o.device;
  fo.target = flight.goal.string();
  fo.input = flight.video.empty() ? flight.frames_dir.string() : flight.video.string();
  std::istringstream no_stdin;
  std::ostringstream follow_lines;
  const std::atomic<bool> no_stop{false};
  d.followed = pipeline::run_follow(fo, no_stdin, follow_lines, no_stop);
  d.flight_input = fo.input;
  d.flight_frames = ap.frames;
  write_file_atomic(out / "approach" / "follow.jsonl", follow_lines.str());
  {
    std::istringstream in(follow_lines.str());
    for (std::string line; std::getline(in, line);) {
      const auto j = io::parse_json_strict(line, "follow output");
      if (j.contains("summary")) continue;
      const auto& truth = flight.frames.at(j.at("frame").get<size_t>());
      fx.push_back(truth.index);
      fh.push_back(j.at("heading_deg").get<double>());
      fr.push_back(j.at("range_m").get<double>());
      th.push_back(truth.heading);
      tr.push_back(truth.range);
    }
  }
  d.flight_m = eval::evaluate(fh, fr, th, tr, eval::Rule::Default);
  d.flight_base = eval::evaluate(std::vector<double>(th.size(), d.mean_h), std::vector<double>(tr.size(), d.mean_r), th,
                                 tr, eval::Rule::Default);
  d.timings["approach_s"] = demo_since(t0);
  spdlog::info("demo: approach flight: {} frames followed ({:.1f} ms median per frame), score {:.6f} (baseline {:.6f})",
               d.followed.frames, d.followed.median_ms, d.flight_m.score, d.flight_base.score);
}

// Optional: the paper's ablation rows on the same stores, scored on the test split (docs/ablation.md).
void run_demo_ablation(Demo& d) {
  const auto& o = d.o;
  const auto& out = d.out;
  const auto& truth_txt = d.truth_txt;
  const auto& tc = d.tc;
  const auto t0 = std::chrono::steady_clock::now();
  pipeline::AblationOptions ab;
  ab.features = (out / "features" / "train").string();
  ab.test = (out / "features" / "test").string();
  ab.truth = truth_txt.string();
  ab.out = (out / "ablation").string();
  ab.seeds = o.ablate_seeds;
  ab.base = tc;
  d.ablation_md = pipeline::run_ablation(ab).markdown;
  d.timings["ablate_s"] = demo_since(t0);
  spdlog::info("demo: ablation of {} rows x {} seed(s) in {:.1f}s: {}", pipeline::ablation_rows().size(),
               o.ablate_seeds, demo_since(t0), (out / "ablation" / "ablation.md").string());
}

// The report's plots: curves (written by train), error plots, the approach flight.
void write_plots(Demo& d) {
  const auto& out = d.out;
  const auto& truth_rows = d.truth_rows;
  const auto &fh = d.fh, &fr = d.fr, &th = d.th, &tr = d.tr, &fx = d.fx;
  const double mean_h = d.mean_h, mean_r = d.mean_r;
  auto pred_rows = eval::read_result_txt(d.result_txt);
  std::vector<double> herr, rerr;
  for (size_t i = 0; i < pred_rows.size(); ++i) {
    const double dh = std::fmod(pred_rows.heading[i] - truth_rows.heading[i] + 540.0, 360.0) - 180.0;
    herr.push_back(dh);
    rerr.push_back(pred_rows.range[i] - truth_rows.range[i]);
  }
  fs::create_directories(out / "report");
  eval::write_svg(out / "report" / "range_scatter.svg",
                  eval::scatter_svg({"Test range: predicted vs true", "true range (m)", "predicted range (m)",
                                     truth_rows.range, pred_rows.range, true, 20000}));
  eval::write_svg(out / "report" / "heading_scatter.svg",
                  eval::scatter_svg({"Test heading: predicted vs true", "true heading (deg)", "predicted heading (deg)",
                                     truth_rows.heading, pred_rows.heading, true, 20000}));
  eval::write_svg(out / "report" / "heading_error_hist.svg",
                  eval::histogram_svg({"Test heading error (pred - true, wrapped)", "degrees", "pairs", herr, 60, {}}));
  eval::write_svg(out / "report" / "range_error_hist.svg",
                  eval::histogram_svg({"Test range error (pred - true)", "metres", "pairs", rerr, 60, {}}));
  {
    eval::LinePlot ph{
        "Approach flight: heading to the goal, predicted by follow and true",
        "frame",
        "heading (deg)",
        fx,
        {{"true", th}, {"follow", fh}, {"baseline (training mean)", std::vector<double>(fx.size(), mean_h)}}};
    eval::write_svg(out / "report" / "approach_heading.svg", eval::line_plot_svg(ph));
    eval::LinePlot pr{
        "Approach flight: range to the goal, predicted by follow and true",
        "frame",
        "range (m)",
        fx,
        {{"true", tr}, {"follow", fr}, {"baseline (training mean)", std::vector<double>(fx.size(), mean_r)}}};
    eval::write_svg(out / "report" / "approach_range.svg", eval::line_plot_svg(pr));
  }
  if (fs::exists(fs::path(d.run_dir) / "curves.svg"))
    fs::copy_file(fs::path(d.run_dir) / "curves.svg", out / "report" / "curves.svg",
                  fs::copy_options::overwrite_existing);
}

// The score table printed at the end and shown in the report.
std::string score_table(const Demo& d) {
  const auto& ts = d.ts;
  const auto &ens = d.ens, &base = d.base, &flight_m = d.flight_m, &flight_base = d.flight_base;
  std::string table;
  table += fmt::format("{:<26} {:>10} {:>10} {:>10}\n", "", "dist", "ang", "score");
  for (const auto& f : ts.folds)
    table +=
        fmt::format("{:<26} {:>10} {:>10} {:>10.6f}\n", fmt::format("fold {} (best epoch {})", f.fold, f.best_epoch),
                    fmt::format("{:.6f}", f.dist), fmt::format("{:.6f}", f.ang), f.score);
  table += fmt::format("{:<26} {:>10.6f} {:>10.6f} {:>10.6f}\n", "cross-validated (train)", ts.cv_dist, ts.cv_ang,
                       ts.cv_score);
  table += fmt::format("{:<26} {:>10.6f} {:>10.6f} {:>10.6f}\n", "ENSEMBLE, test split", ens.dist, ens.ang, ens.score);
  table += fmt::format("{:<26} {:>10.6f} {:>10.6f} {:>10.6f}\n", "baseline (training mean)", base.dist, base.ang,
                       base.score);
  table += fmt::format("{:<26} {:>10.6f} {:>10.6f} {:>10.6f}\n", "approach flight (follow)", flight_m.dist,
                       flight_m.ang, flight_m.score);
  table += fmt::format("{:<26} {:>10.6f} {:>10.6f} {:>10.6f}\n", "  its baseline", flight_base.dist, flight_base.ang,
                       flight_base.score);
  return table;
}

// OUT/summary.json.
json demo_summary(const Demo& d) {
  const auto& o = d.o;
  const auto& p = d.p;
  const auto& out = d.out;
  const auto& ts = d.ts;
  const auto& tc = d.tc;
  const auto &ens = d.ens, &base = d.base, &flight_m = d.flight_m, &flight_base = d.flight_base;
  const auto& followed = d.followed;
  const double mean_h = d.mean_h, mean_r = d.mean_r;
  json summary = {
      {"ensemble", demo_metric_json(ens)},
      {"baseline", demo_metric_json(base)},
      {"baseline_prediction", {{"heading", mean_h}, {"range", mean_r}}},
      {"folds", json::array()},
      {"cross_validated", {{"dist", ts.cv_dist}, {"ang", ts.cv_ang}, {"score", ts.cv_score}}},
      {"result_txt", fs::relative(d.result_txt, out).string()},
      {"truth_txt", fs::relative(d.truth_txt, out).string()},
      {"baseline_txt", fs::relative(d.baseline_txt, out).string()},
      {"rows", ens.rows},
      {"skipped_dist", ens.skipped_dist},
      {"skipped_ang", ens.skipped_ang},
      {"backbone", {{"weights", d.weights}, {"random", o.weights.empty()}, {"note", d.backbone_note}}},
      {"settings",
       {{"quick", o.quick},
        {"train_scenes", p.train_scenes},
        {"test_scenes", p.test_scenes},
        {"frames", p.frames},
        {"synth_image_size", p.synth_size},
        {"pi3_image_size", p.image_size},
        {"epochs", p.epochs},
        {"hidden", p.hidden},
        {"batch", p.batch},
        {"folds", tc.folds},
        {"seed", o.seed},
        {"device", o.device.str()},
        {"dtype", to_string(o.dtype)},
        {"ablate", o.ablate}}},
      {"beats_baseline", ens.score < base.score},
      {"align_example", d.align_example},
      {"approach",
       {{"dir", "approach"},
        {"input", fs::relative(d.flight_input, out).string()},
        {"frames", followed.frames},
        {"dropped", followed.dropped},
        {"latency_ms", {{"median", followed.median_ms}, {"p95", followed.p95_ms}}},
        {"follow", demo_metric_json(flight_m)},
        {"baseline", demo_metric_json(flight_base)},
        {"beats_baseline", flight_m.score < flight_base.score},
        {"plots", {"report/approach_heading.svg", "report/approach_range.svg"}}}},
      {"report", "report/index.html"},
      {"ablation", o.ablate ? json{{"dir", "ablation"},
                                   {"table", "ablation/ablation.md"},
                                   {"json", "ablation/ablation.json"},
                                   {"seeds", o.ablate_seeds}}
                            : json(nullptr)},
  };
  for (const auto& f : ts.folds)
    summary["folds"].push_back({{"fold", f.fold},
                                {"best_epoch", f.best_epoch},
                                {"score", f.score},
                                {"dist", f.dist},
                                {"ang", f.ang},
                                {"scenes", f.scenes}});
  return summary;
}

// OUT/report/index.html.
std::string report_html(const Demo& d, const std::string& table, const json& summary) {
  const auto& o = d.o;
  const auto& p = d.p;
  const auto& tc = d.tc;
  const auto& backbone_note = d.backbone_note;
  const auto &result_txt = d.result_txt, &truth_txt = d.truth_txt;
  std::string html =
      "<!doctype html><html><head><meta charset=\"utf-8\"><title>airalign demo</title><style>"
      "body{font-family:sans-serif;max-width:1000px;margin:2em auto;line-height:1.4}"
      "pre{background:#f4f4f4;padding:1em}img{max-width:100%;border:1px solid #ddd;margin:.5em 0}"
      "</style></head><body><h1>airalign demo</h1>\n";
  html +=
      "<p>AirAlign end to end on synthetic PairUAV-style orbit scenes: features from pi3, heading and translation "
      "heads trained on " +
      std::to_string(tc.folds) +
      " scene-disjoint folds, the ensemble scored on the test "
      "split with the challenge metric (default rule), against a trivial baseline.</p>\n";
  html += "<p><b>Backbone.</b> " + eval::xml_escape(backbone_note) + "</p>\n";
  html += "<h2>Scores</h2><pre>" + eval::xml_escape(table) + "</pre>\n";
  html += "<p>Recompute: <code>airalign eval --pred " + eval::xml_escape(result_txt.string()) + " --truth " +
          eval::xml_escape(truth_txt.string()) + "</code></p>\n";
  html += "<h2>Training curves</h2><img src=\"curves.svg\" alt=\"held-out score per epoch\">\n";
  html +=
      "<h2>Test errors</h2><img src=\"range_scatter.svg\"><img src=\"heading_scatter.svg\">"
      "<img src=\"heading_error_hist.svg\"><img src=\"range_error_hist.svg\">\n";
  html +=
      "<h2>Approach flight</h2><p>An approach around the first test scene from orbit frame 1 to the goal "
      "(frame " +
      std::to_string(p.frames) + "), " + std::to_string(d.flight_frames) +
      " frames, followed with <code>airalign follow</code>'s loop against the goal image.</p>"
      "<img src=\"approach_heading.svg\"><img src=\"approach_range.svg\">\n";
  if (o.ablate)
    html +=
        "<h2>Ablation</h2><p>The paper's ablation rows trained on the same features and scored on the test "
        "split: <a href=\"../ablation/ablation.html\">ablation/ablation.html</a>.</p>\n";
  html += "<h2>Settings</h2><pre>" + eval::xml_escape(summary["settings"].dump(2)) + "</pre>\n";
  html += "<h2>Timings (s)</h2><pre>" + eval::xml_escape(d.timings.dump(2)) + "</pre></body></html>\n";
  return html;
}

}  // namespace

void run_demo(const DemoOptions& o) {
  const auto t_all = std::chrono::steady_clock::now();
  Demo d(o);
  d.p = demo_preset(o);
  d.out = fs::absolute(o.out);
  // Flags that can fail are checked before anything is made.
  o.validate();
  parse_device(o.device);
  if (!o.weights.empty()) {
    // A checkpoint whose config cannot be known is refused before anything is made (docs/pi3.md §9).
    auto f = io::SafetensorsFile::open(o.weights);
    pi3::resolve_config(o.config, *f);
  }
  fs::create_directories(d.out);

  make_data(d);
  make_backbone(d);
  extract_features(d);
  train_heads(d);
  predict_test(d);
  align_one_pair(d);
  write_baseline(d);
  // 6. score the files as written, exactly as `airalign eval` does (its own function), default rule
  d.ens = eval::score_files(d.result_txt, d.truth_txt, eval::Rule::Default).metrics;
  d.base = eval::score_files(d.baseline_txt, d.truth_txt, eval::Rule::Default).metrics;
  follow_approach(d);
  if (o.ablate) run_demo_ablation(d);
  write_plots(d);

  const std::string table = score_table(d);
  json summary = demo_summary(d);
  d.timings["total_s"] = demo_since(t_all);
  summary["timings"] = d.timings;
  const fs::path& out = d.out;
  const std::string& weights = d.weights;
  const auto &ens = d.ens, &base = d.base;
  const std::string& ablation_md = d.ablation_md;
  const fs::path& result_txt = d.result_txt;
  const fs::path& truth_txt = d.truth_txt;
  write_file_atomic(out / "report" / "index.html", report_html(d, table, summary));
  write_file_atomic(out / "summary.json", summary.dump(2) + "\n");

  std::cout << "\nairalign demo: "
            << (o.weights.empty() ? "small pi3 with RANDOM weights (no checkpoint given)" : "pi3 checkpoint " + weights)
            << "\n\n"
            << table << "\n"
            << (ens.score < base.score ? "The ensemble beats the baseline" : "The ensemble does NOT beat the baseline")
            << fmt::format(" ({:.6f} vs {:.6f}; lower is better).\n", ens.score, base.score)
            << "Predictions: " << result_txt.string() << "\nTruth:       " << truth_txt.string()
            << "\nReport:      " << (out / "report" / "index.html").string()
            << "\nSummary:     " << (out / "summary.json").string()
            << (o.ablate ? "\nAblation:    " + (out / "ablation" / "ablation.md").string() + "\n\n" + ablation_md : "")
            << fmt::format("\nTook {:.0f}s.\n", demo_since(t_all));
}

}  // namespace airalign::pipeline
