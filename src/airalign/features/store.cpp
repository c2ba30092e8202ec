#include "airalign/features/store.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <unordered_map>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"

namespace airalign::features {

using io::json;
namespace fs = std::filesystem;

namespace {

const char* kPairsHeader = "pair_index\tscene\tjson_path\timage_a\timage_b\tshard";

std::string manifest_path(const std::string& dir) {
  return (fs::path(dir) / "manifest.json").string();
}
std::string pairs_path(const std::string& dir) {
  return (fs::path(dir) / "pairs.tsv").string();
}

void check_field(const std::string& v, const char* what) {
  if (v.find_first_of("\t\n\r") != std::string::npos)
    fail("feature store: {} \"{}\" contains a tab or line break, which pairs.tsv cannot hold", what, v);
}

// pairs.tsv text for a spec (rows sorted by pair_index, each with its shard name).
std::string pairs_tsv(const StoreSpec& s) {
  std::unordered_map<int64_t, const std::string*> shard_of;
  for (const auto& sh : s.shards)
    for (int64_t p : sh.pair_index) shard_of[p] = &sh.name;
  std::string out = std::string(kPairsHeader) + "\n";
  for (const auto& r : s.pairs) {
    for (const auto* f : {&r.scene, &r.json_path, &r.image_a, &r.image_b}) check_field(*f, "name");
    auto it = shard_of.find(r.pair_index);
    if (it == shard_of.end()) fail("feature store: pair {} is in no shard of the plan", r.pair_index);
    out +=
        fmt::format("{}\t{}\t{}\t{}\t{}\t{}\n", r.pair_index, r.scene, r.json_path, r.image_a, r.image_b, *it->second);
  }
  return out;
}

c10::ScalarType store_scalar(const std::string& d, const std::string& what) {
  if (d == "f16") return at::kHalf;
  if (d == "f32") return at::kFloat;
  fail("{}: store dtype \"{}\" is not f16 or f32", what, d);
}

}  // namespace

json StoreSpec::settings() const {
  return {
      {"split", split},
      {"feature_recipe", feature_recipe},
      {"recipe", recipe_detail},
      {"image_size", {image_height, image_width}},
      {"resize_method", resize_method},
      {"backbone",
       {{"file", backbone_file}, {"size", backbone_size}, {"sha256", backbone_sha256}, {"config", backbone_config}}},
      {"compute_dtype", compute_dtype},
      {"store_dtype", store_dtype},
      {"dims", {{"f_cam", cam_dim}, {"f_pts", pts_dim}}},
      {"labels", labels},
      {"selection", selection}};
}

std::string StoreSpec::fingerprint() const {
  return sha256_bytes(settings().dump() + "\n" + pairs_tsv(*this));
}

const std::string& StoreSpec::fp() const {
  if (fingerprint_value.empty()) fail("feature store: fingerprint not computed (internal error)");
  return fingerprint_value;
}

json StoreSpec::to_manifest() const {
  json j = settings();
  j["format"] = kStoreFormat;
  j["format_version"] = kStoreFormatVersion;
  j["tool_version"] = AIRALIGN_VERSION;
  std::set<std::string> scenes;
  json shards_j = json::array();
  for (const auto& s : shards) {
    scenes.insert(s.scene);
    shards_j.push_back({{"name", s.name}, {"scene", s.scene}, {"pairs", s.pair_index.size()}});
  }
  j["counts"] = {{"pairs", pairs.size()}, {"scenes", scenes.size()}, {"shards", shards.size()}};
  j["shards"] = shards_j;
  j["fingerprint"] = fp();
  return j;
}

StoreSpec StoreSpec::from_manifest(const json& j, const std::string& what) {
  if (!j.is_object()) fail("{}: manifest must be a JSON object", what);
  if (io::get_string(j, "format", "", what) != kStoreFormat) fail("{}: not an airalign feature-store manifest", what);
  auto ver = io::require_int(j, "format_version", what);
  if (ver != kStoreFormatVersion)
    fail("{}: store format version {} is not supported (this airalign reads version {})", what, ver,
         kStoreFormatVersion);
  StoreSpec s;
  s.split = io::require_string(j, "split", what);
  s.feature_recipe = io::require_string(j, "feature_recipe", what);
  s.recipe_detail = j.value("recipe", json::object());
  const auto& is = io::require_field(j, "image_size", what);
  if (!is.is_array() || is.size() != 2 || !is[0].is_number_integer() || !is[1].is_number_integer())
    fail("{}: image_size must be [height, width]", what);
  auto pixels = [](const json& v) {  // to_manifest writes signed integers; huge unsigned ones are refused too
    return !(v.is_number_unsigned() && v.get<uint64_t>() > 1'000'000) && v.get<int64_t>() >= 1 &&
           v.get<int64_t>() <= 1'000'000;
  };
  if (!pixels(is[0]) || !pixels(is[1]))
    fail("{}: image_size must be [height, width] in pixels, positive (up to 1000000), got {}", what, is.dump());
  s.image_height = is[0].get<int64_t>();
  s.image_width = is[1].get<int64_t>();
  s.resize_method = io::require_string(j, "resize_method", what);
  const auto& b = io::require_field(j, "backbone", what);
  s.backbone_file = io::require_string(b, "file", what + " backbone");
  auto backbone_size = io::require_int(b, "size", what + " backbone");
  if (backbone_size < 0) fail("{} backbone: field \"size\" must be a byte count >= 0, got {}", what, backbone_size);
  s.backbone_size = static_cast<uint64_t>(backbone_size);
  s.backbone_sha256 = io::require_string(b, "sha256", what + " backbone");
  s.backbone_config = b.value("config", json::object());
  s.compute_dtype = io::require_string(j, "compute_dtype", what);
  s.store_dtype = io::require_string(j, "store_dtype", what);
  store_scalar(s.store_dtype, what);
  const auto& d = io::require_field(j, "dims", what);
  s.cam_dim = io::require_int(d, "f_cam", what + " dims");
  s.pts_dim = io::require_int(d, "f_pts", what + " dims");
  if (s.cam_dim <= 0 || s.pts_dim <= 0) fail("{}: dims must be positive", what);
  s.labels = io::require_bool(j, "labels", what);
  s.selection = j.value("selection", json::object());
  const auto& sh = io::require_field(j, "shards", what);
  if (!sh.is_array()) fail("{}: shards must be a list", what);
  for (const auto& e : sh) {
    ShardPlan p;
    p.name = io::require_string(e, "name", what + " shards");
    p.scene = io::require_string(e, "scene", what + " shards");
    if (p.name.empty() || p.name.find('/') != std::string::npos || p.name[0] == '.')
      fail("{}: bad shard name \"{}\"", what, p.name);
    s.shards.push_back(std::move(p));
  }
  return s;
}

std::string shard_path(const std::string& dir, const std::string& name) {
  return (fs::path(dir) / "shards" / (name + ".safetensors")).string();
}

std::vector<PairRow> read_pairs_tsv(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) fail("{}: cannot open", path);
  std::ostringstream text;
  text << f.rdbuf();
  return parse_pairs_tsv(text.str(), path);
}

