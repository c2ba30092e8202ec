#include "airalign/features/store.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>
#include <torch/version.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <set>
#include <thread>
#include <unordered_map>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "airalign/features/store_detail.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"

namespace airalign::features {

using io::json;
using namespace detail;
namespace fs = std::filesystem;

namespace {

c10::ScalarType store_scalar(const std::string& d, const std::string& what) {
  check_store_dtype(d, what);
  return d == "f16" ? at::kHalf : at::kFloat;
}

// pairs.tsv and manifest.json are written by every worker of a job, with the same bytes. A worker whose temp file
// was removed as stale by another (below) finds the same bytes in place, and that is as good as its own rename.
void write_shared_file(const std::string& path, const std::string& bytes) {
  try {
    write_file_atomic(path, bytes);
  } catch (const std::exception&) {
    std::error_code ec;
    if (!fs::exists(path, ec) || read_file(path) != bytes) throw;
  }
}

// Once manifest.json is in place (so is pairs.tsv), temp files of the two are leftovers of a killed run, or a
// concurrent worker's identical copy in flight (which write_shared_file lets go). Shard temps are removed shard by
// shard (remove_stale_temp), by the worker that owns the shard.
void remove_manifest_temps(const std::string& dir) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const auto n = e.path().filename().string();
    if (n.rfind(".pairs.tsv.tmp.", 0) == 0 || n.rfind(".manifest.json.tmp.", 0) == 0) {
      spdlog::info("extract: removing {} left by an interrupted run", e.path().string());
      fs::remove(e.path(), ec);
    }
  }
}

// The temps in shards/ of writers killed on this host (is_stale_temp) of the shard files `targets` (e.g.
// "0839-000.safetensors"). The writer clears every shard's when it opens the store: one beside a shard that is
// complete already was never removed (the shard is skipped, not rewritten), and `features check` failed for good.
// A temp is matched by the prefix its target's name gives it (".<temp_stem>.tmp."), not parsed back: a name over
// 120 bytes is hashed in it (common/fs.h).
void remove_stale_shard_temps(const std::string& dir, const std::vector<std::string>& targets) {
  std::map<std::string, const std::string*> by_prefix;
  for (const auto& t : targets) by_prefix.emplace("." + temp_stem(t) + ".tmp.", &t);
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(fs::path(dir) / "shards", ec)) {
    const std::string n = e.path().filename().string();
    for (size_t at = n.find(".tmp."); at != std::string::npos; at = n.find(".tmp.", at + 1)) {
      auto it = by_prefix.find(n.substr(0, at + 5));
      if (it == by_prefix.end()) continue;
      if (is_stale_temp(n, *it->second)) {
        spdlog::info("extract: removing {} left by an interrupted run", e.path().string());
        std::error_code rm;
        fs::remove(e.path(), rm);
      }
      break;
    }
  }
}

std::vector<std::string> shard_file_names(const StoreSpec& spec) {
  std::vector<std::string> v;
  for (const auto& p : spec.shards) v.push_back(p.name + ".safetensors");
  return v;
}

}  // namespace

