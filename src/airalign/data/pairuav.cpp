// The PairUAV index: scan (or take from the cache) every scene folder of a split, resolve image paths, put the
// pairs in the official row order. Scene folders are scanned in parallel; every result lands in its scene's own
// slot, so the outcome does not depend on the thread count or timing.
//
// load_pair_index runs these steps in order; the files beside this one hold the parts a step calls:
//   locate_layout           ROOT, the split folder and the image root exist          (docs/pairuav.md §2)
//   list_scene_folders      the scene folders in official folder order               (pair_order.h, §5)
//   open_index_cache        where the cache lives, the newest valid one read         (index_cache_files.h)
//   scan_scenes             each scene from the cache when unchanged, else its label files read and its image
//                           paths resolved, in parallel                              (scene_scan.h, image_paths.h)
//   gather_problems         the first error thrown, or every problem collected
//   order_pairs             the official row order, with distinct keys               (pair_order.h, §5)
//   update_index_cache      the clean scenes written back when anything changed
//   assemble_pairs          the Pair rows: ROOT-relative paths, labels, frame numbers
//   apply_selection         opts.scenes and opts.pairs_per_scene                     (subsample.cpp)
#include "airalign/data/pairuav.h"

#include <spdlog/spdlog.h>
#include <sys/stat.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <exception>
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <thread>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/parallel.h"
#include "airalign/common/progress.h"
#include "airalign/data/folder_listing.h"
#include "airalign/data/index_cache.h"
#include "airalign/data/index_cache_files.h"
#include "airalign/data/labels.h"
#include "airalign/data/pair_order.h"
#include "airalign/data/scene_scan.h"
#include "airalign/io/json.h"

