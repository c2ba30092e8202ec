// airalign data check | index: the PairUAV tree (docs/pairuav.md §2-§5) and its index cache. The flags bind to the
// controllers in pipeline/data_tree.h; this file prints what they return.
#include <spdlog/spdlog.h>

#include <iostream>
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/pipeline/data_tree.h"

namespace airalign::cli {
namespace {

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
    pipeline::DataCheckOptions opts;
    opts.root = a->root;
    opts.split = pipeline::parse_split_choice(a->split);
    opts.decode = a->decode;
    opts.use_cache = !a->no_cache;
    opts.frames = a->frames;
    opts.threads = a->threads;
    opts.max_problems = a->max_problems;
    const auto result = pipeline::check_tree(opts);
    const int64_t errors = result.errors, warnings = result.warnings;
    io::json out = {{"root", a->root}, {"splits", io::json::array()}};
    for (const auto& rep : result.splits) {
      const auto name = data::split_name(rep.split);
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
  add_seed_flag(c, a->seed, "subsampling seed");
  add_threads_flag(c, a->threads);
  c->add_option("--pairs-tsv", a->pairs_tsv, "write the (selected) pairs as TSV (one split only)");
  c->add_flag("--json", a->json, "print one JSON object on stdout");
  c->callback([a] {
    if (a->refresh && a->no_cache) usage_fail("--refresh and --no-cache exclude each other");
    pipeline::DataIndexOptions opts;
    opts.root = a->root;
    opts.split = pipeline::parse_split_choice(a->split);
    auto& ix = opts.index;
    ix.cache = a->no_cache ? data::CacheMode::Off : a->refresh ? data::CacheMode::Refresh : data::CacheMode::Auto;
    ix.cache_dir = a->cache_dir;
    ix.scenes = a->scenes;
    ix.pairs_per_scene = a->pairs_per_scene;
    ix.subsample = data::parse_subsample_mode(a->subsample);
    ix.seed = a->seed;
    ix.threads = a->threads;
    opts.pairs_tsv = a->pairs_tsv;
    io::json out = {{"root", a->root}, {"splits", io::json::array()}};
    for (const auto& [index, images, labelled] : pipeline::index_tree(opts)) {
      const auto name = data::split_name(index.split);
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