StoreWriter::StoreWriter(std::string dir, StoreSpec spec) : dir_(std::move(dir)), spec_(std::move(spec)) {
  store_scalar(spec_.store_dtype, dir_);
  std::sort(spec_.pairs.begin(), spec_.pairs.end(),
            [](const PairRow& a, const PairRow& b) { return a.pair_index < b.pair_index; });
  spec_.fingerprint_value = spec_.fingerprint();
  auto mp = manifest_path(dir_);
  std::error_code ec;
  const bool existed = fs::is_directory(dir_, ec);
  if (fs::exists(dir_, ec) && !existed) fail("{}: exists and is not a folder", dir_);
  fs::create_directories(dir_);
  // Held while this worker decides what the folder is and writes pairs.tsv and manifest.json: two workers started
  // at once with other settings would otherwise both find no manifest and both write theirs (the last rename
  // winning, the other's shards then "written for another store").
  FolderLock lock;
  lock.wait_for(dir_);
  // A folder without a manifest is written into only when nothing in it could be lost: empty, or what a first run
  // killed before its manifest leaves (its temp files, an empty shards/, the very pairs.tsv this store writes).
  // Anything else is someone's folder: refused, untouched (pairs.tsv was overwritten before).
  if (!fs::exists(mp, ec) && existed) {
    const auto foreign = [&](const std::string& what) {
      fail(
          "{}: not a feature store (no manifest.json) and not empty ({}): refusing to write into it; use another "
          "--out, or empty it",
          dir_, what);
    };
    std::string tsv;
    for (const auto& e : fs::directory_iterator(dir_)) {
      const std::string n = e.path().filename().string();
      if (n.rfind(".pairs.tsv.tmp.", 0) == 0 || n.rfind(".manifest.json.tmp.", 0) == 0) continue;
      if (n == "shards" && e.is_directory()) {
        for (const auto& sh : fs::directory_iterator(e.path()))
          if (sh.path().filename().string().find(".tmp.") == std::string::npos)
            foreign("shards/" + sh.path().filename().string());
        continue;
      }
      if (n == "pairs.tsv") {
        if (tsv.empty()) tsv = pairs_tsv(spec_);
        if (read_file(e.path().string()) == tsv) continue;
        foreign("a pairs.tsv of other pairs");
      }
      foreign(n);
    }
  }
  fs::create_directories(fs::path(dir_) / "shards");
  if (fs::exists(mp)) {
    StoreSpec old = read_manifest(dir_);
    if (old.settings() != spec_.settings() || old.fp() != spec_.fp()) {
      std::string diff;
      auto a = old.settings(), b = spec_.settings();
      for (auto it = a.begin(); it != a.end(); ++it) {
        if (b.contains(it.key()) && b[it.key()] == it.value()) continue;
        // An object (the selection) names its fields that differ, with both values: "selection.scenes (store
        // [\"0001\",\"0000\"], now [\"0000\",\"0001\"])" says more than "selection".
        if (it.value().is_object() && b.contains(it.key()) && b[it.key()].is_object()) {
          for (auto f = it.value().begin(); f != it.value().end(); ++f)
            if (!b[it.key()].contains(f.key()) || b[it.key()][f.key()] != f.value())
              diff +=
                  fmt::format("{}{}.{} (store {}, now {})", diff.empty() ? "" : ", ", it.key(), f.key(),
                              f.value().dump(), b[it.key()].contains(f.key()) ? b[it.key()][f.key()].dump() : "unset");
          continue;
        }
        diff += (diff.empty() ? "" : ", ") + it.key();
      }
      if (diff.empty()) diff = "the pair selection or shard plan";
      fail(
          "{}: this store was made with other settings ({} differ); refusing to mix features: use another --out "
          "or remove the store",
          dir_, diff);
    }
    remove_manifest_temps(dir_);
    remove_stale_shard_temps(dir_, shard_file_names(spec_));
    return;
  }
  // Test hook: widen the window between finding no manifest and writing one (two workers started at once).
  if (const char* ms = std::getenv("AIRALIGN_TEST_STORE_CREATE_PAUSE_MS"))
    std::this_thread::sleep_for(std::chrono::milliseconds(std::atoi(ms)));
  // pairs.tsv first: a manifest always has its pairs.tsv. Concurrent workers write identical bytes.
  write_shared_file(pairs_path(dir_), pairs_tsv(spec_));
  write_shared_file(mp, spec_.to_manifest().dump(1) + "\n");
  remove_manifest_temps(dir_);
}

bool StoreWriter::shard_complete(const std::string& name) const {
  for (const auto& p : spec_.shards)
    if (p.name == name) {
      std::shared_ptr<io::SafetensorsFile> f;
      return shard_problem(dir_, spec_, p, &f).empty() && shard_content_problem(*f).empty();
    }
  fail("{}: no shard named {} in the plan", dir_, name);
}