namespace airalign::data {

// ---- small public helpers -----------------------------------------------------------------------------------------

std::optional<int64_t> Pair::offset() const {
  if (frame_a < 1 || frame_b < 1) return std::nullopt;
  return frame_offset(frame_a, frame_b);
}

std::string PairIndex::path(const std::string& rel) const {
  return (fs::path(root) / rel).string();
}

std::vector<std::string> PairIndex::images() const {
  std::set<std::string> s;
  for (const auto& p : pairs) {
    s.insert(p.image_a);
    s.insert(p.image_b);
  }
  return {s.begin(), s.end()};
}

int64_t PairIndex::error_count() const {
  return std::count_if(problems.begin(), problems.end(), [](const Problem& p) { return p.is_error(); });
}

// ---- the steps of load_pair_index ---------------------------------------------------------------------------------

namespace {

using detail::CacheHeader;
using detail::CacheSlot;
using detail::errno_text;
using detail::Listing;
using detail::LoadedCache;
using detail::make_problem;
using detail::PairSlot;
using detail::ScanContext;
using detail::scene_folder;
using detail::SceneData;
using detail::ScenePair;
using detail::SceneResult;

// Fails unless ROOT, its split folder and the split's image root exist; records them in `ctx`.
void locate_layout(const std::string& root, Split split, ScanContext& ctx) {
  const std::string sname = split_name(split);
  {
    struct stat st {};
    if (::stat(root.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
      fail("{}: not a folder (expected the PairUAV root holding train/, train_tour/, test/, test_tour/)", root);
  }
  ctx.split_dir = (fs::path(root) / sname).string();
  if (!fs::is_directory(ctx.split_dir))
    fail("{}: no such folder (expected {}/<scene>/*.json under the PairUAV root)", ctx.split_dir, sname);
  // docs/pairuav.md §2: tours/ is an alias of train_tour/.
  if (split == Split::Train) {
    ctx.image_root = fs::is_directory(fs::path(root) / "train_tour") ? "train_tour"
                     : fs::is_directory(fs::path(root) / "tours")    ? "tours"
                                                                     : "";
    if (ctx.image_root.empty()) fail("{}: no train_tour/ (or tours/) folder with the training images", root);
  } else {
    ctx.image_root = "test_tour";
    if (!fs::is_directory(fs::path(root) / "test_tour")) fail("{}: no test_tour/ folder with the test images", root);
  }
  ctx.image_root_abs = (fs::path(root) / ctx.image_root).string();
}

struct SceneFolders {
  Listing top;                     // the split folder itself
  std::vector<std::string> names;  // the scenes in official folder order
  std::vector<Problem> warnings;   // entries of the split folder that are ignored
};

// The split folder: its sub-folders are the scenes; label files lying directly in it form the scene "." (the
// starter kit lists those too, with the split folder's name as their group).
SceneFolders list_scene_folders(const ScanContext& ctx, const std::string& sname) {
  SceneFolders f;
  f.top = detail::list_folder(ctx.split_dir);
  if (f.top.error) fail("{}: cannot list: {}", ctx.split_dir, errno_text(f.top.error));
  // A scene name goes into JSON records (a store's pairs and manifest): one that is not UTF-8 is an error here,
  // naming the folder, not a JSON library's "invalid UTF-8 byte" after extraction has begun.
  for (const auto& d : f.top.dirs) {
    if (io::is_utf8(d)) {
      f.names.push_back(d);
      continue;
    }
    const std::string msg =
        fmt::format("{}/{}: scene folder name is not valid UTF-8 (airalign records scene names in JSON): rename it",
                    ctx.split_dir, io::utf8_for_message(d));
    if (ctx.policy == ErrorPolicy::Throw) fail("{}", msg);
    f.warnings.push_back(make_problem(Problem::Severity::Error, "scene_name", ctx.split_dir + "/" + d, msg));
  }
  if (!f.top.json.empty()) f.names.push_back(".");
  detail::sort_scene_folders(f.names, sname);
  for (const auto& ig : f.top.ignored)
    f.warnings.push_back(make_problem(Problem::Severity::Warning, "ignored_file", ctx.split_dir + "/" + ig.name,
                                      fmt::format("{}/{}: ignored ({})", ctx.split_dir, ig.name, ig.reason)));
  return f;
}

struct IndexCache {
  CacheHeader header;
  std::vector<CacheSlot> slots;       // none with CacheMode::Off
  std::optional<LoadedCache> loaded;  // CacheMode::Auto: the newest valid cache
};

IndexCache open_index_cache(const std::string& root, Split split, const std::string& image_root,
                            const IndexOptions& opts) {
  IndexCache c;
  c.header = CacheHeader{split, image_root, ""};
  c.slots = opts.cache == CacheMode::Off ? std::vector<CacheSlot>{} : detail::cache_slots(root, split, opts);
  if (opts.cache == CacheMode::Auto) c.loaded = detail::read_cache(c.slots, c.header);
  return c;
}

// Whether a cached scene still describes the folder: the same label files, and every folder its image paths were
// resolved in unchanged.
bool cached_scene_is_current(const SceneData& cached, const Listing& listing, const ScanContext& ctx) {
  if (cached.fp != detail::fingerprint(listing.json)) return false;
  for (const auto& dir : cached.dirs)
    if (!(detail::stat_dir(detail::join_rel(ctx.image_root_abs, dir.rel), dir.rel) == dir)) return false;
  return true;
}

// The warnings a scene folder's listing gives: ignored entries, nested folders, no label files at all.
void add_listing_warnings(const ScanContext& ctx, const std::string& name, const Listing& listing,
                          std::vector<Problem>& problems) {
  for (const auto& ig : listing.ignored) {
    std::string p = scene_folder(ctx.split_dir, name) + "/" + ig.name;
    problems.push_back(
        make_problem(Problem::Severity::Warning, "ignored_file", p, fmt::format("{}: ignored ({})", p, ig.reason)));
  }
  for (const auto& sub : listing.dirs) {
    std::string p = scene_folder(ctx.split_dir, name) + "/" + sub;
    problems.push_back(make_problem(Problem::Severity::Warning, "ignored_file", p,
                                    fmt::format("{}: ignored (a folder inside a scene folder)", p)));
  }
  if (listing.error == 0 && listing.json.empty()) {
    std::string p = scene_folder(ctx.split_dir, name);
    problems.push_back(make_problem(Problem::Severity::Warning, "empty_scene", p,
                                    fmt::format("{}: scene folder without label files", p)));
  }
}

// Scene number `i` of the folder order: taken from the cache when it is current, else scanned (not at all with
// ErrorPolicy::Throw once an earlier scene failed: its result is not needed). Each worker takes only its own
// scene's entry out of the cache (names are unique), so that is race-free.
SceneResult load_scene(ScanContext& ctx, size_t i, const std::string& name, const Listing& top, LoadedCache* cache) {
  SceneResult r;
  int64_t start = detail::now_ns();
  Listing L = name == "." ? Listing{top.json, {}, {}, 0} : detail::list_folder(scene_folder(ctx.split_dir, name));
  if (L.error) {
    r.data.name = name;
    std::string d = scene_folder(ctx.split_dir, name);
    r.problems.push_back(make_problem(Problem::Severity::Error, "unreadable_folder", d,
                                      fmt::format("{}: cannot list: {}", d, errno_text(L.error))));
  } else {
    SceneData* cached = nullptr;
    if (cache) {
      auto it = cache->scenes.find(name);
      if (it != cache->scenes.end()) cached = &it->second;
    }
    if (cached && cached_scene_is_current(*cached, L, ctx)) {
      r.data = std::move(*cached);
      r.from_cache = true;
      r.cacheable = true;
    } else if (ctx.policy == ErrorPolicy::Throw && i > ctx.first_error_scene.load()) {
      // an earlier scene failed already
    } else {
      r = detail::scan_scene(ctx, name, L.json);
      r.cacheable = !r.has_error() && !detail::is_racy(r.data, L.json, start);
      if (r.has_error()) {
        size_t cur = ctx.first_error_scene.load();
        while (i < cur && !ctx.first_error_scene.compare_exchange_weak(cur, i)) {
        }
      }
    }
  }
  add_listing_warnings(ctx, name, L, r.problems);
  return r;
}

// Runs work(0 .. n-1) on `threads` threads, showing a progress bar over the finished items when `progress` names
// one ("" for none).
void run_in_parallel(size_t n, int threads, const std::string& progress, const std::function<void(size_t)>& work) {
  if (progress.empty()) return parallel_for(n, threads, work);
  Progress bar(progress, static_cast<int64_t>(n), "scenes");
  size_t shown = 0;
  parallel_for(n, threads, work, [&](size_t done) {
    if (done > shown) bar.advance(static_cast<int64_t>(done - shown));
    shown = done;
  });
  bar.finish();
}

// Every scene of the folder order, in parallel; rethrows the first crash (not a data problem) in folder order.
std::vector<SceneResult> scan_scenes(ScanContext& ctx, const SceneFolders& folders, LoadedCache* cache,
                                     const IndexOptions& opts, const std::string& sname) {
  const size_t n = folders.names.size();
  std::vector<SceneResult> results(n);
  auto work = [&](size_t i) {
    try {
      results[i] = load_scene(ctx, i, folders.names[i], folders.top, cache);
    } catch (...) {
      results[i].crash = std::current_exception();
    }
  };
  run_in_parallel(n, pool_threads(opts.threads, n), opts.progress && n >= 50 ? "index " + sname : "", work);
  for (auto& r : results)
    if (r.crash) std::rethrow_exception(r.crash);
  return results;
}

// Throw mode: the first error in folder order is thrown. Collect mode: every error, then every warning, goes to
// index.problems. `warnings` holds the split folder's own, which come before the scenes'.
void gather_problems(std::vector<SceneResult>& results, std::vector<Problem> warnings, bool collect,
                     const std::string& sname, PairIndex& index) {
  for (auto& r : results)
    for (auto& p : r.problems) {
      if (p.is_error() && !collect) throw Error(p.message);
      (p.is_error() ? index.problems : warnings).push_back(std::move(p));
    }
  if (!collect && !warnings.empty())
    spdlog::info(
        "index {}: ignored {} entries that are not label files (hidden, not *.json or nested folders; "
        "`airalign data check` lists them)",
        sname, warnings.size());
  for (auto& w : warnings) index.problems.push_back(std::move(w));
}

// The cache holds the clean scenes; it is rewritten when anything changed (a scene rescanned, gone or no longer
// clean, or CacheMode::Refresh).
void update_index_cache(const IndexOptions& opts, const IndexCache& cache, const std::vector<SceneResult>& results,
                        IndexStats& stats) {
  if (opts.cache == CacheMode::Off) return;
  std::vector<const SceneData*> keep;
  bool dirty = !cache.loaded || opts.cache == CacheMode::Refresh;
  size_t reused = 0;
  for (const auto& r : results) {
    if (r.cacheable) keep.push_back(&r.data);
    if (r.from_cache)
      ++reused;
    else if (r.cacheable)
      dirty = true;
  }
  if (cache.loaded && reused != cache.loaded->scenes.size()) dirty = true;
  if (dirty) {
    stats.cache_path = detail::write_cache(cache.slots, cache.header, keep);
    stats.cache_written = !stats.cache_path.empty();
  } else {
    stats.cache_path = cache.loaded->path;
  }
}

// The rows of the index in `order`, and the scenes that hold any.
void assemble_pairs(const ScanContext& ctx, const std::string& sname, const std::vector<std::string>& scene_names,
                    const std::vector<SceneResult>& results, const std::vector<PairSlot>& order, PairIndex& index) {
  const size_t n = scene_names.size();
  // Per scene: the images' ROOT-relative paths and frame numbers, computed once rather than per pair.
  std::vector<std::vector<std::string>> image_paths(n);
  std::vector<std::vector<int>> image_frames(n);
  for (size_t s = 0; s < n; ++s)
    for (const auto& im : results[s].data.images) {
      image_paths[s].push_back(ctx.image_root + "/" + im);
      image_frames[s].push_back(frame_number(im).value_or(0));
    }
  index.pairs.reserve(order.size());
  const std::string split_prefix = sname + "/";
  for (size_t i = 0; i < order.size(); ++i) {
    const PairSlot& slot = order[i];
    const SceneData& d = results[slot.scene].data;
    const ScenePair& sp = d.pairs[slot.pair];
    Pair p;
    p.index = static_cast<int64_t>(i);
    p.scene = scene_names[slot.scene];
    p.json_path = split_prefix + (p.scene == "." ? "" : p.scene + "/") + sp.file;
    p.image_a = image_paths[slot.scene][sp.image_a];
    p.image_b = image_paths[slot.scene][sp.image_b];
    p.has_label = sp.has_label;
    p.heading = sp.heading;
    p.range = sp.range;
    p.frame_a = image_frames[slot.scene][sp.image_a];
    p.frame_b = image_frames[slot.scene][sp.image_b];
    index.pairs.push_back(std::move(p));
  }
  index.total_pairs = static_cast<int64_t>(index.pairs.size());
  for (size_t s = 0; s < n; ++s)
    if (!results[s].data.pairs.empty()) index.scenes.push_back(scene_names[s]);
}

void count_scenes(const std::vector<SceneResult>& results, const ScanContext& ctx, IndexStats& stats) {
  stats.scenes_total = static_cast<int64_t>(results.size());
  for (const auto& r : results) {
    if (r.from_cache)
      ++stats.scenes_from_cache;
    else
      ++stats.scenes_scanned;
  }
  stats.json_files_read = ctx.json_read.load();
}

// Scene selection, then per-scene subsampling; row numbers stay those of the whole split.
void apply_selection(PairIndex& index, const IndexOptions& opts) {
  if (!opts.scenes.empty()) select_scenes(index, opts.scenes);
  if (opts.pairs_per_scene > 0) subsample_pairs(index, opts.pairs_per_scene, opts.subsample, opts.seed);
}

}  // namespace

// ---- the index ----------------------------------------------------------------------------------------------------

PairIndex load_pair_index(const std::string& root, Split split, const IndexOptions& opts) {
  auto t0 = std::chrono::steady_clock::now();
  ScanContext ctx;
  ctx.root = root;
  ctx.split = split;
  ctx.policy = opts.errors;
  const bool collect = opts.errors == ErrorPolicy::Collect;
  const std::string sname = split_name(split);
  locate_layout(root, split, ctx);

  PairIndex index;
  index.split = split;
  index.root = root;
  index.image_root = ctx.image_root;

  SceneFolders folders = list_scene_folders(ctx, sname);
  IndexCache cache = open_index_cache(root, split, ctx.image_root, opts);
  std::vector<SceneResult> results = scan_scenes(ctx, folders, cache.loaded ? &*cache.loaded : nullptr, opts, sname);
  gather_problems(results, std::move(folders.warnings), collect, sname, index);

  const size_t n = folders.names.size();
  std::vector<const SceneData*> scenes(n);
  std::vector<std::string> group_names(n);  // outlive `order`, which holds views into them
  for (size_t s = 0; s < n; ++s) {
    scenes[s] = &results[s].data;
    group_names[s] = detail::folder_order_name(folders.names[s], sname);
  }
  std::vector<PairSlot> order = detail::order_pairs(scenes, group_names);
  detail::check_order_keys_distinct(order, scenes, ctx.split_dir, folders.names, collect, index.problems);

  update_index_cache(opts, cache, results, index.stats);
  cache.loaded.reset();  // what was reused has been moved out; the rest is stale

  assemble_pairs(ctx, sname, folders.names, results, order, index);
  order = {};
  count_scenes(results, ctx, index.stats);
  results = {};
  if (index.pairs.empty() && !collect) fail("{}: no label files found ({}/<scene>/*.json)", ctx.split_dir, sname);
  spdlog::info("index {}: {} scenes, {} pairs ({} scenes from the cache, {} scanned, {} label files read)", sname,
               index.scenes.size(), index.pairs.size(), index.stats.scenes_from_cache, index.stats.scenes_scanned,
               index.stats.json_files_read);

  apply_selection(index, opts);
  index.stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return index;
}

}  // namespace airalign::data