std::vector<PairRow> parse_pairs_tsv(std::string_view text, const std::string& path) {
  std::istringstream in{std::string(text)};
  std::string line;
  if (!std::getline(in, line) || line != kPairsHeader)
    fail("{}: line 1: expected the header \"{}\"", path, kPairsHeader);
  std::vector<PairRow> rows;
  int64_t ln = 1;
  while (std::getline(in, line)) {
    ++ln;
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string x;
    while (std::getline(ss, x, '\t')) f.push_back(x);
    if (f.size() != 6) fail("{}: line {}: expected 6 tab-separated fields, got {}", path, ln, f.size());
    PairRow r;
    try {
      size_t used = 0;
      r.pair_index = std::stoll(f[0], &used);
      if (used != f[0].size() || r.pair_index < 0) throw std::invalid_argument("x");
    } catch (const std::exception&) {
      fail("{}: line {}: pair_index \"{}\" is not a non-negative integer", path, ln, f[0]);
    }
    r.scene = f[1];
    r.json_path = f[2];
    r.image_a = f[3];
    r.image_b = f[4];
    if (!rows.empty() && r.pair_index <= rows.back().pair_index)
      fail("{}: line {}: pair_index {} is not increasing", path, ln, r.pair_index);
    rows.push_back(std::move(r));
  }
  return rows;
}

namespace {

// pairs.tsv with the shard column, used to rebuild the plan.
void read_plan(const std::string& dir, StoreSpec& s) {
  auto path = pairs_path(dir);
  s.pairs = read_pairs_tsv(path);
  std::unordered_map<std::string, size_t> idx;
  for (size_t i = 0; i < s.shards.size(); ++i) idx[s.shards[i].name] = i;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  for (const auto& r : s.pairs) {
    std::getline(in, line);
    auto name = line.substr(line.rfind('\t') + 1);
    auto it = idx.find(name);
    if (it == idx.end())
      fail("{}: pair {} names shard \"{}\", which the manifest does not list", path, r.pair_index, name);
    s.shards[it->second].pair_index.push_back(r.pair_index);
  }
}

}  // namespace