void StoreWriter::remove_stale_temp(const std::string& name) const {
  // Only a killed writer's (is_stale_temp): a worker of the same shard still writing it keeps its file (removing it
  // made that worker fail to move it into place), and so does another host's.
  remove_stale_shard_temps(dir_, {name + ".safetensors"});
}

void StoreWriter::write_shard(const ShardData& d) const {
  const ShardPlan* plan = nullptr;
  for (const auto& p : spec_.shards)
    if (p.name == d.name) plan = &p;
  if (!plan) fail("{}: no shard named {} in the plan", dir_, d.name);
  if (d.device.empty()) fail("{}: shard {}: the device that computed it is not given", dir_, d.name);
  const int64_t n = d.pair_index.size(0);
  auto st = store_scalar(spec_.store_dtype, dir_);
  if (d.f_cam.sizes() != at::IntArrayRef{n, spec_.cam_dim} || d.f_pts.sizes() != at::IntArrayRef{n, spec_.pts_dim})
    fail("{}: shard {}: features {} / {} do not match the manifest dims [{}, {}] / [{}, {}]", dir_, d.name,
         c10::str(d.f_cam.sizes()), c10::str(d.f_pts.sizes()), n, spec_.cam_dim, n, spec_.pts_dim);
  io::NamedTensors ts = {{"pair_index", d.pair_index.to(at::kLong).cpu()},
                         {"f_cam", d.f_cam.to(at::kCPU, st)},
                         {"f_pts", d.f_pts.to(at::kCPU, st)}};
  std::vector<int64_t> sk;
  json sk_j = json::array();
  for (const auto& s : d.skipped) {
    sk.push_back(s.pair_index);
    sk_j.push_back({{"pair_index", s.pair_index}, {"image", s.image}, {"reason", s.reason}});
  }
  ts.emplace_back("skipped_pair_index", at::tensor(sk, at::kLong).reshape({static_cast<int64_t>(sk.size())}));
  if (spec_.labels) {
    if (!d.heading.defined() || !d.range.defined()) fail("{}: shard {}: labels missing", dir_, d.name);
    ts.emplace_back("heading", d.heading.to(at::kCPU, at::kDouble));
    ts.emplace_back("range", d.range.to(at::kCPU, at::kDouble));
  }
  auto path = shard_path(dir_, d.name);
  std::map<std::string, std::string> meta = {{"fingerprint", spec_.fp()}, {"shard", d.name},
                                             {"scene", plan->scene},      {"skipped", sk_j.dump()},
                                             {"device", d.device},        {"compute_dtype", spec_.compute_dtype},
                                             {"libtorch", TORCH_VERSION}};
#if AIRALIGN_HAVE_OPENSSL
  {
    // The checksum is computed from the encoded bytes, exactly as a reader will see them.
    auto bytes = io::encode_safetensors(ts);
    uint64_t n_header = 0;
    std::memcpy(&n_header, bytes.data(), 8);
    io::SafetensorsHeader h =
        io::parse_safetensors_header(std::string_view(bytes).substr(8, n_header), bytes.size(), path);
    meta["content_sha256"] =
        shard_content_sha256(h.tensors, reinterpret_cast<const uint8_t*>(bytes.data()) + 8 + n_header);
  }
#endif
  io::write_safetensors(path, ts, meta);
  std::shared_ptr<io::SafetensorsFile> written;
  auto problem = shard_problem(dir_, spec_, *plan, &written);
  if (problem.empty()) problem = shard_content_problem(*written);
  if (!problem.empty()) {
    std::error_code ec;
    fs::remove(path, ec);
    fail("{}: shard {} was not written consistently: {}", dir_, d.name, problem);
  }
}

