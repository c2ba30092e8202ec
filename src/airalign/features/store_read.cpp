#include "airalign/features/store_read.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <tuple>
#include <unordered_map>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "airalign/features/store_detail.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/types.h"

namespace airalign::features {

using io::json;
namespace fs = std::filesystem;

namespace detail {
namespace {

const char* const kPairsHeader = "pair_index\tscene\tjson_path\timage_a\timage_b\tshard";

void check_field(const std::string& v, const char* what) {
  if (v.find_first_of("\t\n\r") != std::string::npos)
    fail("feature store: {} \"{}\" contains a tab or line break, which pairs.tsv cannot hold", what, v);
}

}  // namespace

std::set<int64_t> as_set(const std::vector<int64_t>& v) {
  return {v.begin(), v.end()};
}

std::string manifest_path(const std::string& dir) {
  return (fs::path(dir) / "manifest.json").string();
}
std::string pairs_path(const std::string& dir) {
  return (fs::path(dir) / "pairs.tsv").string();
}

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

void check_store_dtype(const std::string& d, const std::string& what) {
  if (d != "f16" && d != "f32") fail("{}: store dtype \"{}\" is not f16 or f32", what, d);
}

std::string shard_problem(const std::string& dir, const StoreSpec& spec, const ShardPlan& plan,
                          std::shared_ptr<io::SafetensorsFile>* out) {
  auto path = shard_path(dir, plan.name);
  std::error_code ec;
  const bool there = fs::exists(path, ec);  // a looping link is a problem of this shard, listed as the others are
  if (ec) return fmt::format("{}: cannot be read: {}", path, ec.message());
  if (!there) return fmt::format("shard {} is missing ({})", plan.name, path);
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
  const auto& sk = f->entry("skipped_pair_index");
  if (sk.dtype != "I64" || sk.shape.size() != 1) return fmt::format("{}: skipped_pair_index must be I64 [m]", path);
  const std::string want = spec.store_dtype == "f16" ? "F16" : "F32";
  for (auto [k, d] : {std::pair{"f_cam", spec.cam_dim}, std::pair{"f_pts", spec.pts_dim}}) {
    const auto& e = f->entry(k);
    if (e.dtype != want) return fmt::format("{}: {} is {}, the manifest says {}", path, k, e.dtype, want);
    if (e.shape != std::vector<int64_t>{n, d})
      return fmt::format("{}: {} has shape {}, expected [{}, {}] (mismatched dims)", path, k, io::format_shape(e.shape),
                         n, d);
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
  auto got = as_set(f->values_i64("pair_index"));
  if (static_cast<int64_t>(got.size()) != n) return fmt::format("{}: pair_index holds duplicates", path);
  auto skipped = as_set(f->values_i64("skipped_pair_index"));
  std::set<int64_t> all = got;
  for (int64_t s : skipped)
    if (!all.insert(s).second) return fmt::format("{}: pair {} is both present and skipped", path, s);
  std::set<int64_t> planned(plan.pair_index.begin(), plan.pair_index.end());
  if (all != planned) {
    if (all.size() != planned.size())
      return fmt::format("{}: holds {} pairs (+{} skipped) but the plan has {} for this shard", path, got.size(),
                         skipped.size(), planned.size());
    // As many pairs as planned, other ones: another shard's file in this one's place (swapped or copied).
    int64_t foreign = -1;
    for (int64_t i : all)
      if (!planned.count(i)) {
        foreign = i;
        break;
      }
    return fmt::format(
        "{}: holds pair {}, which the plan puts in another shard ({} of its {} pairs are not this shard's): another "
        "shard's file in this one's place?",
        path, foreign, std::count_if(all.begin(), all.end(), [&](int64_t i) { return planned.count(i) == 0; }),
        all.size());
  }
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
    buf += e->name + '\0' + e->dtype + '\0' + io::format_shape(e->shape) + '\0';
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

}  // namespace detail

using namespace detail;

json StoreSpec::settings() const {
  return {{"split", split},
          {"feature_recipe", feature_recipe},
          {"recipe", recipe_detail},
          {"image_size", {image_height, image_width}},
          {"resize_method", resize_method},
          {"backbone",
           {{"file", backbone_file},
            {"size", backbone_size},
            {"sha256", backbone_sha256},
            {"config", backbone_config},
            {"config_source", backbone_config_source}}},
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
  s.split = to_string(io::require_choice(j, "split", what, parse_split));
  s.feature_recipe = io::require_string(j, "feature_recipe", what);
  s.recipe_detail = io::require_field(j, "recipe", what);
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
  s.resize_method = to_string(io::require_choice(j, "resize_method", what, parse_resize));
  const auto& b = io::require_field(j, "backbone", what);
  s.backbone_file = io::require_string(b, "file", what + " backbone");
  auto backbone_size = io::require_int(b, "size", what + " backbone");
  if (backbone_size < 0) fail("{} backbone: field \"size\" must be a byte count >= 0, got {}", what, backbone_size);
  s.backbone_size = static_cast<uint64_t>(backbone_size);
  s.backbone_sha256 = io::require_string(b, "sha256", what + " backbone");
  s.backbone_config = io::require_field(b, "config", what + " backbone");
  if (!s.backbone_config.is_object()) fail("{} backbone: field \"config\" must be an object", what);
  s.backbone_config_source = io::require_string(b, "config_source", what + " backbone");
  s.compute_dtype = to_string(io::require_choice(j, "compute_dtype", what, parse_recorded_dtype));
  s.store_dtype = to_string(io::require_choice(j, "store_dtype", what, parse_store_dtype));
  const auto& d = io::require_field(j, "dims", what);
  s.cam_dim = io::require_int(d, "f_cam", what + " dims");
  s.pts_dim = io::require_int(d, "f_pts", what + " dims");
  if (s.cam_dim <= 0 || s.pts_dim <= 0) fail("{}: dims must be positive", what);
  s.labels = io::require_bool(j, "labels", what);
  s.selection = io::require_field(j, "selection", what);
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
  // The counts the manifest states are what pairs.tsv and its shard list hold (no reader relies on them, but a
  // person or script reading the manifest does): a manifest edited by hand is named, not passed as consistent.
  const auto& counts = io::require_field(j, "counts", mp);
  std::set<std::string> scenes;
  for (const auto& p : s.shards) scenes.insert(p.scene);
  for (auto [key, held, where] : {std::tuple{"pairs", s.pairs.size(), "pairs.tsv lists"},
                                  std::tuple{"shards", s.shards.size(), "its shard list has"},
                                  std::tuple{"scenes", scenes.size(), "its shards cover"}}) {
    const int64_t said = io::require_int(counts, key, mp + " counts");
    if (said != static_cast<int64_t>(held))
      fail("{}: counts.{} says {}, but {} {} (an edited or damaged manifest)", mp, key, said, where, held);
  }
  for (size_t i = 0; i < s.shards.size(); ++i) {
    const int64_t said = io::require_int(j["shards"][i], "pairs", mp + " shards");
    if (said != static_cast<int64_t>(s.shards[i].pair_index.size()))
      fail("{}: shard {} says {} pairs, but pairs.tsv puts {} in it (an edited or damaged manifest)", mp,
           s.shards[i].name, said, s.shards[i].pair_index.size());
  }
  auto fp = io::require_string(j, "fingerprint", mp);
  s.fingerprint_value = s.fingerprint();
  if (fp != s.fingerprint_value)
    fail("{}: the manifest and pairs.tsv disagree (fingerprint mismatch): the store was edited or mixed", mp);
  return s;
}

StoreLabels load_store_labels(const std::string& dir) {
  auto s = read_manifest(dir);
  if (!s.labels) fail("{}: this {} store has no labels (heading/range) to compare against", dir, s.split);
  std::map<int64_t, std::pair<double, double>> by_index;
  for (const auto& plan : s.shards) {
    std::shared_ptr<io::SafetensorsFile> f;
    auto problem = shard_problem(dir, s, plan, &f);
    if (!problem.empty()) fail("{}: {}", dir, problem);
    const auto pi = f->values_i64("pair_index");
    const auto h = f->values_f64("heading"), r = f->values_f64("range");
    for (const auto* x : {&h, &r})
      if (!std::all_of(x->begin(), x->end(), [](double v) { return std::isfinite(v); }))
        fail("{}: {} holds NaN or infinite values", f->path(), x == &h ? "heading" : "range");
    auto content = shard_content_problem(*f);
    if (!content.empty()) fail("{}", content);
    for (size_t i = 0; i < pi.size(); ++i) by_index[pi[i]] = {h[i], r[i]};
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

}  // namespace airalign::features