StoreSpec read_manifest(const std::string& dir) {
  auto mp = manifest_path(dir);
  if (!fs::exists(mp)) fail("{}: not a feature store (no manifest.json)", dir);
  auto j = io::read_json_file(mp);
  auto s = StoreSpec::from_manifest(j, mp);
  read_plan(dir, s);
  auto fp = io::require_string(j, "fingerprint", mp);
  s.fingerprint_value = s.fingerprint();
  if (fp != s.fingerprint_value)
    fail("{}: the manifest and pairs.tsv disagree (fingerprint mismatch): the store was edited or mixed", mp);
  return s;
}

namespace {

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

}  // namespace

StoreWriter::StoreWriter(std::string dir, StoreSpec spec) : dir_(std::move(dir)), spec_(std::move(spec)) {
  store_scalar(spec_.store_dtype, dir_);
  std::sort(spec_.pairs.begin(), spec_.pairs.end(),
            [](const PairRow& a, const PairRow& b) { return a.pair_index < b.pair_index; });
  spec_.fingerprint_value = spec_.fingerprint();
  fs::create_directories(fs::path(dir_) / "shards");
  auto mp = manifest_path(dir_);
  if (fs::exists(mp)) {
    StoreSpec old = read_manifest(dir_);
    if (old.settings() != spec_.settings() || old.fp() != spec_.fp()) {
      std::string diff;
      auto a = old.settings(), b = spec_.settings();
      for (auto it = a.begin(); it != a.end(); ++it)
        if (!b.contains(it.key()) || b[it.key()] != it.value()) diff += (diff.empty() ? "" : ", ") + it.key();
      if (diff.empty()) diff = "the pair selection or shard plan";
      fail(
          "{}: this store was made with other settings ({} differ); refusing to mix features: use another --out "
          "or remove the store",
          dir_, diff);
    }
    remove_manifest_temps(dir_);
    return;
  }
  // pairs.tsv first: a manifest always has its pairs.tsv. Concurrent workers write identical bytes.
  write_shared_file(pairs_path(dir_), pairs_tsv(spec_));
  write_shared_file(mp, spec_.to_manifest().dump(1) + "\n");
  remove_manifest_temps(dir_);
}

