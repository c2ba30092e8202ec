// The extraction controller (pipeline/extract.h): plans a split into shards, decodes each scene's images, runs the
// feature engine (features/extract.h) and writes the store (features/store.h).
#include "airalign/pipeline/extract.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>
#include <torch/cuda.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <future>
#include <map>
#include <optional>
#include <set>
#include <thread>
#include <tuple>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/hash_cache.h"
#include "airalign/common/parallel.h"
#include "airalign/common/progress.h"
#include "airalign/common/runtime.h"
#include "airalign/data/pairuav.h"
#include "airalign/features/extract.h"
#include "airalign/features/store.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/model.h"

namespace airalign::pipeline {

using namespace features;  // the feature engine and the store this controller drives

namespace fs = std::filesystem;
using nlohmann::json;

// ---- rank / size --------------------------------------------------------------------------------------------

namespace {
// A rank, a size or a local rank from --shard or a launcher's variable: a whole number 0..1000000.
int parse_worker_number(const std::string& v, const char* what) {
  char* end = nullptr;
  long n = std::strtol(v.c_str(), &end, 10);
  if (v.empty() || !end || *end != '\0' || n < 0 || n > 1000000)
    usage_fail("{}: \"{}\" is not a valid number", what, v);
  return static_cast<int>(n);
}

void check_worker(std::pair<int, int> w, const char* rank_name = "worker rank",
                  const char* size_name = "worker count") {
  if (w.second < 1) usage_fail("{} is {}: must be at least 1", size_name, w.second);
  if (w.first < 0 || w.first >= w.second)
    usage_fail("{} {} is not in 0..{} ({} {})", rank_name, w.first, w.second - 1, size_name, w.second);
}
}  // namespace

std::pair<int, int> parse_shard(const std::string& text) {
  const auto slash = text.find('/');
  if (slash == std::string::npos) usage_fail("--shard must be i/N (e.g. 0/8), got \"{}\"", text);
  const std::pair<int, int> shard{parse_worker_number(text.substr(0, slash), "--shard i"),
                                  parse_worker_number(text.substr(slash + 1), "--shard N")};
  check_worker(shard, "--shard i", "--shard N");
  return shard;
}

std::pair<int, int> resolve_rank(const std::optional<std::pair<int, int>>& shard) {
  const auto parse = parse_worker_number;
  int rank = 0, world = 1;
  if (shard) {
    std::tie(rank, world) = *shard;
  } else {
    auto env = [](const char* k) -> std::string {
      const char* v = std::getenv(k);
      return v ? v : "";
    };
    // The launchers in the order docs/cluster.md gives; the first complete pair that splits the work (a count above
    // 1) is used, and any later one that would split it too is warned about. A pair is checked where it is read: a
    // count of 0 or a rank outside it is an error naming the variables, never a worker that runs alone.
    struct Launcher {
      const char* rank;
      const char* size;
      bool array = false;  // a Slurm job array: the rank is a task ID (below)
    };
    const Launcher vars[] = {{"SLURM_PROCID", "SLURM_NTASKS"},
                             {"SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT", true},
                             {"OMPI_COMM_WORLD_RANK", "OMPI_COMM_WORLD_SIZE"},
                             {"PMI_RANK", "PMI_SIZE"},
                             {"RANK", "WORLD_SIZE"}};  // torchrun
    const char* taken = nullptr;
    for (auto [r, sz, array] : vars) {
      // A rank without its count (or the reverse) is no launcher's doing: said, not taken as one worker silently.
      if (env(r).empty() != env(sz).empty())
        spdlog::warn("extract: {} is set but {} is not: ignored (this worker extracts as if alone; pass --shard i/N)",
                     env(r).empty() ? sz : r, env(r).empty() ? r : sz);
      if (env(r).empty() || env(sz).empty()) continue;
      int this_rank = 0;
      const int this_world = parse(env(sz), sz);
      if (array) {
        // A stepped array (--array 0-6:2) numbers its tasks MIN, MIN + STEP, ...: the worker is the task's position.
        const int first =
            env("SLURM_ARRAY_TASK_MIN").empty() ? 0 : parse(env("SLURM_ARRAY_TASK_MIN"), "SLURM_ARRAY_TASK_MIN");
        const int step =
            env("SLURM_ARRAY_TASK_STEP").empty() ? 1 : parse(env("SLURM_ARRAY_TASK_STEP"), "SLURM_ARRAY_TASK_STEP");
        if (step < 1) usage_fail("SLURM_ARRAY_TASK_STEP is {}: must be at least 1", step);
        const int offset = parse(env(r), r) - first;
        if (offset % step != 0)
          usage_fail("SLURM_ARRAY_TASK_ID {} is not MIN {} plus a multiple of STEP {}: not a task of this array",
                     offset + first, first, step);
        this_rank = offset / step;
        // the task's position is what must lie in 0..COUNT-1; the message gives the ID as set and its position
        if (this_world >= 1 && (this_rank < 0 || this_rank >= this_world))
          usage_fail(
              "SLURM_ARRAY_TASK_ID {} is task {} of the array (MIN {}, STEP {}), not in 0..{} (SLURM_ARRAY_TASK_COUNT "
              "{})",
              offset + first, this_rank, first, step, this_world - 1, this_world);
      } else {
        this_rank = parse(env(r), r);
      }
      check_worker({this_rank, this_world}, r, sz);
      if (this_world <= 1) continue;  // one worker: nothing to split (an srun of one task inside an array task)
      if (taken) {
        spdlog::warn("extract: {} / {} are set too; {} is used (docs/cluster.md)", r, sz, taken);
        continue;
      }
      rank = this_rank;
      world = this_world;
      taken = r;
    }
    // A Kubernetes Indexed Job: its pods get JOB_COMPLETION_INDEX, but not the Job's completion count, which the
    // pod template passes as JOB_COMPLETIONS (docs/cluster.md). Without it the worker count would be a guess.
    if (world == 1 && !env("JOB_COMPLETION_INDEX").empty()) {
      if (env("JOB_COMPLETIONS").empty())
        usage_fail(
            "JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job) but JOB_COMPLETIONS is not: set it in the pod "
            "template to the Job's spec.completions, or pass --shard $JOB_COMPLETION_INDEX/N (docs/cluster.md)");
      rank = parse(env("JOB_COMPLETION_INDEX"), "JOB_COMPLETION_INDEX");
      world = parse(env("JOB_COMPLETIONS"), "JOB_COMPLETIONS");
      check_worker({rank, world}, "JOB_COMPLETION_INDEX", "JOB_COMPLETIONS");
    }
  }
  check_worker({rank, world});
  return {rank, world};
}

Device worker_device(const Device& device, int64_t cuda_devices) {
  // An explicit index, the CPU, or no GPU to pick from.
  if (device != Device::cuda() || cuda_devices < 1) return device;
  for (const char* var : {"LOCAL_RANK", "SLURM_LOCALID", "OMPI_COMM_WORLD_LOCAL_RANK", "MPI_LOCALRANKID"}) {
    const char* v = std::getenv(var);
    if (!v || !*v) continue;
    const int64_t local = parse_worker_number(v, var);
    // One visible GPU: the launcher has given each worker its own (CUDA_VISIBLE_DEVICES), whatever its local rank.
    if (cuda_devices == 1) return Device::cuda(0);
    if (local >= cuda_devices)
      usage_fail("{}={} but this node shows {} CUDA devices: run at most one worker per GPU, or pass --device cuda:N",
                 var, local, cuda_devices);
    return Device::cuda(static_cast<int>(local));
  }
  return device;
}

// ---- the plan -------------------------------------------------------------------------------------------------

namespace {

// One decoder run: an unordered pair {a, b} (a may equal b) and the ordered pairs it serves.
struct Unit {
  std::string a, b;              // image paths (relative to ROOT); a is the first view of the run
  std::vector<size_t> forward;   // index-pairs (a -> b)
  std::vector<size_t> backward;  // index-pairs (b -> a), empty for self-pairs
};

std::string sanitize(const std::string& scene) {
  std::string s;
  for (char c : scene) s += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  if (s.empty() || s == "_") s = "scene";
  return s;
}

struct ScenePlan {
  std::string scene;
  std::vector<std::string> images;        // distinct images, in order of first use
  std::vector<std::vector<Unit>> shards;  // units per shard
  std::vector<std::string> shard_names;
};

std::vector<ScenePlan> make_plan(const data::PairIndex& index, int64_t shard_pairs) {
  std::map<std::string, std::vector<size_t>> by_scene;
  for (size_t i = 0; i < index.pairs.size(); ++i) by_scene[index.pairs[i].scene].push_back(i);
  std::vector<ScenePlan> plan;
  std::set<std::string> used_bases, used_names;  // scenes' sanitized names; every shard name given so far
  for (const auto& scene : index.scenes) {
    auto it = by_scene.find(scene);
    if (it == by_scene.end()) continue;
    ScenePlan sp;
    sp.scene = scene;
    std::map<std::pair<std::string, std::string>, size_t> unit_of;
    std::vector<Unit> units;
    std::set<std::string> seen;
    for (size_t i : it->second) {  // pairs are in official order
      const auto& p = index.pairs[i];
      for (const auto* img : {&p.image_a, &p.image_b})
        if (seen.insert(*img).second) sp.images.push_back(*img);
      auto key = p.image_a <= p.image_b ? std::make_pair(p.image_a, p.image_b) : std::make_pair(p.image_b, p.image_a);
      auto u = unit_of.find(key);
      if (u == unit_of.end()) {
        u = unit_of.emplace(key, units.size()).first;
        units.push_back({p.image_a, p.image_b, {}, {}});
      }
      Unit& unit = units[u->second];
      (p.image_a == unit.a ? unit.forward : unit.backward).push_back(i);
    }
    std::vector<Unit> cur;
    int64_t cur_pairs = 0;
    for (auto& u : units) {
      int64_t n = static_cast<int64_t>(u.forward.size() + u.backward.size());
      if (!cur.empty() && cur_pairs + n > shard_pairs) {
        sp.shards.push_back(std::move(cur));
        cur.clear();
        cur_pairs = 0;
      }
      cur.push_back(std::move(u));
      cur_pairs += n;
    }
    if (!cur.empty()) sp.shards.push_back(std::move(cur));
    // A scene split in k shards is named base-000..; a scene whose own name is such a name ("0839-000" beside a
    // split "0839") would share its file, so a clash with any earlier shard name takes the hash suffix too.
    const std::string plain = sanitize(scene);
    auto names_for = [&](const std::string& base) {
      std::vector<std::string> names;
      for (size_t k = 0; k < sp.shards.size(); ++k)
        names.push_back(sp.shards.size() == 1 ? base : fmt::format("{}-{:03d}", base, k));
      return names;
    };
    auto clashes = [&](const std::vector<std::string>& names) {
      return std::any_of(names.begin(), names.end(), [&](const std::string& n) { return used_names.count(n) > 0; });
    };
    std::string base = plain;
    sp.shard_names = names_for(base);
    if (used_bases.count(base) || clashes(sp.shard_names)) {
      const std::string tag = sha256_bytes(scene).substr(0, 8);
      base = plain + "_" + tag;
      for (int extra = 1; clashes(sp.shard_names = names_for(base)); ++extra)
        base = fmt::format("{}_{}_{}", plain, tag, extra);
    }
    used_bases.insert(plain);
    used_bases.insert(base);
    used_names.insert(sp.shard_names.begin(), sp.shard_names.end());
    plan.push_back(std::move(sp));
  }
  return plan;
}

}  // namespace

void ExtractOptions::validate() const {
  if (data_root.empty()) usage_fail("extract: --data is required (the PairUAV root)");
  if (weights.empty()) usage_fail("extract: --weights is required (the pi3 checkpoint)");
  if (out.empty()) usage_fail("extract: --out is required (the feature store folder)");
  // A multiple of the backbone's patch size too: checked once the checkpoint's config is known (run_extract).
  if (image_size < 1 || image_size > io::kMaxImageSide)
    usage_fail("extract: --image-size {}: must be 1..{} (and a multiple of the backbone's patch size)", image_size,
               io::kMaxImageSide);
  if (batch < 0) usage_fail("extract: --batch {}: must be at least 1 (or auto)", batch);
  if (loader_threads < 0 || loader_threads > 256)
    usage_fail("extract: --loader-threads {}: must be 0 (auto) .. 256", loader_threads);
  if (shard_pairs < 2) usage_fail("extract: --shard-pairs {}: must be at least 2", shard_pairs);
  if (pairs_per_scene < 0) usage_fail("extract: --pairs-per-scene {}: must be >= 0 (0: all)", pairs_per_scene);
}

ExtractOptions::OnBadImage parse_on_bad_image(const std::string& text) {
  if (text == "error") return ExtractOptions::OnBadImage::Error;
  if (text == "skip") return ExtractOptions::OnBadImage::Skip;
  usage_fail("extract: --on-bad-image \"{}\": must be error or skip", text);
}

const char* on_bad_image_name(ExtractOptions::OnBadImage v) {
  return v == ExtractOptions::OnBadImage::Error ? "error" : "skip";
}

namespace {

using clock = std::chrono::steady_clock;

double seconds_since(clock::time_point t) {
  return std::chrono::duration<double>(clock::now() - t).count();
}

// Every image of a scene, decoded and resized (fixed order: reruns compute bit-identical features).
struct DecodedScene {
  std::vector<at::Tensor> imgs;
  std::map<std::string, int64_t> slot;     // image -> row of imgs
  std::map<std::string, std::string> bad;  // image -> reason (on_bad_image = skip)
};

// The split's pairs as the options select them.
data::PairIndex load_split(const ExtractOptions& o, data::Split split) {
  data::IndexOptions io_opts;
  io_opts.scenes = o.scenes;
  io_opts.pairs_per_scene = o.pairs_per_scene;
  io_opts.subsample = o.subsample;
  io_opts.seed = o.seed;
  auto index = data::load_pair_index(o.data_root, split, io_opts);
  if (index.pairs.empty()) fail("{}: the {} split selects no pairs", o.data_root, data::split_name(split));
  return index;
}

// The store's spec: identical for every worker of the same options and data.
StoreSpec make_spec(const ExtractOptions& o, data::Split split, const data::PairIndex& index,
                    const std::vector<ScenePlan>& plan, const FeatureExtractor& fx, const pi3::LoadedPi3& loaded,
                    c10::ScalarType dtype, io::ResizeMethod resize) {
  StoreSpec spec;
  spec.split = data::split_name(split);
  spec.feature_recipe = kFeatureRecipe;
  spec.recipe_detail = feature_recipe_detail();
  spec.image_height = spec.image_width = o.image_size;
  spec.resize_method = io::resize_method_name(resize);
  spec.backbone_file = fs::path(o.weights).filename().string();
  spec.backbone_size = fs::file_size(o.weights);
  const FileHash hash = checkpoint_sha256(o.weights, o.verify_weights);
  spdlog::info("extract: {} SHA-256 {} ({}, {:.2f} s)", o.weights, hash.sha256,
               hash.from_cache ? "remembered: file unchanged since hashed" : "read in full", hash.seconds);
  spec.backbone_sha256 = hash.sha256;
  spec.backbone_config = loaded.config.config.to_json();
  spec.backbone_config_source = loaded.config.source;
  spec.compute_dtype = dtype_name(dtype);
  spec.store_dtype = to_string(o.store_dtype);
  spec.cam_dim = 2 * fx.cam_dim();
  spec.pts_dim = 2 * fx.pts_dim();
  spec.labels = split == data::Split::Train;
  spec.selection = {{"scenes", o.scenes.empty() ? json("all") : json(o.scenes)},
                    {"pairs_per_scene", o.pairs_per_scene},
                    {"subsample", data::subsample_mode_name(o.subsample)},
                    {"seed", o.seed},
                    {"shard_pairs", o.shard_pairs},
                    {"on_bad_image", on_bad_image_name(o.on_bad_image)},
                    {"total_pairs", index.total_pairs}};  // pairs of the whole split: a subset store can be told
  for (const auto& p : index.pairs) {
    if (spec.labels && !p.has_label) fail("{}: training pair without labels", index.path(p.json_path));
    spec.pairs.push_back({p.index, p.scene, p.json_path, p.image_a, p.image_b});
  }
  for (const auto& sp : plan)
    for (size_t k = 0; k < sp.shards.size(); ++k) {
      ShardPlan s{sp.shard_names[k], sp.scene, {}};
      for (const auto& u : sp.shards[k]) {
        for (size_t i : u.forward) s.pair_index.push_back(index.pairs[i].index);
        for (size_t i : u.backward) s.pair_index.push_back(index.pairs[i].index);
      }
      spec.shards.push_back(std::move(s));
    }
  return spec;
}

// This worker's scenes (split by scene, round robin in official order) and the shards of each still to write.
struct Todo {
  const ScenePlan* sp;
  std::vector<size_t> shards;
};

std::vector<Todo> plan_worker(const std::vector<ScenePlan>& plan, const StoreWriter& store, ExtractSummary& sum,
                              int64_t& pairs_todo) {
  std::vector<Todo> todo;
  pairs_todo = 0;
  for (size_t s = 0; s < plan.size(); ++s) {
    if (static_cast<int>(s % static_cast<size_t>(sum.world)) != sum.rank) continue;
    Todo t{&plan[s], {}};
    for (size_t k = 0; k < plan[s].shards.size(); ++k) {
      ++sum.shards_mine;
      if (store.shard_complete(plan[s].shard_names[k])) {
        ++sum.shards_already;
        continue;
      }
      t.shards.push_back(k);
      for (const auto& u : plan[s].shards[k]) pairs_todo += static_cast<int64_t>(u.forward.size() + u.backward.size());
    }
    if (!t.shards.empty()) todo.push_back(std::move(t));
  }
  return todo;
}

// A scene's images decoded on `loaders` threads; a bad image is thrown (on_bad_image = error) or noted.
DecodedScene decode_scene(const FeatureExtractor& fx, const data::PairIndex& index, const ExtractOptions& o,
                          int loaders, const ScenePlan* sp, std::atomic<int64_t>& decode_ns) {
  const auto t_start = clock::now();
  DecodedScene d;
  std::vector<at::Tensor> all(sp->images.size());
  std::vector<std::optional<std::string>> why(sp->images.size());  // the reason an image could not be read
  parallel_for(sp->images.size(), loaders, [&](size_t i) {
    try {
      all[i] = fx.load(index.path(sp->images[i]));
    } catch (const Error& e) {
      why[i] = e.what();
    }
  });
  decode_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(clock::now() - t_start).count();
  for (size_t i = 0; i < sp->images.size(); ++i) {
    const auto& img = sp->images[i];
    if (why[i]) {
      // What to do next, said where it happens: the rerun that a user tries first (--on-bad-image skip into the
      // same store) is refused as other settings.
      if (o.on_bad_image == ExtractOptions::OnBadImage::Error)
        fail(
            "{} (--on-bad-image error: replace or remove the image and rerun the same command, which keeps every "
            "shard already written; or extract into another --out with --on-bad-image skip, which leaves its pairs "
            "out)",
            *why[i]);
      spdlog::warn("extract: skipping pairs with {}: {}", img, *why[i]);
      d.bad[img] = *why[i];
      continue;
    }
    d.imgs.push_back(all[i]);
    d.slot[img] = static_cast<int64_t>(d.imgs.size()) - 1;
  }
  return d;
}

// A shard's ordered pairs from its decoder runs (features on the host), written atomically.
void write_shard(const data::PairIndex& index, const StoreSpec& spec, StoreWriter& store, ShardData d,
                 PairViewFeatures feats, std::vector<const Unit*> run_units, std::atomic<int64_t>& write_ns) {
  const auto t_start = clock::now();
  std::vector<int64_t> ids;
  std::vector<at::Tensor> fc, fp;
  std::vector<double> hs, rs;
  for (size_t u = 0; u < run_units.size(); ++u) {
    for (bool swapped : {false, true}) {
      for (size_t i : swapped ? run_units[u]->backward : run_units[u]->forward) {
        auto [c, p] = ordered_features(feats, static_cast<int64_t>(u), swapped);
        const auto& pr = index.pairs[i];
        ids.push_back(pr.index);
        fc.push_back(c);
        fp.push_back(p);
        hs.push_back(pr.heading);
        rs.push_back(pr.range);
      }
    }
  }
  const auto n = static_cast<int64_t>(ids.size());
  d.pair_index = at::tensor(ids, at::kLong).reshape({n});
  d.f_cam = n ? at::stack(fc) : at::empty({0, spec.cam_dim});
  d.f_pts = n ? at::stack(fp) : at::empty({0, spec.pts_dim});
  if (spec.labels) {
    d.heading = at::tensor(hs, at::kDouble).reshape({n});
    d.range = at::tensor(rs, at::kDouble).reshape({n});
  }
  // Every reader refuses a shard holding NaN or infinity: found at the first shard, not after hours of extraction
  // (a backbone that overflows in the store's dtype, a config with a bad norm epsilon). The check is on the values
  // as stored.
  const auto st = spec.store_dtype == "f16" ? at::kHalf : at::kFloat;
  for (const auto& [name, t] : {std::pair<const char*, const at::Tensor&>{"f_cam", d.f_cam}, {"f_pts", d.f_pts}})
    if (n && !at::isfinite(t.to(st)).all().item<bool>())
      fail(
          "{}: shard {}: the backbone gave NaN or infinite {} (as {}): nothing written; check the checkpoint and "
          "its config",
          store.dir(), d.name, name, c10::toString(st));
  store.write_shard(d);
  write_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(clock::now() - t_start).count();
}

// The decoder over a shard's unordered pairs in batches, queued without waiting (the progress advances per queued
// batch; on a GPU the queue is a few batches deep at most); the features come to the host in one copy.
PairViewFeatures decode_shard(const FeatureExtractor& fx, const at::Tensor& tokens,
                              const std::vector<std::pair<int64_t, int64_t>>& runs,
                              const std::vector<const Unit*>& run_units, int64_t batch, ExtractSummary& sum,
                              Progress& progress) {
  PairViewFeatures feats{at::empty({0, 2, fx.cam_dim()}), at::empty({0, 2, fx.pts_dim()})};
  std::vector<at::Tensor> cams, ptss;
  for (size_t b = 0; b < runs.size(); b += static_cast<size_t>(batch)) {
    std::vector<std::pair<int64_t, int64_t>> chunk(
        runs.begin() + static_cast<long>(b),
        runs.begin() + static_cast<long>(std::min(runs.size(), b + static_cast<size_t>(batch))));
    auto f = fx.decode_batch(tokens, chunk);
    cams.push_back(f.cam);
    ptss.push_back(f.pts);
    int64_t served = 0;
    for (size_t u = b; u < b + chunk.size(); ++u)
      served += static_cast<int64_t>(run_units[u]->forward.size() + run_units[u]->backward.size());
    sum.decoder_runs += static_cast<int64_t>(chunk.size());
    progress.advance(served);
  }
  if (!cams.empty()) feats = {at::cat(cams, 0).cpu(), at::cat(ptss, 0).cpu()};
  return feats;
}

}  // namespace

ExtractSummary run_extract(const ExtractOptions& o) {
  auto t0 = clock::now();
  ExtractSummary sum;
  std::tie(sum.rank, sum.world) = resolve_rank(o.shard);
  o.validate();
  const Device worker = worker_device(o.device, static_cast<int64_t>(torch::cuda::device_count()));
  if (worker != o.device)
    spdlog::info("extract: worker {}/{} runs on {} (its local rank)", sum.rank, sum.world, worker.str());
  auto device = parse_device(worker);
  auto dtype = choose_compute_dtype(o.dtype, device, "extract");
  const auto resize = o.resize;
  if (!io::image_support_built())
    spdlog::warn("extract: this airalign was built without OpenCV: it reads binary PNM images only (.ppm, .pgm)");
  const auto split = o.split;
  const auto index = load_split(o, split);

  // Only the feature path's weights: the confidence decoder and the pixel and pose heads are never run here.
  auto loaded = pi3::load_pi3(o.weights, o.config, pi3::Precision::make(dtype, device), pi3::Parts::Features);
  spdlog::info("extract: pi3 {} ({} parameters on the feature path, {} left unloaded; config {}), {} on {}", o.weights,
               loaded.stats.parameters, loaded.stats.skipped_parameters, loaded.config.source, dtype_name(dtype),
               device.str());
  if (const int64_t p = loaded.config.config.patch_size; o.image_size % p != 0)
    usage_fail("extract: --image-size {} is not a multiple of the patch size {} of {} (config {})", o.image_size, p,
               o.weights, loaded.config.source);
  FeatureExtractor fx(loaded.model, {o.image_size, o.image_size}, resize);
  const int64_t batch = o.batch > 0 ? o.batch : auto_batch(fx);
  sum.batch = batch;

  const auto plan = make_plan(index, o.shard_pairs);
  const StoreSpec spec = make_spec(o, split, index, plan, fx, loaded, dtype, resize);
  StoreWriter store(o.out, spec);
  sum.shards_total = static_cast<int64_t>(spec.shards.size());
  int64_t pairs_todo = 0;
  const std::vector<Todo> todo = plan_worker(plan, store, sum, pairs_todo);
  spdlog::info("extract: worker {}/{}: {} of {} shards are mine, {} already complete, {} pairs to extract into {}",
               sum.rank, sum.world, sum.shards_mine, sum.shards_total, sum.shards_already, pairs_todo, o.out);

  sum.setup_seconds = seconds_since(t0);
  Progress progress("extract", pairs_todo, "pairs");
  // The images of scene i+1 decode and resize on loader threads while scene i runs on the device, and each shard is
  // assembled and written on a writer thread while the next one runs, so that neither adds to the backbone's time
  // (on a GPU, the CPU work hides behind the kernels). Both are deterministic: the store is byte-identical with any
  // number of loader threads and with --no-overlap, which does both in line (to measure what the overlap saves).
  const int loaders = o.loader_threads > 0 ? o.loader_threads : (device.is_cuda() ? 4 : 1);
  std::atomic<int64_t> decode_ns{0}, write_ns{0};
  // Declared after everything the two tasks use, so that an exception here waits for them before those go away.
  std::future<DecodedScene> next;
  std::future<void> writing;
  auto start_decode = [&](const ScenePlan* sp) {
    next = std::async(o.overlap ? std::launch::async : std::launch::deferred, decode_scene, std::cref(fx),
                      std::cref(index), std::cref(o), loaders, sp, std::ref(decode_ns));
  };
  auto wait_for_writer = [&] {
    if (!writing.valid()) return;
    const auto t_wait = clock::now();
    writing.get();
    sum.store_wait_seconds += seconds_since(t_wait);
  };
  if (!todo.empty()) start_decode(todo.front().sp);
  for (size_t ti = 0; ti < todo.size(); ++ti) {
    const auto& t = todo[ti];
    const ScenePlan& sp = *t.sp;
    auto t_wait = clock::now();
    DecodedScene scene = next.get();
    sum.image_wait_seconds += seconds_since(t_wait);
    if (ti + 1 < todo.size()) start_decode(todo[ti + 1].sp);
    auto t_compute = clock::now();
    at::Tensor tokens;
    if (!scene.imgs.empty()) tokens = fx.encode(at::stack(scene.imgs), batch);
    sum.compute_seconds += seconds_since(t_compute);
    sum.encoder_images += static_cast<int64_t>(scene.imgs.size());
    for (size_t k : t.shards) {
      store.remove_stale_temp(sp.shard_names[k]);
      std::vector<std::pair<int64_t, int64_t>> runs;
      std::vector<const Unit*> run_units;
      ShardData d;
      d.name = sp.shard_names[k];
      d.device = device.str();
      for (const auto& u : sp.shards[k]) {
        auto ba = scene.bad.find(u.a), bb = scene.bad.find(u.b);
        if (ba != scene.bad.end() || bb != scene.bad.end()) {
          const auto& why = ba != scene.bad.end() ? *ba : *bb;
          for (const auto* v : {&u.forward, &u.backward})
            for (size_t i : *v) d.skipped.push_back({index.pairs[i].index, why.first, why.second});
          continue;
        }
        runs.emplace_back(scene.slot.at(u.a), scene.slot.at(u.b));
        run_units.push_back(&u);
      }
      t_compute = clock::now();
      PairViewFeatures feats = decode_shard(fx, tokens, runs, run_units, batch, sum, progress);
      sum.compute_seconds += seconds_since(t_compute);
      int64_t n = 0;
      for (const auto* u : run_units) n += static_cast<int64_t>(u->forward.size() + u->backward.size());
      const auto skipped = static_cast<int64_t>(d.skipped.size());
      wait_for_writer();  // one shard in flight at most
      writing = std::async(o.overlap ? std::launch::async : std::launch::deferred, write_shard, std::cref(index),
                           std::cref(spec), std::ref(store), std::move(d), std::move(feats), std::move(run_units),
                           std::ref(write_ns));
      if (!o.overlap) wait_for_writer();
      progress.advance(skipped);
      ++sum.shards_written;
      sum.pairs_written += n;
      sum.pairs_skipped += skipped;
    }
  }
  wait_for_writer();
  progress.finish();
  sum.seconds = seconds_since(t0);
  sum.pairs_per_second = progress.rate();
  sum.decode_seconds = static_cast<double>(decode_ns.load()) * 1e-9;
  sum.write_seconds = static_cast<double>(write_ns.load()) * 1e-9;
  return sum;
}

}  // namespace airalign::pipeline
