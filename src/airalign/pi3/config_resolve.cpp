// Reading a π³ config off a checkpoint (pi3/config_resolve.h, docs/pi3.md §9).
#include "airalign/pi3/config_resolve.h"

#include <spdlog/spdlog.h>

#include <cmath>
#include <cstring>
#include <map>
#include <optional>
#include <set>

#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors_file.h"
#include "airalign/pi3/layout.h"

namespace airalign::pi3 {

using io::json;

// ---- where a config comes from (docs/pi3.md §9) -------------------------------------------------------------

namespace {

// Dotted leaf keys of a config JSON: {"encoder": {"depth": 24}} -> "encoder.depth" = 24. Arrays are leaves.
void flatten(const json& j, const std::string& prefix, std::map<std::string, json>& out) {
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string k = prefix.empty() ? it.key() : prefix + "." + it.key();
    if (it->is_object())
      flatten(*it, k, out);
    else
      out[k] = *it;
  }
}

// Equal, numbers within `rel` (relative): 1e-6 for ratios read off shapes, the stored dtype's rounding for buffers.
bool same_value(const json& a, const json& b, double rel = 1e-6) {
  if (a.is_number() && b.is_number()) {
    const double x = a.get<double>(), y = b.get<double>();
    return std::abs(x - y) <= rel * std::max(std::abs(x), std::abs(y)) + 1e-12;
  }
  if (a.is_array() && b.is_array() && a.size() == b.size()) {
    for (size_t i = 0; i < a.size(); ++i)
      if (!same_value(a[i], b[i], rel)) return false;
    return true;
  }
  return a == b;
}

// What the checkpoint itself fixes: values read off tensor shapes (and the presence of keys), and the
// image_mean / image_std buffers. Keys whose tensors are missing are left out; the strict load names those.
struct CheckpointFacts {
  std::map<std::string, json> shapes;      // dotted config key -> value
  std::map<std::string, json> buffers;     // image_mean, image_std
  std::map<std::string, double> rounding;  // per buffer: the relative rounding of its stored dtype
  // Per "<section>.mlp_ratio" in shapes: the fc1 width read off the checkpoint and the config key of the block width.
  // A given ratio is checked by the width it builds (mlp_hidden_width), not by equality with hidden / dim: 2.3 on a
  // width of 48 builds 110 hidden units, as the reference does, where 110 / 48 is 2.2917.
  std::map<std::string, std::pair<int64_t, std::string>> hidden;
  std::map<std::string, std::string> notes;  // per key: why the shapes give that value (a gap in the block indices)
};

std::optional<std::vector<double>> values_of(const io::SafetensorsFile& f, const std::string& name) {
  const auto* e = f.find(name);
  if (!e) return std::nullopt;
  std::vector<double> v(static_cast<size_t>(e->numel));
  const uint8_t* p = f.data(*e);
  for (size_t i = 0; i < v.size(); ++i) {
    if (e->dtype == "F64") {
      double d;
      std::memcpy(&d, p + 8 * i, 8);
      v[i] = d;
    } else if (e->dtype == "F32") {
      float x;
      std::memcpy(&x, p + 4 * i, 4);
      v[i] = x;
    } else if (e->dtype == "BF16") {
      uint16_t h;
      std::memcpy(&h, p + 2 * i, 2);
      uint32_t bits = static_cast<uint32_t>(h) << 16;
      float x;
      std::memcpy(&x, &bits, 4);
      v[i] = x;
    } else if (e->dtype == "F16") {  // IEEE half: 1 sign, 5 exponent (bias 15), 10 fraction bits
      uint16_t h;
      std::memcpy(&h, p + 2 * i, 2);
      const int exp = (h >> 10) & 0x1f, frac = h & 0x3ff;
      const double mag = exp == 0    ? std::ldexp(frac, -24)  // subnormal
                         : exp == 31 ? (frac ? std::nan("") : HUGE_VAL)
                                     : std::ldexp(frac | 0x400, exp - 25);
      v[i] = (h & 0x8000) ? -mag : mag;
    } else {
      return std::nullopt;  // an integer buffer: the strict load refuses its dtype
    }
  }
  return v;
}

CheckpointFacts checkpoint_facts(const io::SafetensorsFile& f) {
  CheckpointFacts out;
  auto& s = out.shapes;
  auto shape = [&](const std::string& k) -> const std::vector<int64_t>* {
    const auto* e = f.find(k);
    return e ? &e->shape : nullptr;
  };
  auto dim = [&](const std::string& k, size_t i) -> std::optional<int64_t> {
    const auto* sh = shape(k);
    if (!sh || i >= sh->size()) return std::nullopt;
    return (*sh)[i];
  };
  auto has = [&](const std::string& k) { return f.contains(k); };
  // 1 + the largest N among keys "<prefix>N." (the depth stored under `key`); indices that leave gaps (a stray
  // tensor of block 9 beside blocks 0-3) are noted for the message, so that it names the tensor, not only a depth.
  auto count = [&](const std::string& prefix, const std::string& key) {
    std::map<int64_t, std::string> first_of;  // block index -> one tensor of it
    for (const auto& e : f.tensors()) {
      if (e.name.compare(0, prefix.size(), prefix) != 0) continue;
      size_t p = prefix.size(), q = p;
      while (q < e.name.size() && q - p < 9 && std::isdigit(static_cast<unsigned char>(e.name[q]))) ++q;
      if (q > p && q < e.name.size() && e.name[q] == '.') first_of.emplace(std::stoll(e.name.substr(p, q - p)), e.name);
    }
    const int64_t n = first_of.empty() ? 0 : first_of.rbegin()->first + 1;
    if (static_cast<int64_t>(first_of.size()) != n) {
      int64_t missing = 0;
      while (first_of.count(missing)) ++missing;
      out.notes[key] = fmt::format("blocks {}.. are missing but {} is there", missing, first_of.rbegin()->second);
    }
    return n;
  };
  auto ratio = [&](const std::string& key, int64_t hidden, int64_t width, const std::string& width_key) {
    out.hidden[key] = {hidden, width_key};
    s[key] = mlp_ratio_for(hidden, width);
  };

  const auto patch = dim("encoder.patch_embed.proj.weight", 2);
  const auto enc_dim = dim("encoder.patch_embed.proj.weight", 0);
  if (patch) s["patch_size"] = *patch;
  if (enc_dim) s["encoder.embed_dim"] = *enc_dim;
  if (auto n = dim("encoder.pos_embed", 1); n && *n >= 1) {
    const int64_t slots = *n - 1;
    const auto g = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(slots))));
    if (g <= (int64_t{1} << 31) && g * g == slots) {  // a shape's 2^63 slots would overflow the square
      s["encoder.pos_embed_grid"] = g;
      if (patch) s["encoder.img_size"] = g * *patch;
    }
  }
  if (has("encoder.patch_embed.proj.weight")) {
    s["encoder.depth"] = count("encoder.blocks.", "encoder.depth");
    const bool reg = has("encoder.register_tokens");
    s["encoder.num_register_tokens"] = reg ? dim("encoder.register_tokens", 1).value_or(0) : 0;
    s["encoder.type"] = reg ? "dinov2_vit_reg" : "dinov2_vit";
    s["encoder.layerscale"] = has("encoder.blocks.0.ls1.gamma");
    s["encoder.qkv_bias"] = has("encoder.blocks.0.attn.qkv.bias");
    s["encoder.proj_bias"] = has("encoder.blocks.0.attn.proj.bias");
    s["encoder.ffn_bias"] = has("encoder.blocks.0.mlp.fc1.bias");
    if (auto h = dim("encoder.blocks.0.mlp.fc1.weight", 0); h && enc_dim && *enc_dim > 0)
      ratio("encoder.mlp_ratio", *h, *enc_dim, "encoder.embed_dim");
  }
  const auto dec_dim = dim("decoder.0.norm1.weight", 0);
  if (dec_dim) {
    s["decoder.dim"] = *dec_dim;
    s["decoder.depth"] = count("decoder.", "decoder.depth");
    s["decoder.layerscale"] = has("decoder.0.ls1.gamma");
    const bool qk = has("decoder.0.attn.q_norm.weight");
    s["decoder.qk_norm"] = qk;
    if (auto hd = dim("decoder.0.attn.q_norm.weight", 0); qk && hd && *hd > 0 && *dec_dim % *hd == 0)
      s["decoder.num_heads"] = *dec_dim / *hd;
    if (auto h = dim("decoder.0.mlp.fc1.weight", 0); h && *dec_dim > 0)
      ratio("decoder.mlp_ratio", *h, *dec_dim, "decoder.dim");
    if (auto r = dim("register_token", 2)) s["decoder.num_register_tokens"] = *r;
    if (auto in = dim("point_decoder.projects.weight", 1); in && *dec_dim > 0 && *in % *dec_dim == 0)
      s["decoder.concat_last_n"] = *in / *dec_dim;
  }
  for (const char* n : {"point_decoder", "conf_decoder", "camera_decoder"}) {
    const std::string p = n;
    const auto in = dim(p + ".projects.weight", 1), emb = dim(p + ".projects.weight", 0);
    if (!in || !emb) continue;
    s[p + ".in_dim"] = *in;
    s[p + ".embed_dim"] = *emb;
    s[p + ".depth"] = count(p + ".blocks.", p + ".depth");
    if (auto o = dim(p + ".linear_out.weight", 0)) s[p + ".out_dim"] = *o;
    if (auto h = dim(p + ".blocks.0.mlp.fc1.weight", 0); h && *emb > 0)
      ratio(p + ".mlp_ratio", *h, *emb, p + ".embed_dim");
    s[p + ".layerscale"] = has(p + ".blocks.0.ls1.gamma");
    const bool qk = has(p + ".blocks.0.attn.q_norm.weight");
    s[p + ".qk_norm"] = qk;
    if (auto hd = dim(p + ".blocks.0.attn.q_norm.weight", 0); qk && hd && *hd > 0 && *emb % *hd == 0)
      s[p + ".num_heads"] = *emb / *hd;
  }
  for (auto [head, k] : {std::pair{"point_head", 3}, std::pair{"conf_head", 1}}) {
    const std::string p = head;
    if (auto in = dim(p + ".proj.weight", 1)) s[p + ".in_dim"] = *in;
    if (auto rows = dim(p + ".proj.weight", 0); rows && patch && *patch > 0 && *rows % (*patch * *patch) == 0) {
      s[p + ".output_dim"] = *rows / (*patch * *patch);
      s[p + ".patch_size"] = *patch;
    }
    (void)k;
  }
  if (auto c = dim("camera_head.fc_t.weight", 1)) {
    s["camera_head.dim"] = *c;
    s["camera_head.num_res_blocks"] = count("camera_head.res_conv.", "camera_head.num_res_blocks");
  }
  for (const char* b : {"image_mean", "image_std"})
    if (auto v = values_of(f, b); v && v->size() == 3) {
      out.buffers[b] = *v;
      const auto& dt = f.find(b)->dtype;
      // The stored dtype's relative rounding of the config's values. F64 too allows float32's: a checkpoint
      // converted wholesale (the published one holds float32 buffers) carries 0.485 as 0.48500001430511475.
      out.rounding[b] = dt == "BF16" ? 1.0 / 256 : dt == "F16" ? 1.0 / 1024 : 1e-6;
    }
  return out;
}