namespace {

// The tensors of one shard file already checked against the manifest (shard_problem): pair_index, features and
// labels aliasing the mapping, each required finite, then the content checksum; the skipped pairs as the shard's
// metadata records them (pair, image, reason); the device that made it.
ShardData shard_data(const std::shared_ptr<io::SafetensorsFile>& f, const StoreSpec& s, const std::string& name) {
  ShardData d;
  d.name = name;
  auto check_finite = [&](const at::Tensor& x, const char* what) {
    if (x.numel() && !at::isfinite(x).all().item<bool>()) fail("{}: {} holds NaN or infinite values", f->path(), what);
  };
  d.pair_index = io::tensor(*f, "pair_index");
  d.f_cam = io::tensor(*f, "f_cam");
  d.f_pts = io::tensor(*f, "f_pts");
  check_finite(d.f_cam, "f_cam");
  check_finite(d.f_pts, "f_pts");
  if (s.labels) {
    d.heading = io::tensor(*f, "heading");
    d.range = io::tensor(*f, "range");
    check_finite(d.heading, "heading");
    check_finite(d.range, "range");
  }
  auto content = shard_content_problem(*f);
  if (!content.empty()) fail("{}", content);
  auto meta = f->metadata().find("skipped");
  if (meta != f->metadata().end() && !f->values_i64("skipped_pair_index").empty()) {
    auto j = io::parse_json_strict(meta->second, f->path() + " (skipped)");
    for (const auto& e : j)
      d.skipped.push_back({e.value("pair_index", int64_t{-1}), e.value("image", ""), e.value("reason", "")});
  }
  auto dev = f->metadata().find("device");
  if (dev != f->metadata().end()) d.device = dev->second;
  return d;
}

}  // namespace

FeatureTable load_store(const std::string& dir) {
  return load_store(dir, read_manifest(dir));
}

FeatureTable load_store(const std::string& dir, const StoreSpec& spec) {
  FeatureTable t;
  t.spec = spec;
  const auto& s = t.spec;
  std::vector<std::shared_ptr<io::SafetensorsFile>> files;
  int64_t n = 0;
  for (const auto& plan : s.shards) {
    std::shared_ptr<io::SafetensorsFile> f;
    auto problem = shard_problem(dir, s, plan, &f);
    if (!problem.empty())
      fail("{}: {}{}", dir, problem,
           problem.find("missing") != std::string::npos ? " (run extract again to finish the store)" : "");
    n += f->entry("pair_index").shape[0];
    files.push_back(f);
  }
  std::vector<ShardData> shards;
  for (size_t i = 0; i < files.size(); ++i) shards.push_back(shard_data(files[i], s, s.shards[i].name));
  auto st = store_scalar(s.store_dtype, dir);
  t.f_cam = at::empty({n, s.cam_dim}, at::TensorOptions().dtype(st));
  t.f_pts = at::empty({n, s.pts_dim}, at::TensorOptions().dtype(st));
  if (s.labels) {
    t.heading = at::empty({n}, at::kDouble);
    t.range = at::empty({n}, at::kDouble);
  }
  // Rows end up sorted by pair_index: each present pair's position is its rank among the present pairs.
  std::set<int64_t> skipped;
  for (size_t i = 0; i < files.size(); ++i) {
    auto sk = as_set(files[i]->values_i64("skipped_pair_index"));
    skipped.insert(sk.begin(), sk.end());
    t.skipped.insert(t.skipped.end(), shards[i].skipped.begin(), shards[i].skipped.end());
  }
  std::unordered_map<int64_t, int64_t> pos;
  int64_t k = 0;
  for (const auto& r : s.pairs)
    if (!skipped.count(r.pair_index)) {
      pos[r.pair_index] = k++;
      t.rows.push_back(r);
    }
  if (k != n) fail("{}: shards hold {} pairs but pairs.tsv lists {} unskipped pairs", dir, n, k);
  for (const auto& d : shards) {
    const int64_t* p = d.pair_index.data_ptr<int64_t>();
    std::vector<int64_t> dst(static_cast<size_t>(d.pair_index.size(0)));
    for (int64_t i = 0; i < d.pair_index.size(0); ++i) dst[i] = pos.at(p[i]);
    auto idx = at::tensor(dst, at::kLong);
    t.f_cam.index_copy_(0, idx, d.f_cam);
    t.f_pts.index_copy_(0, idx, d.f_pts);
    if (s.labels) {
      t.heading.index_copy_(0, idx, d.heading);
      t.range.index_copy_(0, idx, d.range);
    }
  }
  std::vector<int64_t> ids;
  ids.reserve(t.rows.size());
  for (const auto& r : t.rows) ids.push_back(r.pair_index);
  t.pair_index = at::tensor(ids, at::kLong).reshape({static_cast<int64_t>(ids.size())});
#if AIRALIGN_HAVE_OPENSSL
  std::string sums;  // each checksum was checked against its shard's bytes by shard_data
  for (size_t i = 0; i < files.size(); ++i)
    sums += s.shards[i].name + " " + files[i]->metadata().at("content_sha256") + "\n";
  t.content_sha256 = sha256_bytes(sums);
#endif
  return t;
}

