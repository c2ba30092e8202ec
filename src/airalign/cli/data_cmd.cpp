// airalign data check | index: the PairUAV tree (docs/pairuav.md §2-§5) and its index cache.
#include <spdlog/spdlog.h>

#include <iostream>
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/data/check.h"
#include "airalign/data/pairuav.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"

namespace airalign::cli {
namespace {

using data::Split;

// "both" = the splits whose label folder exists (at least one must); "train" / "test" = that one, required.
std::vector<Split> splits_of(const std::string& root, const std::string& which) {
  if (which == "train") return {Split::Train};
  if (which == "test") return {Split::Test};
  if (which != "both") usage_fail("--split must be train, test or both, got \"{}\"", which);
  std::vector<Split> v;
  for (Split s : {Split::Train, Split::Test})
    if (fs::is_directory(fs::path(root) / data::split_name(s))) v.push_back(s);
  if (v.empty()) fail("{}: neither train/ nor test/ found (is this the PairUAV root?)", root);
  return v;
}

// File names need not be UTF-8; JSON output must be (nlohmann throws otherwise): bad bytes become U+FFFD.
std::string dump(const io::json& j) {
  return j.dump(1, ' ', false, io::json::error_handler_t::replace);
}

const char* severity_name(const data::Problem& p) {
  return p.is_error() ? "error" : "warning";
}

// ---- data check ---------------------------------------------------------------------------------------------------

void setup_check(CLI::App* group) {
  auto* c = group->add_subcommand(
      "check", "Check a PairUAV tree: label files, images, the closed form of the labels, missing/duplicate pairs");
  struct Args {
    std::string root, split = "both";
    bool json = false, decode = false, no_cache = false;
    int frames = data::kDefaultFrames, threads = 0;
    int64_t max_problems = 200;
  };
  auto a = std::make_shared<Args>();
  c->add_option("ROOT", a->root, "the PairUAV root (holds train/, train_tour/, test/, test_tour/)")->required();
  c->add_option("--split", a->split, "train | test | both (both: the splits present)")->capture_default_str();
  c->add_flag("--json", a->json, "print one JSON object on stdout");
  c->add_flag("--decode", a->decode, "also read every image's header (OpenCV)");
  c->add_flag("--no-cache", a->no_cache, "read every label file again (neither read nor write the index cache)");
  c->add_option("--frames", a->frames, "frames per scene for the closed form")->capture_default_str();
  add_threads_flag(c, a->threads);
  c->add_option("--max-problems", a->max_problems, "problems listed per split (all are counted)")
      ->capture_default_str();
  c->callback([a] {
    if (a->frames < 1) usage_fail("--frames must be at least 1");
    if (a->max_problems < 0) usage_fail("--max-problems must be >= 0");
    data::CheckOptions opts;
    opts.frames = a->frames;
    opts.index.cache = a->no_cache ? data::CacheMode::Off : data::CacheMode::Auto;
    opts.index.threads = a->threads;
    if (a->decode) {
      if (!io::image_support_built())
        spdlog::warn("data check --decode: built without OpenCV, this airalign decodes binary PNM images only");
      opts.decode = [](const std::string& path) { io::probe_image(path); };
    }
    int64_t errors = 0, warnings = 0;
    io::json out = {{"root", a->root}, {"splits", io::json::array()}};
    for (Split s : splits_of(a->root, a->split)) {
      auto rep = data::check_split(a->root, s, opts);
      errors += rep.errors();
      warnings += rep.warnings();
      const auto name = data::split_name(s);
      if (a->json) {
        io::json problems = io::json::array();
        for (size_t i = 0; i < rep.problems.size() && static_cast<int64_t>(i) < a->max_problems; ++i) {
          const auto& p = rep.problems[i];
          problems.push_back(
              {{"severity", severity_name(p)}, {"code", p.code}, {"file", p.file}, {"message", p.message}});
        }
        out["splits"].push_back({{"split", name},
                                 {"scenes", rep.scenes},
                                 {"images", rep.images},
                                 {"pairs", rep.pairs},
                                 {"labelled", rep.labelled},
                                 {"errors", rep.errors()},
                                 {"warnings", rep.warnings()},
                                 {"counts", rep.counts()},
                                 {"problems", problems},
                                 {"problems_listed", problems.size()}});
        continue;
      }
      std::cout << fmt::format("{}: {} scenes, {} images, {} pairs ({} labelled): {} errors, {} warnings\n", name,
                               rep.scenes, rep.images, rep.pairs, rep.labelled, rep.errors(), rep.warnings());
      for (const auto& [code, count] : rep.counts()) std::cout << fmt::format("  {:<20} {}\n", code, count);
      int64_t shown = 0;
      for (const auto& p : rep.problems) {
        if (shown++ >= a->max_problems) break;
        std::cout << fmt::format("  {}: {}\n", severity_name(p), p.message);
      }
      if (static_cast<int64_t>(rep.problems.size()) > a->max_problems)
        std::cout << fmt::format("  ... {} more (--max-problems)\n",
                                 static_cast<int64_t>(rep.problems.size()) - a->max_problems);
    }
    out["errors"] = errors;
    out["warnings"] = warnings;
    out["ok"] = errors == 0;
    if (a->json)
      std::cout << dump(out) << "\n";
    else
      std::cout << fmt::format("data check: {} errors, {} warnings\n", errors, warnings);
    std::cout.flush();
    if (errors > 0) fail("data check: {} error(s) in {}", errors, a->root);
  });
}

// ---- data index ---------------------------------------------------------------------------------------------------

void setup_index(CLI::App* group) {
  auto* c = group->add_subcommand("index", "Build or refresh the index cache of a PairUAV tree and print its counts");
  struct Args {
    std::string root, split = "both", cache_dir, subsample = "uniform", pairs_tsv;
    std::vector<std::string> scenes;
    int64_t pairs_per_scene = 0;
    uint64_t seed = 0;
    int threads = 0;
    bool refresh = false, no_cache = false, json = false;
  };
  auto a = std::make_shared<Args>();
  c->add_option("ROOT", a->root, "the PairUAV root")->required();
  c->add_option("--split", a->split, "train | test | both (both: the splits present)")->capture_default_str();
  c->add_flag("--refresh", a->refresh, "ignore the existing cache: read every label file and write a new cache");
  c->add_flag("--no-cache", a->no_cache, "neither read nor write the cache");
  c->add_option("--cache-dir", a->cache_dir,
                "keep the cache here instead of ROOT (default: ROOT, else "
                "$XDG_CACHE_HOME/airalign when ROOT is read-only)");
  c->add_option("--scenes", a->scenes, "keep only these scene folders")->delimiter(',');
  c->add_option("--pairs-per-scene", a->pairs_per_scene, "subsample K pairs per scene (0: all)");
  c->add_option("--subsample", a->subsample, "uniform | balanced (over the frame offset D)")->capture_default_str();
  c->add_option("--seed", a->seed, "subsampling seed")->capture_default_str();
  add_threads_flag(c, a->threads);
  c->add_option("--pairs-tsv", a->pairs_tsv, "write the (selected) pairs as TSV (one split only)");
  c->add_flag("--json", a->json, "print one JSON object on stdout");
  c->callback([a] {
    if (a->refresh && a->no_cache) usage_fail("--refresh and --no-cache exclude each other");
    if (a->pairs_per_scene < 0) usage_fail("--pairs-per-scene must be >= 0");
    data::IndexOptions opts;
    opts.cache = a->no_cache ? data::CacheMode::Off : a->refresh ? data::CacheMode::Refresh : data::CacheMode::Auto;
    opts.cache_dir = a->cache_dir;
    opts.scenes = a->scenes;
    opts.pairs_per_scene = a->pairs_per_scene;
    if (a->subsample == "uniform")
      opts.subsample = data::SubsampleMode::Uniform;
    else if (a->subsample == "balanced")
      opts.subsample = data::SubsampleMode::Balanced;
    else
      usage_fail("--subsample must be uniform or balanced, got \"{}\"", a->subsample);
    opts.seed = a->seed;
    opts.threads = a->threads;
    auto splits = splits_of(a->root, a->split);
    if (!a->pairs_tsv.empty() && splits.size() != 1) usage_fail("--pairs-tsv needs one split (--split train|test)");
    io::json out = {{"root", a->root}, {"splits", io::json::array()}};
    for (Split s : splits) {
      auto index = data::load_pair_index(a->root, s, opts);
      auto images = index.images().size();
      const auto name = data::split_name(s);
      int64_t labelled =
          std::count_if(index.pairs.begin(), index.pairs.end(), [](const data::Pair& p) { return p.has_label; });
      if (a->json) {
        out["splits"].push_back({{"split", name},
                                 {"scenes", index.scenes.size()},
                                 {"images", images},
                                 {"pairs", index.pairs.size()},
                                 {"labelled", labelled},
                                 {"total_pairs", index.total_pairs},
                                 {"cache", index.stats.cache_path},
                                 {"scenes_from_cache", index.stats.scenes_from_cache},
                                 {"scenes_scanned", index.stats.scenes_scanned},
                                 {"json_files_read", index.stats.json_files_read}});
      } else {
        std::cout << fmt::format(
            "{}: {} scenes, {} images, {} pairs ({} labelled) of {} in the split; cache {}: {} "
            "scenes reused, {} scanned, {} label files read, {:.1f}s\n",
            name, index.scenes.size(), images, index.pairs.size(), labelled, index.total_pairs,
            index.stats.cache_path.empty() ? "none" : index.stats.cache_path, index.stats.scenes_from_cache,
            index.stats.scenes_scanned, index.stats.json_files_read, index.stats.seconds);
      }
      if (!a->pairs_tsv.empty()) {
        AtomicFile f(a->pairs_tsv);
        auto& o = f.stream();
        o << "index\tscene\tjson_path\timage_a\timage_b\theading_num\trange_num\n";
        for (const auto& p : index.pairs) {
          for (const std::string* v : {&p.scene, &p.json_path})
            if (v->find_first_of("\t\n\r") != std::string::npos)
              fail("{}: a tab or newline in \"{}\" cannot be written as TSV", a->pairs_tsv, *v);
          o << p.index << '\t' << p.scene << '\t' << p.json_path << '\t' << p.image_a << '\t' << p.image_b << '\t';
          if (p.has_label)
            o << fmt::format("{}\t{}", p.heading, p.range);  // shortest round-trip form
          else
            o << '\t';
          o << '\n';
        }
        f.commit();
      }
    }
    if (a->json) std::cout << dump(out) << "\n";
  });
}

}  // namespace

void setup_data(CLI::App& app) {
  auto* g = app.add_subcommand("data", "PairUAV data: check a tree, build its index cache");
  g->require_subcommand(1);
  setup_check(g);
  setup_index(g);
}

}  // namespace airalign::cli