// The config values no tensor shape can fix, given what the shapes show: the reason a file without a config is
// refused (docs/pi3.md §9).
std::vector<std::string> unfixed_values(const CheckpointFacts& facts) {
  std::map<std::string, json> all;
  flatten(Pi3Config::full().to_json(), "", all);
  std::vector<std::string> out;
  for (const auto& [k, v] : all) {
    if (facts.shapes.count(k) || facts.buffers.count(k)) continue;
    if (k == "model" || k == "rope.F0") continue;  // a name; unused by RoPE2D
    if (k.size() > 12 && k.compare(k.size() - 12, 12, ".qk_norm_eps") == 0) {
      auto q = facts.shapes.find(k.substr(0, k.size() - 12) + ".qk_norm");
      if (q != facts.shapes.end() && q->second == false) continue;  // no q/k-norm: the eps is not used
    }
    out.push_back(k);
  }
  return out;
}

json origins_of(const std::map<std::string, json>& values, const CheckpointFacts& facts,
                const std::string& given_source) {
  json o = json::object();
  for (const auto& [k, v] : values) {
    json e{{"value", v}};
    if (facts.shapes.count(k)) {
      e["source"] = given_source.empty() ? "shapes" : given_source;
      e["checked"] = true;
    } else if (facts.buffers.count(k)) {
      e["source"] = given_source.empty() ? "checkpoint buffers" : given_source;
      e["checked"] = true;
    } else {
      e["source"] = given_source.empty() ? "unknown" : given_source;
      e["checked"] = false;
    }
    o[k] = e;
  }
  return o;
}