ShardData read_shard(const std::string& dir, const StoreSpec& spec, const std::string& name) {
  const ShardPlan* plan = nullptr;
  for (const auto& p : spec.shards)
    if (p.name == name) plan = &p;
  if (!plan) {
    std::string known;
    for (size_t i = 0; i < spec.shards.size() && i < 5; ++i) known += (i ? ", " : "") + spec.shards[i].name;
    fail("{}: no shard named \"{}\" in its manifest ({} shards: {}{})", dir, name, spec.shards.size(), known,
         spec.shards.size() > 5 ? ", ..." : "");
  }
  std::shared_ptr<io::SafetensorsFile> f;
  auto problem = shard_problem(dir, spec, *plan, &f);
  if (!problem.empty()) fail("{}: {}", dir, problem);
  return shard_data(f, spec, name);
}

ShardData read_shard(const std::string& dir, const std::string& name) {
  return read_shard(dir, read_manifest(dir), name);
}

StoreCheck check_store(const std::string& dir) {
  StoreCheck c;
  StoreSpec s;
  try {
    s = read_manifest(dir);
  } catch (const std::exception& e) {
    c.problems.push_back(describe_exception(e));
    return c;
  }
  c.shards_planned = static_cast<int64_t>(s.shards.size());
  c.pairs_planned = static_cast<int64_t>(s.pairs.size());
  for (const auto& plan : s.shards) {
    std::shared_ptr<io::SafetensorsFile> f;
    auto problem = shard_problem(dir, s, plan, &f);
    if (!problem.empty()) {
      c.problems.push_back(problem);
      continue;
    }
    ++c.shards_complete;
    c.pairs_present += f->entry("pair_index").shape[0];
    c.pairs_skipped += f->entry("skipped_pair_index").shape[0];
    try {
      for (const char* k : {"f_cam", "f_pts"})
        if (!at::isfinite(io::tensor(*f, k)).all().item<bool>())
          c.problems.push_back(fmt::format("{}: {} holds NaN or infinite values", f->path(), k));
      auto content = shard_content_problem(*f);
      if (!content.empty()) c.problems.push_back(content);
    } catch (const std::exception& e) {
      c.problems.push_back(describe_exception(e));
    }
  }
  // stray files: shards not in the plan, temp files of killed runs
  std::set<std::string> names;
  for (const auto& p : s.shards) names.insert(p.name + ".safetensors");
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(fs::path(dir) / "shards", ec)) {
    auto n = e.path().filename().string();
    if (!names.count(n))
      c.problems.push_back(
          fmt::format("{}: not part of the plan ({})", e.path().string(),
                      n.find(".tmp.") != std::string::npos ? "temp file of an interrupted run" : "unknown file"));
  }
  return c;
}

}  // namespace airalign::features