namespace {

std::set<int64_t> as_set(const at::Tensor& t) {
  std::set<int64_t> s;
  if (!t.defined()) return s;
  auto c = t.contiguous();
  const int64_t* p = c.data_ptr<int64_t>();
  for (int64_t i = 0; i < c.numel(); ++i) s.insert(p[i]);
  return s;
}

// Validates one shard file against the spec; returns an empty string when it is complete and consistent.
std::string shard_problem(const std::string& dir, const StoreSpec& spec, const ShardPlan& plan,
                          std::shared_ptr<io::SafetensorsFile>* out = nullptr) {
  auto path = shard_path(dir, plan.name);
  if (!fs::exists(path)) return fmt::format("shard {} is missing ({})", plan.name, path);
  std::shared_ptr<io::SafetensorsFile> f;
  try {
    f = io::SafetensorsFile::open(path);
  } catch (const std::exception& e) {
    return describe_exception(e);
  }
  auto fp = f->metadata().find("fingerprint");
  if (fp == f->metadata().end() || fp->second != spec.fp())
    return fmt::format("{}: written for another store (fingerprint differs from the manifest's)", path);
  for (const char* k : {"pair_index", "f_cam", "f_pts", "skipped_pair_index"})
    if (!f->contains(k)) return fmt::format("{}: no tensor \"{}\"", path, k);
  const auto& pi = f->entry("pair_index");
  if (pi.dtype != "I64" || pi.shape.size() != 1) return fmt::format("{}: pair_index must be I64 [n]", path);
  const int64_t n = pi.shape[0];
  const std::string want = spec.store_dtype == "f16" ? "F16" : "F32";
  for (auto [k, d] : {std::pair{"f_cam", spec.cam_dim}, std::pair{"f_pts", spec.pts_dim}}) {
    const auto& e = f->entry(k);
    if (e.dtype != want) return fmt::format("{}: {} is {}, the manifest says {}", path, k, e.dtype, want);
    if (e.shape != std::vector<int64_t>{n, d})
      return fmt::format("{}: {} has shape {}, expected [{}, {}] (mismatched dims)", path, k,
                         c10::str(c10::IntArrayRef(e.shape)), n, d);
  }
  for (const char* k : {"heading", "range"}) {
    if (spec.labels != f->contains(k))
      return fmt::format("{}: labels {} but the manifest says labels={}", path, f->contains(k) ? "present" : "absent",
                         spec.labels);
    if (spec.labels) {
      const auto& e = f->entry(k);
      if (e.dtype != "F64" || e.shape != std::vector<int64_t>{n})
        return fmt::format("{}: {} must be F64 [{}]", path, k, n);
    }
  }
  auto got = as_set(f->tensor("pair_index"));
  if (static_cast<int64_t>(got.size()) != n) return fmt::format("{}: pair_index holds duplicates", path);
  auto skipped = as_set(f->tensor("skipped_pair_index"));
  std::set<int64_t> all = got;
  for (int64_t s : skipped)
    if (!all.insert(s).second) return fmt::format("{}: pair {} is both present and skipped", path, s);
  std::set<int64_t> planned(plan.pair_index.begin(), plan.pair_index.end());
  if (all != planned)
    return fmt::format("{}: holds {} pairs (+{} skipped) but the plan has {} for this shard", path, got.size(),
                       skipped.size(), planned.size());
  if (out) *out = f;
  return "";
}

// SHA-256 over the shard's tensors in name order (name, dtype, shape, raw bytes of each), recorded in the shard's
// metadata as content_sha256. The safetensors rules catch a truncated or re-laid-out shard; this catches a flipped
// byte inside the data, which no structural check can see.
// `data` is the start of the data section the entries' offsets refer to.
std::string shard_content_sha256(const std::vector<io::TensorEntry>& tensors, const uint8_t* data) {
  std::vector<const io::TensorEntry*> es;
  for (const auto& e : tensors) es.push_back(&e);
  std::sort(es.begin(), es.end(), [](const auto* a, const auto* b) { return a->name < b->name; });
  std::string buf;
  for (const auto* e : es) {
    buf += e->name + '\0' + e->dtype + '\0' + c10::str(c10::IntArrayRef(e->shape)) + '\0';
    buf.append(reinterpret_cast<const char*>(data + e->begin), e->end - e->begin);
  }
  return sha256_bytes(buf);
}
std::string shard_content_sha256(const io::SafetensorsFile& f) {
  // data(e) - e.begin is the data section's start (no byte is read there when the section is empty).
  const uint8_t* base = f.tensors().empty() ? nullptr : f.data(f.tensors().front()) - f.tensors().front().begin;
  return shard_content_sha256(f.tensors(), base);
}

// "" when the shard's content checksum matches, else the problem (a build without OpenSSL cannot check).
std::string shard_content_problem(const io::SafetensorsFile& f) {
#if AIRALIGN_HAVE_OPENSSL
  auto it = f.metadata().find("content_sha256");
  if (it == f.metadata().end())
    return fmt::format(
        "{}: no content checksum (content_sha256) in its metadata: not written by this airalign's "
        "extract; run extract again",
        f.path());
  if (it->second != shard_content_sha256(f))
    return fmt::format(
        "{}: content checksum mismatch: the shard's data was modified or corrupted after it was "
        "written; delete it and run extract again",
        f.path());
#else
  (void)f;
#endif
  return "";
}

}  // namespace

bool StoreWriter::shard_complete(const std::string& name) const {
  for (const auto& p : spec_.shards)
    if (p.name == name) {
      std::shared_ptr<io::SafetensorsFile> f;
      return shard_problem(dir_, spec_, p, &f).empty() && shard_content_problem(*f).empty();
    }
  fail("{}: no shard named {} in the plan", dir_, name);
}

void StoreWriter::remove_stale_temp(const std::string& name) const {
  const std::string prefix = "." + name + ".safetensors.tmp.";
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(fs::path(dir_) / "shards", ec)) {
    auto n = e.path().filename().string();
    if (n.compare(0, prefix.size(), prefix) == 0) {
      spdlog::info("extract: removing {} left by an interrupted run", e.path().string());
      fs::remove(e.path(), ec);
    }
  }
}