// A given config must agree with everything the checkpoint fixes.
void check_against_facts(const Pi3Config& c, const CheckpointFacts& facts, const std::string& file,
                         const std::string& source) {
  std::map<std::string, json> values;
  flatten(c.to_json(), "", values);
  std::vector<std::string> conflicts;
  for (const auto* m : {&facts.shapes, &facts.buffers})
    for (const auto& [k, fact] : *m) {
      auto it = values.find(k);
      if (auto h = facts.hidden.find(k); m == &facts.shapes && h != facts.hidden.end() && it != values.end()) {
        const auto w = values.find(h->second.second);
        if (it->second.is_number() && w != values.end() && w->second.is_number_integer()) {
          const int64_t built = mlp_hidden_width(w->second.get<int64_t>(), it->second.get<double>());
          if (built != h->second.first)
            conflicts.push_back(
                fmt::format("{}: the config says {}, which builds {} hidden units on {} {}; the "
                            "checkpoint's shapes give {}",
                            k, it->second.dump(), built, h->second.second, w->second.dump(), h->second.first));
          continue;
        }
      }
      const double rel = m == &facts.buffers ? facts.rounding.at(k) : 1e-6;
      if (it == values.end() || !same_value(it->second, fact, rel)) {
        const auto note = facts.notes.find(k);
        conflicts.push_back(fmt::format("{}: the config says {}, the checkpoint's {} {}{}", k,
                                        it == values.end() ? "(none)" : it->second.dump(),
                                        m == &facts.shapes ? "shapes give" : "buffer holds", fact.dump(),
                                        note == facts.notes.end() ? "" : " (" + note->second + ")"));
      }
    }
  if (!conflicts.empty()) {
    std::string list;
    for (const auto& x : conflicts) list += "\n  " + x;
    fail("{}: the pi3 config from {} does not fit this checkpoint:{}", file, source, list);
  }
}

}  // namespace

