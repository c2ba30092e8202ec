#include "airalign/pi3/config.h"

#include <spdlog/spdlog.h>

#include <cmath>
#include <map>
#include <regex>
#include <set>

#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors_file.h"

namespace airalign::pi3 {

using io::json;

namespace {

const json& section(const json& j, const char* key, const std::string& what) {
  const auto& s = io::require_field(j, key, what);
  if (!s.is_object()) fail("{}: \"{}\" must be an object", what, key);
  return s;
}

void read_td(const json& j, TransformerDecoderConfig& c, const std::string& what) {
  c.in_dim = io::get_int(j, "in_dim", c.in_dim, what);
  c.embed_dim = io::get_int(j, "embed_dim", c.embed_dim, what);
  c.depth = io::get_int(j, "depth", c.depth, what);
  c.num_heads = io::get_int(j, "num_heads", c.num_heads, what);
  c.mlp_ratio = io::get_number(j, "mlp_ratio", c.mlp_ratio, what);
  c.out_dim = io::get_int(j, "out_dim", c.out_dim, what);
  c.layerscale = io::get_bool(j, "layerscale", c.layerscale, what);
  c.qk_norm = io::get_bool(j, "qk_norm", c.qk_norm, what);
  c.qk_norm_eps = io::get_number(j, "qk_norm_eps", c.qk_norm_eps, what);
  c.ln_eps = io::get_number(j, "ln_eps", c.ln_eps, what);
}

json td_json(const TransformerDecoderConfig& c) {
  return {{"in_dim", c.in_dim},         {"embed_dim", c.embed_dim}, {"depth", c.depth},
          {"num_heads", c.num_heads},   {"mlp_ratio", c.mlp_ratio}, {"out_dim", c.out_dim},
          {"layerscale", c.layerscale}, {"qk_norm", c.qk_norm},     {"qk_norm_eps", c.qk_norm_eps},
          {"ln_eps", c.ln_eps}};
}

void read_head(const json& j, PointHeadConfig& c, const std::string& what) {
  c.in_dim = io::get_int(j, "in_dim", c.in_dim, what);
  c.output_dim = io::get_int(j, "output_dim", c.output_dim, what);
  c.patch_size = io::get_int(j, "patch_size", c.patch_size, what);
}

std::array<double, 3> read3(const json& j, const char* key, std::array<double, 3> def, const std::string& what) {
  if (!j.contains(key)) return def;
  const auto& a = j.at(key);
  if (!a.is_array() || a.size() != 3) fail("{}: \"{}\" must be a list of 3 numbers", what, key);
  std::array<double, 3> out{};
  for (size_t i = 0; i < 3; ++i) {
    if (!a[i].is_number()) fail("{}: \"{}\" must be a list of 3 numbers", what, key);
    out[i] = a[i].get<double>();
  }
  return out;
}

}  // namespace

Pi3Config Pi3Config::from_json(const json& j, const std::string& what) {
  if (!j.is_object()) fail("{}: a pi3 config must be a JSON object", what);
  Pi3Config c;
  c.model = io::get_string(j, "model", c.model, what);
  c.patch_size = io::get_int(j, "patch_size", c.patch_size, what);
  c.image_mean = read3(j, "image_mean", c.image_mean, what);
  c.image_std = read3(j, "image_std", c.image_std, what);

  const auto& e = section(j, "encoder", what);
  auto ew = what + " encoder";
  c.encoder.type = io::get_string(e, "type", c.encoder.type, ew);
  c.encoder.img_size = io::get_int(e, "img_size", c.encoder.img_size, ew);
  c.encoder.pos_embed_grid = io::get_int(e, "pos_embed_grid", c.encoder.img_size / c.patch_size, ew);
  c.encoder.embed_dim = io::get_int(e, "embed_dim", c.encoder.embed_dim, ew);
  c.encoder.depth = io::get_int(e, "depth", c.encoder.depth, ew);
  c.encoder.num_heads = io::get_int(e, "num_heads", c.encoder.num_heads, ew);
  c.encoder.mlp_ratio = io::get_number(e, "mlp_ratio", c.encoder.mlp_ratio, ew);
  c.encoder.num_register_tokens = io::get_int(e, "num_register_tokens", c.encoder.num_register_tokens, ew);
  c.encoder.layerscale = io::get_bool(e, "layerscale", c.encoder.layerscale, ew);
  c.encoder.qkv_bias = io::get_bool(e, "qkv_bias", c.encoder.qkv_bias, ew);
  c.encoder.proj_bias = io::get_bool(e, "proj_bias", c.encoder.proj_bias, ew);
  c.encoder.ffn_bias = io::get_bool(e, "ffn_bias", c.encoder.ffn_bias, ew);
  c.encoder.ln_eps = io::get_number(e, "ln_eps", c.encoder.ln_eps, ew);
  c.encoder.interpolate_antialias = io::get_bool(e, "interpolate_antialias", c.encoder.interpolate_antialias, ew);
  c.encoder.interpolate_offset = io::get_number(e, "interpolate_offset", c.encoder.interpolate_offset, ew);
  c.encoder.interpolate_mode = io::get_string(e, "interpolate_mode", c.encoder.interpolate_mode, ew);

  const auto& d = section(j, "decoder", what);
  auto dw = what + " decoder";
  c.decoder.dim = io::get_int(d, "dim", c.decoder.dim, dw);
  c.decoder.depth = io::get_int(d, "depth", c.decoder.depth, dw);
  c.decoder.num_heads = io::get_int(d, "num_heads", c.decoder.num_heads, dw);
  c.decoder.mlp_ratio = io::get_number(d, "mlp_ratio", c.decoder.mlp_ratio, dw);
  c.decoder.layerscale = io::get_bool(d, "layerscale", c.decoder.layerscale, dw);
  c.decoder.qk_norm = io::get_bool(d, "qk_norm", c.decoder.qk_norm, dw);
  c.decoder.qk_norm_eps = io::get_number(d, "qk_norm_eps", c.decoder.qk_norm_eps, dw);
  c.decoder.ln_eps = io::get_number(d, "ln_eps", c.decoder.ln_eps, dw);
  c.decoder.num_register_tokens = io::get_int(d, "num_register_tokens", c.decoder.num_register_tokens, dw);
  c.decoder.even_blocks = io::get_string(d, "even_blocks", c.decoder.even_blocks, dw);
  c.decoder.odd_blocks = io::get_string(d, "odd_blocks", c.decoder.odd_blocks, dw);
  c.decoder.concat_last_n = io::get_int(d, "concat_last_n", c.decoder.concat_last_n, dw);

  if (j.contains("rope")) {
    const auto& r = section(j, "rope", what);
    auto rw = what + " rope";
    c.rope.freq = io::get_number(r, "freq", c.rope.freq, rw);
    c.rope.F0 = io::get_number(r, "F0", c.rope.F0, rw);
    c.rope.pos_shift = io::get_int(r, "pos_shift", c.rope.pos_shift, rw);
    c.rope.special_token_pos = io::get_int(r, "special_token_pos", c.rope.special_token_pos, rw);
  }
  read_td(section(j, "point_decoder", what), c.point_decoder, what + " point_decoder");
  read_td(section(j, "conf_decoder", what), c.conf_decoder, what + " conf_decoder");
  read_td(section(j, "camera_decoder", what), c.camera_decoder, what + " camera_decoder");
  read_head(section(j, "point_head", what), c.point_head, what + " point_head");
  read_head(section(j, "conf_head", what), c.conf_head, what + " conf_head");
  const auto& ch = section(j, "camera_head", what);
  c.camera_head.dim = io::get_int(ch, "dim", c.camera_head.dim, what + " camera_head");
  c.camera_head.num_res_blocks = io::get_int(ch, "num_res_blocks", c.camera_head.num_res_blocks, what + " camera_head");
  c.validate(what);
  return c;
}

Pi3Config Pi3Config::small() {
  Pi3Config c;
  c.model = "pi3_small";
  c.encoder.embed_dim = 64;
  c.encoder.depth = 2;
  c.encoder.num_heads = 4;
  c.decoder.dim = 64;
  c.decoder.depth = 4;
  c.decoder.num_heads = 4;
  for (auto* td : {&c.point_decoder, &c.conf_decoder, &c.camera_decoder}) {
    td->in_dim = 128;
    td->embed_dim = 48;
    td->depth = 2;
    td->num_heads = 4;
    td->out_dim = 40;
  }
  c.camera_decoder.out_dim = 32;
  c.point_head.in_dim = 40;
  c.conf_head.in_dim = 40;
  c.camera_head.dim = 32;
  c.validate("small pi3 config");
  return c;
}

Pi3Config Pi3Config::from_file(const std::string& path) {
  return from_json(io::read_json_file(path), path);
}

json Pi3Config::to_json() const {
  const auto& e = encoder;
  const auto& d = decoder;
  return {
      {"model", model},
      {"patch_size", patch_size},
      {"image_mean", image_mean},
      {"image_std", image_std},
      {"encoder",
       {{"type", e.type},
        {"img_size", e.img_size},
        {"pos_embed_grid", e.pos_embed_grid},
        {"embed_dim", e.embed_dim},
        {"depth", e.depth},
        {"num_heads", e.num_heads},
        {"mlp_ratio", e.mlp_ratio},
        {"num_register_tokens", e.num_register_tokens},
        {"layerscale", e.layerscale},
        {"qkv_bias", e.qkv_bias},
        {"proj_bias", e.proj_bias},
        {"ffn_bias", e.ffn_bias},
        {"ln_eps", e.ln_eps},
        {"interpolate_antialias", e.interpolate_antialias},
        {"interpolate_offset", e.interpolate_offset},
        {"interpolate_mode", e.interpolate_mode}}},
      {"decoder",
       {{"dim", d.dim},
        {"depth", d.depth},
        {"num_heads", d.num_heads},
        {"mlp_ratio", d.mlp_ratio},
        {"layerscale", d.layerscale},
        {"qk_norm", d.qk_norm},
        {"qk_norm_eps", d.qk_norm_eps},
        {"ln_eps", d.ln_eps},
        {"num_register_tokens", d.num_register_tokens},
        {"even_blocks", d.even_blocks},
        {"odd_blocks", d.odd_blocks},
        {"concat_last_n", d.concat_last_n}}},
      {"rope",
       {{"freq", rope.freq},
        {"F0", rope.F0},
        {"pos_shift", rope.pos_shift},
        {"special_token_pos", rope.special_token_pos}}},
      {"point_decoder", td_json(point_decoder)},
      {"conf_decoder", td_json(conf_decoder)},
      {"camera_decoder", td_json(camera_decoder)},
      {"point_head",
       {{"in_dim", point_head.in_dim}, {"output_dim", point_head.output_dim}, {"patch_size", point_head.patch_size}}},
      {"conf_head",
       {{"in_dim", conf_head.in_dim}, {"output_dim", conf_head.output_dim}, {"patch_size", conf_head.patch_size}}},
      {"camera_head", {{"dim", camera_head.dim}, {"num_res_blocks", camera_head.num_res_blocks}}},
  };
}

void Pi3Config::validate(const std::string& what) const {
  auto positive = [&](int64_t v, const char* name) {
    if (v <= 0) fail("{}: {} must be positive, got {}", what, name, v);
  };
  auto heads_ok = [&](int64_t dim, int64_t heads, const char* name, bool rope) {
    positive(dim, name);
    positive(heads, name);
    if (dim % heads != 0) fail("{}: {} dim {} is not divisible by its {} heads", what, name, dim, heads);
    if (rope && (dim / heads) % 4 != 0)
      fail("{}: {} head dim {} must be a multiple of 4 for 2D RoPE", what, name, dim / heads);
  };
  positive(patch_size, "patch_size");
  if (encoder.type != "dinov2_vit_reg" && encoder.type != "dinov2_vit")
    fail("{}: encoder type \"{}\" is not supported (dinov2_vit_reg)", what, encoder.type);
  heads_ok(encoder.embed_dim, encoder.num_heads, "encoder", false);
  positive(encoder.depth, "encoder depth");
  positive(encoder.pos_embed_grid, "encoder pos_embed_grid");
  if (encoder.num_register_tokens < 0) fail("{}: encoder num_register_tokens must be >= 0", what);
  if (encoder.interpolate_mode != "bicubic" && encoder.interpolate_mode != "bilinear")
    fail("{}: encoder interpolate_mode \"{}\" is not supported (bicubic, bilinear)", what, encoder.interpolate_mode);
  heads_ok(decoder.dim, decoder.num_heads, "decoder", true);
  positive(decoder.depth, "decoder depth");
  if (decoder.dim != encoder.embed_dim)
    fail("{}: decoder dim {} must equal encoder embed_dim {} (pi3 has no projection between them)", what, decoder.dim,
         encoder.embed_dim);
  for (const auto* kind : {&decoder.even_blocks, &decoder.odd_blocks})
    if (*kind != "frame" && *kind != "global")
      fail("{}: decoder block kind \"{}\" must be \"frame\" or \"global\"", what, *kind);
  if (decoder.num_register_tokens < 0) fail("{}: decoder num_register_tokens must be >= 0", what);
  if (decoder.concat_last_n < 1 || decoder.concat_last_n > decoder.depth)
    fail("{}: decoder concat_last_n {} must be in 1..depth ({})", what, decoder.concat_last_n, decoder.depth);
  if (!(rope.freq > 0)) fail("{}: rope freq must be positive", what);
  if (rope.pos_shift < 0 || rope.special_token_pos < 0) fail("{}: rope positions must be non-negative", what);
  const int64_t dec_out = decoder.dim * decoder.concat_last_n;
  for (auto [td, name] : {std::pair{&point_decoder, "point_decoder"}, std::pair{&conf_decoder, "conf_decoder"},
                          std::pair{&camera_decoder, "camera_decoder"}}) {
    heads_ok(td->embed_dim, td->num_heads, name, true);
    positive(td->depth, name);
    positive(td->out_dim, name);
    if (td->in_dim != dec_out)
      fail("{}: {} in_dim {} must equal the decoder output width {} (dim x concat_last_n)", what, name, td->in_dim,
           dec_out);
  }
  for (auto [h, td, name] :
       {std::tuple{&point_head, &point_decoder, "point_head"}, std::tuple{&conf_head, &conf_decoder, "conf_head"}}) {
    if (h->in_dim != td->out_dim)
      fail("{}: {} in_dim {} must equal its transformer decoder's out_dim {}", what, name, h->in_dim, td->out_dim);
    if (h->patch_size != patch_size)
      fail("{}: {} patch_size {} must equal the model patch_size {}", what, name, h->patch_size, patch_size);
  }
  if (point_head.output_dim != 3) fail("{}: point_head output_dim must be 3 (u, v, log-depth)", what);
  if (conf_head.output_dim != 1) fail("{}: conf_head output_dim must be 1", what);
  if (camera_head.dim != camera_decoder.out_dim)
    fail("{}: camera_head dim {} must equal camera_decoder out_dim {}", what, camera_head.dim, camera_decoder.out_dim);
  if (camera_head.num_res_blocks < 0) fail("{}: camera_head num_res_blocks must be >= 0", what);
  for (double s : image_std)
    if (!(s > 0)) fail("{}: image_std values must be positive", what);
}

// ---- inference from shapes -----------------------------------------------------------------------------------

namespace {

struct ShapeView {
  const io::SafetensorsFile& f;
  std::vector<int64_t> shape(const std::string& k) const {
    const auto* e = f.find(k);
    if (!e) fail("{}: cannot infer the pi3 config: tensor \"{}\" is missing (pass --config)", f.path(), k);
    return e->shape;
  }
  int64_t dim(const std::string& k, size_t i) const {
    auto s = shape(k);
    if (i >= s.size()) fail("{}: cannot infer the pi3 config: tensor \"{}\" has rank {}", f.path(), k, s.size());
    return s[i];
  }
  bool has(const std::string& k) const { return f.contains(k); }
  // Number of blocks: 1 + the largest N among keys "<prefix>N.".
  int64_t count(const std::string& prefix) const {
    int64_t n = 0;
    for (const auto& e : f.tensors()) {
      if (e.name.compare(0, prefix.size(), prefix) != 0) continue;
      size_t p = prefix.size(), q = p;
      while (q < e.name.size() && std::isdigit(static_cast<unsigned char>(e.name[q]))) ++q;
      if (q > p && q < e.name.size() && e.name[q] == '.')
        n = std::max<int64_t>(n, std::stoll(e.name.substr(p, q - p)) + 1);
    }
    return n;
  }
};

int64_t heads_for(int64_t dim, int64_t head_dim) {
  return dim % head_dim == 0 ? dim / head_dim : 1;
}

TransformerDecoderConfig infer_td(const ShapeView& s, const std::string& n, int64_t head_dim) {
  TransformerDecoderConfig c;
  c.in_dim = s.dim(n + ".projects.weight", 1);
  c.embed_dim = s.dim(n + ".projects.weight", 0);
  c.depth = s.count(n + ".blocks.");
  c.num_heads = heads_for(c.embed_dim, head_dim);
  c.mlp_ratio = static_cast<double>(s.dim(n + ".blocks.0.mlp.fc1.weight", 0)) / static_cast<double>(c.embed_dim);
  c.out_dim = s.dim(n + ".linear_out.weight", 0);
  c.layerscale = s.has(n + ".blocks.0.ls1.gamma");
  c.qk_norm = s.has(n + ".blocks.0.attn.q_norm.weight");
  if (c.qk_norm) c.num_heads = heads_for(c.embed_dim, s.dim(n + ".blocks.0.attn.q_norm.weight", 0));
  return c;
}

}  // namespace

ResolvedConfig infer_config(const io::SafetensorsFile& file) {
  auto meta = file.metadata().find("airalign_config");
  if (meta != file.metadata().end()) {
    auto what = file.path() + " (__metadata__ airalign_config)";
    return {Pi3Config::from_json(io::parse_json_strict(meta->second, what), what), "checkpoint metadata", ""};
  }
  ShapeView s{file};
  Pi3Config c;
  std::vector<std::string> notes;
  c.model = "pi3";
  c.patch_size = s.dim("encoder.patch_embed.proj.weight", 2);
  c.encoder.embed_dim = s.dim("encoder.patch_embed.proj.weight", 0);
  int64_t n_pos = s.dim("encoder.pos_embed", 1) - 1;
  auto grid = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(std::max<int64_t>(n_pos, 0)))));
  if (grid * grid != n_pos) fail("{}: encoder.pos_embed holds {} grid slots, not a square grid", file.path(), n_pos);
  c.encoder.pos_embed_grid = grid;
  c.encoder.img_size = grid * c.patch_size;
  c.encoder.depth = s.count("encoder.blocks.");
  c.encoder.mlp_ratio =
      static_cast<double>(s.dim("encoder.blocks.0.mlp.fc1.weight", 0)) / static_cast<double>(c.encoder.embed_dim);
  c.encoder.num_register_tokens = s.has("encoder.register_tokens") ? s.dim("encoder.register_tokens", 1) : 0;
  c.encoder.type = c.encoder.num_register_tokens > 0 ? "dinov2_vit_reg" : "dinov2_vit";
  c.encoder.layerscale = s.has("encoder.blocks.0.ls1.gamma");
  c.encoder.qkv_bias = s.has("encoder.blocks.0.attn.qkv.bias");
  c.encoder.proj_bias = s.has("encoder.blocks.0.attn.proj.bias");
  c.encoder.ffn_bias = s.has("encoder.blocks.0.mlp.fc1.bias");

  c.decoder.dim = s.dim("decoder.0.norm1.weight", 0);
  c.decoder.depth = s.count("decoder.");
  c.decoder.qk_norm = s.has("decoder.0.attn.q_norm.weight");
  int64_t head_dim = 64;
  if (c.decoder.qk_norm) {
    head_dim = s.dim("decoder.0.attn.q_norm.weight", 0);
  } else {
    notes.push_back("decoder head dim 64 assumed (no q_norm to read it from)");
  }
  c.decoder.num_heads = heads_for(c.decoder.dim, head_dim);
  c.decoder.mlp_ratio = static_cast<double>(s.dim("decoder.0.mlp.fc1.weight", 0)) / static_cast<double>(c.decoder.dim);
  c.decoder.layerscale = s.has("decoder.0.ls1.gamma");
  c.decoder.num_register_tokens = s.dim("register_token", 2);
  c.encoder.num_heads = heads_for(c.encoder.embed_dim, head_dim);
  notes.push_back(fmt::format("head counts assume head dim {} everywhere (encoder {} heads, decoder {})", head_dim,
                              c.encoder.num_heads, c.decoder.num_heads));

  c.point_decoder = infer_td(s, "point_decoder", head_dim);
  c.conf_decoder = infer_td(s, "conf_decoder", head_dim);
  c.camera_decoder = infer_td(s, "camera_decoder", head_dim);
  if (c.point_decoder.in_dim % c.decoder.dim == 0) c.decoder.concat_last_n = c.point_decoder.in_dim / c.decoder.dim;
  const int64_t pp = c.patch_size * c.patch_size;
  c.point_head = {s.dim("point_head.proj.weight", 1), s.dim("point_head.proj.weight", 0) / pp, c.patch_size};
  c.conf_head = {s.dim("conf_head.proj.weight", 1), s.dim("conf_head.proj.weight", 0) / pp, c.patch_size};
  c.camera_head.dim = s.dim("camera_head.fc_t.weight", 1);
  c.camera_head.num_res_blocks = s.count("camera_head.res_conv.");
  notes.push_back("eps values, RoPE base 100 and frame/global block order are the published model's");
  std::string joined;
  for (const auto& n : notes) joined += (joined.empty() ? "" : "; ") + n;
  c.validate(file.path() + " (inferred config)");
  return {c, "inferred from shapes", joined};
}

ResolvedConfig resolve_config(const std::string& config_path, const io::SafetensorsFile& file) {
  if (!config_path.empty()) return {Pi3Config::from_file(config_path), "--config " + config_path, ""};
  return infer_config(file);
}

}  // namespace airalign::pi3