void StoreWriter::write_shard(const ShardData& d) const {
  const ShardPlan* plan = nullptr;
  for (const auto& p : spec_.shards)
    if (p.name == d.name) plan = &p;
  if (!plan) fail("{}: no shard named {} in the plan", dir_, d.name);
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
  std::map<std::string, std::string> meta = {
      {"fingerprint", spec_.fp()}, {"shard", d.name}, {"scene", plan->scene}, {"skipped", sk_j.dump()}};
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

FeatureTable load_store(const std::string& dir) {
  FeatureTable t;
  t.spec = read_manifest(dir);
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
    auto sk = as_set(files[i]->tensor("skipped_pair_index"));
    skipped.insert(sk.begin(), sk.end());
    auto meta = files[i]->metadata().find("skipped");
    if (meta != files[i]->metadata().end() && !sk.empty()) {
      auto j = io::parse_json_strict(meta->second, files[i]->path() + " (skipped)");
      for (const auto& e : j)
        t.skipped.push_back({e.value("pair_index", int64_t{-1}), e.value("image", ""), e.value("reason", "")});
    }
  }
  std::unordered_map<int64_t, int64_t> pos;
  int64_t k = 0;
  for (const auto& r : s.pairs)
    if (!skipped.count(r.pair_index)) {
      pos[r.pair_index] = k++;
      t.rows.push_back(r);
    }
  if (k != n) fail("{}: shards hold {} pairs but pairs.tsv lists {} unskipped pairs", dir, n, k);
  for (const auto& f : files) {
    auto pi = f->tensor("pair_index");
    const int64_t* p = pi.data_ptr<int64_t>();
    std::vector<int64_t> dst(static_cast<size_t>(pi.size(0)));
    for (int64_t i = 0; i < pi.size(0); ++i) dst[i] = pos.at(p[i]);
    auto idx = at::tensor(dst, at::kLong);
    auto check_finite = [&](const at::Tensor& x, const char* name) {
      if (x.numel() && !at::isfinite(x).all().item<bool>())
        fail("{}: {} holds NaN or infinite values", f->path(), name);
    };
    auto fc = f->tensor("f_cam"), fp = f->tensor("f_pts");
    check_finite(fc, "f_cam");
    check_finite(fp, "f_pts");
    t.f_cam.index_copy_(0, idx, fc);
    t.f_pts.index_copy_(0, idx, fp);
    if (s.labels) {
      auto h = f->tensor("heading"), r = f->tensor("range");
      check_finite(h, "heading");
      check_finite(r, "range");
      t.heading.index_copy_(0, idx, h);
      t.range.index_copy_(0, idx, r);
    }
    auto content = shard_content_problem(*f);
    if (!content.empty()) fail("{}", content);
  }
  std::vector<int64_t> ids;
  ids.reserve(t.rows.size());
  for (const auto& r : t.rows) ids.push_back(r.pair_index);
  t.pair_index = at::tensor(ids, at::kLong).reshape({static_cast<int64_t>(ids.size())});
  return t;
}

StoreLabels load_store_labels(const std::string& dir) {
  auto s = read_manifest(dir);
  if (!s.labels) fail("{}: this {} store has no labels (heading/range) to compare against", dir, s.split);
  std::map<int64_t, std::pair<double, double>> by_index;
  for (const auto& plan : s.shards) {
    std::shared_ptr<io::SafetensorsFile> f;
    auto problem = shard_problem(dir, s, plan, &f);
    if (!problem.empty()) fail("{}: {}", dir, problem);
    auto pi = f->tensor("pair_index"), h = f->tensor("heading"), r = f->tensor("range");
    for (auto [x, name] : {std::pair{h, "heading"}, std::pair{r, "range"}})
      if (x.numel() && !at::isfinite(x).all().item<bool>())
        fail("{}: {} holds NaN or infinite values", f->path(), name);
    auto content = shard_content_problem(*f);
    if (!content.empty()) fail("{}", content);
    for (int64_t i = 0; i < pi.size(0); ++i)
      by_index[pi[i].item<int64_t>()] = {h[i].item<double>(), r[i].item<double>()};
  }
  StoreLabels out;
  size_t line = 1;
  std::unordered_map<int64_t, size_t> line_of;
  for (const auto& r : s.pairs) line_of[r.pair_index] = ++line;
  for (const auto& [i, hr] : by_index) {
    out.pair_index.push_back(i);
    out.heading.push_back(hr.first);
    out.range.push_back(hr.second);
    out.tsv_line.push_back(line_of.at(i));
  }
  return out;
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
        if (!at::isfinite(f->tensor(k)).all().item<bool>())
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