bool has_published_layout(const io::SafetensorsFile& file) {
  const auto full = checkpoint_layout(Pi3Config::full());
  if (full.tensors.size() != file.tensors().size()) return false;
  for (const auto& [k, shape] : full.tensors) {
    const auto* e = file.find(k);
    if (!e || e->shape != shape) return false;
  }
  return true;
}

ConfigReport describe_config(const std::string& config_path, const io::SafetensorsFile& file) {
  ConfigReport r;
  const auto facts = checkpoint_facts(file);
  // The normalisation that runs is the one the checkpoint's buffers hold (the strict load copies them into the
  // model): the config records those values whenever they differ from the given ones by more than float noise
  // (a bf16 checkpoint rounds 0.485 to 0.484375; a fine-tune may have changed them).
  auto take_buffers = [&](Pi3Config& c) {
    for (auto [key, dst] : {std::pair{"image_mean", &c.image_mean}, std::pair{"image_std", &c.image_std}}) {
      auto it = facts.buffers.find(key);
      if (it != facts.buffers.end() && !same_value(json(*dst), it->second))
        for (size_t i = 0; i < 3; ++i) (*dst)[i] = it->second[i].get<double>();
    }
  };
  auto finish = [&](Pi3Config c, const std::string& source, const std::string& origin_name) {
    check_against_facts(c, facts, file.path(), source);
    take_buffers(c);
    std::map<std::string, json> values;
    flatten(c.to_json(), "", values);
    r.resolved = true;
    r.result = {std::move(c), source, origins_of(values, facts, origin_name)};
    r.origins = r.result.origins;
  };
  if (!config_path.empty()) {
    finish(Pi3Config::from_file(config_path), "--config " + config_path, "config file");
    return r;
  }
  auto meta = file.metadata().find("airalign_config");
  if (meta != file.metadata().end()) {
    const auto what = file.path() + " (__metadata__ airalign_config)";
    finish(Pi3Config::from_json(io::parse_json_strict(meta->second, what), what),
           "checkpoint metadata (airalign_config)", "checkpoint metadata");
    return r;
  }
  if (has_published_layout(file)) {
    // A file with the published keys and shapes is the published architecture; its normalisation is whatever
    // its buffers hold (a fine-tune may have changed them), so those are taken from the file.
    auto c = Pi3Config::full();
    take_buffers(c);
    std::map<std::string, json> values;
    flatten(c.to_json(), "", values);
    auto o = origins_of(values, facts, "");
    for (auto it = o.begin(); it != o.end(); ++it)
      if ((*it)["source"] == "unknown") (*it)["source"] = "published layout";
    r.resolved = true;
    r.result = {std::move(c), "published pi3 layout", o};
    r.origins = o;
    return r;
  }
  std::map<std::string, json> values = facts.shapes;
  for (const auto& [k, v] : facts.buffers) values[k] = v;
  r.unknown = unfixed_values(facts);
  for (const auto& k : r.unknown) values[k] = nullptr;
  r.origins = origins_of(values, facts, "");
  std::string list;
  for (const auto& k : r.unknown) list += (list.empty() ? "" : ", ") + k;
  r.problem = fmt::format(
      "{}: cannot run this pi3 checkpoint without a config: it is not the published pi3 (not exactly its {} tensors "
      "and shapes) and has no \"airalign_config\" metadata, and its tensor shapes do not fix {}; pass --config "
      "CONFIG.json (the schema of docs/pi3.md §8) or store the config in the checkpoint's __metadata__ under "
      "\"airalign_config\" (docs/pi3.md §9)",
      file.path(), checkpoint_layout(Pi3Config::full()).tensors.size(), list);
  return r;
}

ResolvedConfig resolve_config(const std::string& config_path, const io::SafetensorsFile& file) {
  auto r = describe_config(config_path, file);
  if (!r.resolved) throw Error(r.problem);
  return r.result;
}

}  // namespace airalign::pi3
