// The controller of `airalign ablate` (pipeline/ablation.h): plans the runs, checks every input before DIR is touched,
// drives align::train and align::run_predict for each row and seed, and writes the table. No algorithm of its own.
#include "airalign/pipeline/ablation.h"

#include <spdlog/spdlog.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <set>

#include "airalign/align/folds.h"
#include "airalign/align/run_folder.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/progress.h"
#include "airalign/eval/pair_table.h"
#include "airalign/eval/plot.h"
#include "airalign/features/store.h"
#include "airalign/io/json.h"
#include "airalign/metric.h"
#include "airalign/pipeline/predict.h"
#include "airalign/pipeline/train.h"

namespace airalign::pipeline {

using namespace align;  // the heads, folds, ensemble and run folder this controller drives

namespace fs = std::filesystem;
using nlohmann::json;

const std::vector<AblationRow>& ablation_rows() {
  // The paper's Table 2 on the PairUAV hidden test split, as docs/method.md §7 lists it (a test checks that the two
  // agree); dist and ang are given for the main row only.
  static const std::vector<AblationRow> rows = {
      {"main", "AirAlign, 5 folds", {}, "defaults", 0.002790, 0.003175, 0.002405},
      {"folds3", "3 folds", {"folds=3"}, "--folds 3", 0.004239, {}, {}},
      {"folds7", "7 folds", {"folds=7"}, "--folds 7", 0.003883, {}, {}},
      {"no_rel_ang", "without L_rel-ang", {"rel_ang_loss=false"}, "--set rel_ang_loss=false", 0.003463, {}, {}},
      {"no_rel_dist", "without L_rel-dist", {"rel_dist_loss=false"}, "--set rel_dist_loss=false", 0.007252, {}, {}},
      {"heading_cam_pts",
       "heading head also fed point features",
       {"heading_input=cam+pts"},
       "--set heading_input=cam+pts",
       0.003946,
       {},
       {}},
      {"translation_no_cam",
       "translation head without camera features",
       {"translation_input=pts"},
       "--set translation_input=pts",
       0.006900,
       {},
       {}},
      {"translation_no_pts",
       "translation head without point features",
       {"translation_input=cam"},
       "--set translation_input=cam",
       0.005090,
       {},
       {}},
  };
  return rows;
}

const std::vector<std::string>& ablation_varied_keys() {
  static const std::vector<std::string> keys = {"folds", "rel_ang_loss", "rel_dist_loss", "heading_input",
                                                "translation_input"};
  return keys;
}

std::string ablation_row_names() {
  std::string s;
  for (const auto& r : ablation_rows()) s += (s.empty() ? "" : ", ") + r.name;
  return s;
}

void AblationOptions::validate() const {
  if (features.empty()) usage_fail("ablate: --features must name a labelled feature store");
  if (out.empty()) usage_fail("ablate: --out must not be empty");
  if (!truth.empty() && test.empty())
    usage_fail("ablate: --truth {} needs --test: the labels are those of the test split's store", truth);
  if (seeds < 1 || seeds > 1000) usage_fail("ablate: --seeds {}: expected 1..1000", seeds);
  if (base.seed > std::numeric_limits<uint64_t>::max() - static_cast<uint64_t>(seeds))
    usage_fail("ablate: --seed {} with --seeds {}: the seeds would overflow", base.seed, seeds);
  for (const auto& name : rows) {
    bool known = false;
    for (const auto& r : ablation_rows()) known |= r.name == name;
    if (!known) usage_fail("ablate: --rows {}: unknown row; the rows are: {}", name, ablation_row_names());
  }
  base.validate("training config");
  const json defaults = TrainConfig{}.to_json(), given = base.to_json();
  for (const auto& k : ablation_varied_keys())
    if (given.at(k) != defaults.at(k))
      usage_fail(
          "ablate: the training config sets {}={}: the rows set this key (the main row uses {}), so the base "
          "config must leave it out",
          k, given.at(k).dump(), defaults.at(k).dump());
}

namespace {

struct PlannedRun {
  const AblationRow* row;
  TrainConfig cfg;
  std::string rel;  // <row>/seed_<S>
};

// The settings `predict` compares between a run's training store and the store it is applied to
// (pipeline/predict.cpp): checked here before anything is trained.
void check_same_features(const features::StoreSpec& a, const std::string& a_dir, const features::StoreSpec& b,
                         const std::string& b_dir) {
  const std::vector<std::tuple<const char*, json, json>> keys = {
      {"f_cam width", a.cam_dim, b.cam_dim},
      {"f_pts width", a.pts_dim, b.pts_dim},
      {"feature_recipe", a.feature_recipe, b.feature_recipe},
      {"recipe", a.recipe_detail, b.recipe_detail},
      {"image_size", json::array({a.image_height, a.image_width}), json::array({b.image_height, b.image_width})},
      {"resize_method", a.resize_method, b.resize_method},
      {"backbone_sha256", a.backbone_sha256, b.backbone_sha256},
      {"backbone_config", a.backbone_config, b.backbone_config},
      {"compute_dtype", a.compute_dtype, b.compute_dtype},
      {"store_dtype", a.store_dtype, b.store_dtype}};
  std::string diff;
  for (const auto& [key, va, vb] : keys)
    if (va != vb)
      diff +=
          fmt::format("{}{} (training store: {}, test store: {})", diff.empty() ? "" : ", ", key, va.dump(), vb.dump());
  if (!diff.empty())
    fail("{}: the test store's features were made with other settings than those of {}: {}; extract both alike", b_dir,
         a_dir, diff);
}

Spread spread(const std::vector<double>& v) {
  Spread s;
  for (double x : v) s.mean += x;
  s.mean /= static_cast<double>(v.size());
  if (v.size() >= 2) {
    double ss = 0;
    for (double x : v) ss += (x - s.mean) * (x - s.mean);
    s.sd = std::sqrt(ss / static_cast<double>(v.size() - 1));
  }
  return s;
}

json opt_json(const std::optional<double>& v) {
  return v ? json(*v) : json(nullptr);
}

std::string fixed(double v) {
  return fmt::format("{:.6f}", v);
}
std::string signed_fixed(double v) {
  return fmt::format("{:+.6f}", v);
}
std::string with_sd(const Spread& s) {
  return s.sd ? fmt::format("{:.6f} ± {:.6f}", s.mean, *s.sd) : fixed(s.mean);
}

// The table's cells of one row, shared by the Markdown and the HTML table.
std::vector<std::string> table_cells(const AblationRowResult& r, const AblationRowResult& main) {
  const bool is_main = r.row.name == "main";
  const double paper_main = ablation_rows().front().paper_score;
  return {r.row.name,
          r.row.switch_text,
          with_sd(r.dist),
          with_sd(r.ang),
          with_sd(r.score),
          is_main ? "—" : signed_fixed(r.delta_score),
          main.score.sd ? fmt::format("±{:.6f}", *main.score.sd) : "—",
          r.above_noise ? (*r.above_noise ? "yes" : "no") : "—",
          fixed(r.row.paper_score),
          is_main ? "—" : signed_fixed(r.row.paper_score - paper_main)};
}

const std::vector<std::string>& table_header() {
  static const std::vector<std::string> h = {"row",     "switch",    "dist",        "ang",         "score",
                                             "Δ score", "main's sd", "above noise", "paper score", "paper Δ"};
  return h;
}

struct TableContext {
  std::string scored_on;  // one sentence
  std::string seeds;      // one sentence
  std::string training;   // one sentence
  size_t runs_done = 0, runs_planned = 0;
};

std::string markdown_table(const std::vector<AblationRowResult>& rows, const TableContext& c) {
  std::string md = "# AirAlign ablation (`airalign ablate`)\n\n";
  if (c.runs_done < c.runs_planned)
    md += fmt::format("**Partial: {} of {} runs done so far** (rerun the same command to go on).\n\n", c.runs_done,
                      c.runs_planned);
  md += c.scored_on + "\n\n" + c.seeds + "\n\n" + c.training + "\n\n";
  const auto& h = table_header();
  for (const auto& x : h) md += "| " + x + " ";
  md += "|\n| --- | --- | ---: | ---: | ---: | ---: | ---: | :-: | ---: | ---: |\n";
  for (const auto& r : rows) {
    auto cells = table_cells(r, rows.front());
    cells[1] = cells[1] == "defaults" ? cells[1] : "`" + cells[1] + "`";
    for (const auto& x : cells) md += "| " + x + " ";
    md += "|\n";
  }
  const auto& paper = ablation_rows().front();
  md += fmt::format(
      "\nThe paper's values are its PairUAV hidden-test results (docs/method.md §7): scores only, and for the main "
      "row dist {:.6f}, ang {:.6f}, score {:.6f}. Compare the deltas, not the levels, when this table was scored "
      "on other data.\n",
      *paper.paper_dist, *paper.paper_ang, paper.paper_score);
  return md;
}

std::string html_report(const std::vector<AblationRowResult>& rows, const TableContext& c) {
  std::string html =
      "<!doctype html><html><head><meta charset=\"utf-8\"><title>airalign ablation</title><style>"
      "body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
      "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}"
      "td:nth-child(-n+2),th:nth-child(-n+2){text-align:left}img{max-width:100%;border:1px solid #ddd}"
      "</style></head><body><h1>AirAlign ablation</h1>\n";
  if (c.runs_done < c.runs_planned)
    html += fmt::format("<p><b>Partial: {} of {} runs done so far.</b></p>\n", c.runs_done, c.runs_planned);
  for (const auto& p : {c.scored_on, c.seeds, c.training}) html += "<p>" + eval::xml_escape(p) + "</p>\n";
  html += "<table><tr>";
  for (const auto& x : table_header()) html += "<th>" + eval::xml_escape(x) + "</th>";
  html += "</tr>\n";
  for (const auto& r : rows) {
    html += "<tr>";
    for (const auto& x : table_cells(r, rows.front())) html += "<td>" + eval::xml_escape(x) + "</td>";
    html += "</tr>\n";
  }
  html +=
      "</table>\n<p>The paper's values are its PairUAV hidden-test results (docs/method.md §7 of the airalign "
      "repository).</p>\n<img src=\"ablation.svg\" alt=\"score per row with its spread over seeds, and the "
      "paper's\">\n</body></html>\n";
  return html;
}

std::string bar_chart(const std::vector<AblationRowResult>& rows, const std::string& scored) {
  eval::BarChart b;
  b.title = "Score per ablation row (lower is better)";
  b.x_label = "row";
  b.y_label = "score";
  eval::BarSeries ours{"airalign, " + scored + " (mean ± sd)", {}, {}}, paper{"paper (PairUAV hidden test)", {}, {}};
  for (const auto& r : rows) {
    b.categories.push_back(r.row.name);
    ours.y.push_back(r.score.mean);
    ours.error.push_back(r.score.sd ? *r.score.sd : NAN);
    paper.y.push_back(r.row.paper_score);
  }
  b.series = {ours, paper};
  return eval::bar_chart_svg(b, {1000, 500});
}

// The finished runs so far, grouped by row in table order: statistics, deltas, JSON and Markdown; writes the files.
AblationResult write_table(const fs::path& out, const std::vector<const AblationRow*>& selected,
                           const std::map<std::string, std::vector<AblationRun>>& done, const TableContext& ctx,
                           json head) {
  AblationResult res;
  for (const auto* row : selected) {
    auto it = done.find(row->name);
    if (it == done.end() || it->second.empty()) continue;
    AblationRowResult r;
    r.row = *row;
    r.runs = it->second;
    std::vector<double> d, a, s;
    for (const auto& run : r.runs) d.push_back(run.dist), a.push_back(run.ang), s.push_back(run.score);
    r.dist = spread(d);
    r.ang = spread(a);
    r.score = spread(s);
    res.rows.push_back(r);
  }
  if (res.rows.empty() || res.rows.front().row.name != "main") return res;  // nothing to set against yet
  const auto& m = res.rows.front();
  for (auto& r : res.rows) {
    r.delta_score = r.score.mean - m.score.mean;
    if (&r != &res.rows.front() && r.score.sd && m.score.sd) {
      r.delta_se = std::sqrt(*r.score.sd * *r.score.sd / static_cast<double>(r.runs.size()) +
                             *m.score.sd * *m.score.sd / static_cast<double>(m.runs.size()));
      r.above_noise = std::abs(r.delta_score) > 2.0 * *r.delta_se;
    }
  }
  json rows = json::array();
  const double paper_main = ablation_rows().front().paper_score;
  for (const auto& r : res.rows) {
    json runs = json::array();
    for (const auto& run : r.runs)
      runs.push_back(
          {{"seed", run.seed}, {"dir", run.dir}, {"dist", run.dist}, {"ang", run.ang}, {"score", run.score}});
    auto sp = [](const Spread& s) { return json{{"mean", s.mean}, {"sd", opt_json(s.sd)}}; };
    rows.push_back({{"name", r.row.name},
                    {"what", r.row.what},
                    {"switch", r.row.switch_text},
                    {"sets", r.row.sets},
                    {"runs", runs},
                    {"dist", sp(r.dist)},
                    {"ang", sp(r.ang)},
                    {"score", sp(r.score)},
                    {"delta_score", r.delta_score},
                    {"delta_se", opt_json(r.delta_se)},
                    {"above_noise", r.above_noise ? json(*r.above_noise) : json(nullptr)},
                    {"paper",
                     {{"score", r.row.paper_score},
                      {"delta", r.row.paper_score - paper_main},
                      {"dist", opt_json(r.row.paper_dist)},
                      {"ang", opt_json(r.row.paper_ang)}}}});
  }
  head["complete"] = ctx.runs_done == ctx.runs_planned;
  head["runs_done"] = ctx.runs_done;
  head["runs_planned"] = ctx.runs_planned;
  head["main_score_sd"] = opt_json(m.score.sd);
  head["rows"] = rows;
  res.json = head;
  res.markdown = markdown_table(res.rows, ctx);
  write_file_atomic(out / "ablation.json", res.json.dump(2) + "\n");
  write_file_atomic(out / "ablation.md", res.markdown);
  write_file_atomic(out / "ablation.html", html_report(res.rows, ctx));
  eval::write_svg(out / "ablation.svg",
                  bar_chart(res.rows, head["scored_on"]["what"] == "test" ? "test split" : "cross-validated"));
  return res;
}

}  // namespace

namespace {

// One training run per selected row and seed, each config checked (and its folds made) before anything is written.
std::vector<PlannedRun> plan_runs(const AblationOptions& o, const std::vector<const AblationRow*>& selected,
                                  const features::FeatureTable& table) {
  std::vector<std::string> scenes;
  for (const auto& r : table.rows) scenes.push_back(r.scene);
  std::vector<PlannedRun> plan;
  for (const auto* row : selected)
    for (int64_t s = 0; s < o.seeds; ++s) {
      PlannedRun p{row, o.base, ""};
      for (const auto& set : row->sets) p.cfg.set(set);
      p.cfg.seed = o.base.seed + static_cast<uint64_t>(s);
      p.cfg.validate("training config of row " + row->name);
      p.rel = fmt::format("{}/seed_{}", row->name, p.cfg.seed);
      try {
        (void)make_scene_folds(scenes, p.cfg.folds, p.cfg.seed);
      } catch (const std::exception& e) {
        fail("{}: row {} cannot be trained on this store: {}", o.features, row->name, e.what());
      }
      plan.push_back(std::move(p));
    }

  return plan;
}

// What the runs are scored on: the test split with its truth, or each run's cross-validated predictions.
struct Scoring {
  std::optional<eval::PairTable> truth;
  json scored_on;
  std::string sentence;
};

Scoring plan_scoring(const AblationOptions& o, const features::FeatureTable& table, eval::Rule rule) {
  Scoring sc;
  auto& truth = sc.truth;
  auto& scored_on = sc.scored_on;
  auto& scored_sentence = sc.sentence;
  if (!o.test.empty()) {
    const auto spec = features::read_manifest(o.test);
    check_same_features(table.spec, o.features, spec, o.test);
    if (!o.truth.empty()) {
      truth = eval::load_pair_table(o.truth);
    } else if (spec.labels) {
      truth = eval::load_pair_table(o.test);
    } else {
      fail(
          "{}: the test store has no labels: give the split's labels with --truth (a result.txt, a "
          "predictions.csv or a labelled store)",
          o.test);
    }
    // Every pair of the test store has its truth and the other way round, as `eval` will require of the predictions.
    eval::PairTable planned;
    planned.path = o.test;
    planned.kind = eval::TableKind::PredictionsCsv;
    for (size_t i = 0; i < spec.pairs.size(); ++i) {
      planned.pair_index.push_back(spec.pairs[i].pair_index);
      planned.heading.push_back(0);
      planned.range.push_back(0);
      planned.line.push_back(i + 1);
    }
    (void)eval::match_pairs(planned, *truth);
    const auto test_abs = fs::absolute(o.test).lexically_normal().string();
    const auto truth_abs = o.truth.empty() ? test_abs : fs::absolute(o.truth).lexically_normal().string();
    scored_on = {{"what", "test"}, {"test", test_abs}, {"truth", truth_abs}, {"rule", eval::rule_name(rule)}};
    scored_sentence = fmt::format(
        "Scored on the test split {} (labels: {}) with the challenge metric, rule `{}`: each run's fold ensemble "
        "through `predict`.",
        test_abs, truth_abs, eval::rule_name(rule));
  } else {
    scored_on = {{"what", "cross_validated"}, {"test", nullptr}, {"truth", nullptr}, {"rule", eval::rule_name(rule)}};
    scored_sentence = fmt::format(
        "No test split given: each run is scored by its cross-validated held-out predictions (RUN/summary.json "
        "\"cv\": every training row predicted by the fold model that did not see it), rule `{}`.",
        eval::rule_name(rule));
  }

  return sc;
}

// DIR: this ablation's (same base config and store: resumed), or new; refused when it holds anything else. Takes
// the folder's lock and writes its identity file.
void open_ablation_dir(const AblationOptions& o, const features::FeatureTable& table, FolderLock& lock) {
  const fs::path out = o.out;
  const json identity = {{"format", kAblationFormat},
                         {"format_version", 1},
                         {"base_config", o.base.identity_json()},
                         {"store_fingerprint", table.spec.fp()}};
  const fs::path id_file = out / kAblationIdentityFile;
  if (fs::exists(out) && !fs::is_directory(out)) fail("{}: exists and is not a folder", out.string());
  if (fs::exists(id_file)) {
    const auto old = io::read_json_file(id_file.string());
    if (old.value("format", "") != kAblationFormat) fail("{}: not an airalign ablation", id_file.string());
    std::string diff;
    const json& ob = old.value("base_config", json::object());
    for (const auto& [k, v] : identity["base_config"].items())
      if (!ob.contains(k) || ob.at(k) != v)
        diff += fmt::format("{}{} (this folder: {}, now: {})", diff.empty() ? "" : ", ", k,
                            ob.contains(k) ? ob.at(k).dump() : "unset", v.dump());
    if (old.value("store_fingerprint", "") != table.spec.fp())
      diff += fmt::format("{}the training store (fingerprint {} here, {} now)", diff.empty() ? "" : ", ",
                          old.value("store_fingerprint", "?"), table.spec.fp());
    if (!diff.empty())
      fail(
          "{}: holds another ablation's rows: {}. Rerun with the same training options and store, or use another "
          "--out",
          out.string(), diff);
    spdlog::info("ablate: resuming {} (same training options and store)", out.string());
  } else if (fs::exists(out) && !fs::is_empty(out)) {
    for (const auto& e : fs::directory_iterator(out))
      if (e.path().filename() != ".lock" && !is_temp_name(e.path().filename().string()))
        fail("{}: the folder is not empty and holds no {}: not an airalign ablation; use another --out", out.string(),
             kAblationIdentityFile);
  }
  fs::create_directories(out);
  lock.acquire(out, fmt::format("{}: another `airalign ablate` is working in this folder (its lock {} is held)",
                                out.string(), (out / ".lock").string()));
  remove_stale_temps(out);
  if (!fs::exists(id_file)) write_file_atomic(id_file, identity.dump(2) + "\n");
}

// The sentences of the table's header: what is scored, the seeds, the training.
TableContext table_context(const AblationOptions& o, size_t runs_planned, const std::string& scored_sentence) {
  std::string seeds_list;
  for (int64_t s = 0; s < o.seeds; ++s) seeds_list += (s ? ", " : "") + std::to_string(o.base.seed + s);
  TableContext ctx;
  ctx.scored_on = scored_sentence;
  ctx.seeds = o.seeds == 1
                  ? fmt::format("One seed per row ({}): no spread; rerun with --seeds N for mean ± sd.", seeds_list)
                  : fmt::format(
                        "{} seeds per row ({}): mean ± sample standard deviation. A delta is above the "
                        "noise when |Δ| > 2 SE, SE = sqrt(sd² / n + sd_main² / n_main).",
                        o.seeds, seeds_list);
  ctx.training = fmt::format(
      "Training, every row alike but for its switch: {} epochs, batch {}, lr {:g}, hidden {}, schedule {}, device "
      "{}{} (every key: ablation.json \"training\").",
      o.base.epochs, o.base.batch, o.base.lr, o.base.heads.hidden, o.base.schedule, o.base.device,
      o.base.fold_batched ? ", fold-batched" : "");
  ctx.runs_planned = runs_planned;
  return ctx;
}

// ablation.json's head: scoring, seeds, the training config and the store.
json table_head(const AblationOptions& o, const features::FeatureTable& table, const json& scored_on) {
  json head = {{"format", "airalign-ablation-table"},
               {"format_version", 1},
               {"scored_on", scored_on},
               {"seeds", json::array()},
               {"training", o.base.to_json()},
               {"store",
                {{"dir", fs::absolute(o.features).lexically_normal().string()},
                 {"fingerprint", table.spec.fp()},
                 {"rows", table.size()}}},
               {"noise_rule",
                "a delta is above the noise when |delta| > 2 SE, SE = sqrt(sd_row^2 / n_row + sd_main^2 / n_main) "
                "(sample standard deviations over seeds; two or more seeds)"}};
  for (int64_t s = 0; s < o.seeds; ++s) head["seeds"].push_back(o.base.seed + static_cast<uint64_t>(s));

  return head;
}

}  // namespace

AblationResult run_ablation(const AblationOptions& o) {
  o.validate();
  const eval::Rule rule = eval::parse_rule(o.base.selection_rule);
  const std::set<std::string> wanted(o.rows.begin(), o.rows.end());
  std::vector<const AblationRow*> selected;
  for (const auto& r : ablation_rows())
    if (wanted.empty() || wanted.count(r.name) || r.name == "main") selected.push_back(&r);
  if (!wanted.empty() && !wanted.count("main"))
    spdlog::info("ablate: the main row runs too: every delta is taken against it");

  // ---- every input checked before DIR is touched ----
  const features::FeatureTable table = features::load_store(o.features);
  if (!table.has_labels())
    fail("{}: the store has no labels (split \"{}\"): an ablation trains on a labelled store", o.features,
         table.spec.split);
  const std::vector<PlannedRun> plan = plan_runs(o, selected, table);
  Scoring scoring = plan_scoring(o, table, rule);
  const auto& truth = scoring.truth;

  const fs::path out = o.out;
  FolderLock lock;  // one ablation per folder (each run folder has its lock too)
  open_ablation_dir(o, table, lock);

  // ---- train and score, row by row ----
  TableContext ctx = table_context(o, plan.size(), scoring.sentence);
  const json head = table_head(o, table, scoring.scored_on);
  int64_t total = 0;
  for (const auto& p : plan) total += train_work(p.cfg, table.size());
  std::map<std::string, std::vector<AblationRun>> done;
  AblationResult res;
  {
    Progress progress("ablate", total, "pairs");
    for (size_t i = 0; i < plan.size(); ++i) {
      const auto& p = plan[i];
      progress.set_label(fmt::format("ablate {}/{} {} seed {}", i + 1, plan.size(), p.row->name, p.cfg.seed));
      spdlog::info("ablate: run {}/{}: row {} ({}), seed {} -> {}", i + 1, plan.size(), p.row->name, p.row->switch_text,
                   p.cfg.seed, (out / p.rel).string());
      const auto summary = train(table, o.features, (out / p.rel).string(), p.cfg, &progress);
      AblationRun run{p.cfg.seed, p.rel, summary.cv_dist, summary.cv_ang, summary.cv_score};
      if (truth) {
        PredictOptions po;
        po.features = o.test;
        po.model = (out / p.rel).string();
        po.out = (out / "predict" / p.rel).string();
        po.device = Device::parse(p.cfg.device);
        po.batch = p.cfg.eval_batch;
        run_predict(po);
        const auto pred = eval::load_pair_table(fs::path(po.out) / "predictions.csv");
        const auto m = eval::match_pairs(pred, *truth);
        const auto met = eval::evaluate(m.pred_heading, m.pred_range, m.true_heading, m.true_range, rule);
        run.dist = met.dist;
        run.ang = met.ang;
        run.score = met.score;
      }
      spdlog::info("ablate: row {} seed {}: dist {:.6f}, ang {:.6f}, score {:.6f}", p.row->name, p.cfg.seed, run.dist,
                   run.ang, run.score);
      done[p.row->name].push_back(run);
      ctx.runs_done = i + 1;
      if (i + 1 == plan.size() || plan[i + 1].row != p.row) res = write_table(out, selected, done, ctx, head);
    }
    progress.finish();
  }
  spdlog::info("ablate: {} runs; table in {}", plan.size(), (out / "ablation.md").string());
  return res;
}

}  // namespace airalign::pipeline
