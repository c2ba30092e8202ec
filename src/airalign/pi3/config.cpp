#include "airalign/pi3/config.h"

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

namespace {

// One JSON object of the config, read strictly: every key read is marked, finish() rejects the rest.
class Section {
 public:
  Section(const json& j, std::string what) : j_(j), what_(std::move(what)) {
    if (!j_.is_object()) fail("{}: must be a JSON object", what_);
  }
  int64_t i(const char* k) { return mark(k), io::require_int(j_, k, what_); }
  double n(const char* k) { return mark(k), io::require_number(j_, k, what_); }
  bool b(const char* k) { return mark(k), io::require_bool(j_, k, what_); }
  std::string s(const char* k) { return mark(k), io::require_string(j_, k, what_); }
  double n_or(const char* k, double def) { return mark(k), io::get_number(j_, k, def, what_); }
  std::string s_or(const char* k, const std::string& def) { return mark(k), io::get_string(j_, k, def, what_); }
  Section sub(const char* k) {
    mark(k);
    return Section(io::require_field(j_, k, what_), what_ + " " + k);
  }
  std::array<double, 3> three(const char* k) {
    mark(k);
    const auto& a = io::require_field(j_, k, what_);
    if (!a.is_array() || a.size() != 3) fail("{}: \"{}\" must be a list of 3 numbers", what_, k);
    std::array<double, 3> out{};
    for (size_t x = 0; x < 3; ++x) {
      if (!a[x].is_number()) fail("{}: \"{}\" must be a list of 3 numbers", what_, k);
      out[x] = a[x].get<double>();
    }
    return out;
  }
  void allow(const char* k) { mark(k); }
  // Unknown keys are refused: a misspelt "ln_esp" must not leave ln_eps at a value nobody chose.
  void finish(const std::vector<std::string>& known) const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (!seen_.count(it.key())) {
        std::string list;
        for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
        fail("{}: unknown key \"{}\" (known keys: {})", what_, it.key(), list);
      }
  }
  std::vector<std::string> known() const { return {seen_.begin(), seen_.end()}; }
  void finish() const { finish(known()); }

 private:
  void mark(const char* k) { seen_.insert(k); }
  const json& j_;
  std::string what_;
  std::set<std::string> seen_;
};

void read_td(Section s, TransformerDecoderConfig& c) {
  c.in_dim = s.i("in_dim");
  c.embed_dim = s.i("embed_dim");
  c.depth = s.i("depth");
  c.num_heads = s.i("num_heads");
  c.mlp_ratio = s.n("mlp_ratio");
  c.out_dim = s.i("out_dim");
  c.layerscale = s.b("layerscale");
  c.qk_norm = s.b("qk_norm");
  c.qk_norm_eps = c.qk_norm ? s.n("qk_norm_eps") : s.n_or("qk_norm_eps", c.qk_norm_eps);
  c.ln_eps = s.n("ln_eps");
  s.finish();
}

json td_json(const TransformerDecoderConfig& c) {
  return {{"in_dim", c.in_dim},         {"embed_dim", c.embed_dim}, {"depth", c.depth},
          {"num_heads", c.num_heads},   {"mlp_ratio", c.mlp_ratio}, {"out_dim", c.out_dim},
          {"layerscale", c.layerscale}, {"qk_norm", c.qk_norm},     {"qk_norm_eps", c.qk_norm_eps},
          {"ln_eps", c.ln_eps}};
}

void read_head(Section s, PointHeadConfig& c) {
  c.in_dim = s.i("in_dim");
  c.output_dim = s.i("output_dim");
  c.patch_size = s.i("patch_size");
  s.finish();
}

}  // namespace

Pi3Config Pi3Config::from_json(const json& j, const std::string& what) {
  Section top(j, what);
  Pi3Config c;
  c.model = top.s_or("model", c.model);
  // Descriptive keys a config file may carry (the fixture's provenance); they change nothing.
  top.allow("reference_repo");
  top.allow("reference_commit");
  top.allow("comment");
  c.patch_size = top.i("patch_size");
  c.image_mean = top.three("image_mean");
  c.image_std = top.three("image_std");

  auto e = top.sub("encoder");
  c.encoder.type = e.s("type");
  c.encoder.img_size = e.i("img_size");
  c.encoder.pos_embed_grid = e.i("pos_embed_grid");
  c.encoder.embed_dim = e.i("embed_dim");
  c.encoder.depth = e.i("depth");
  c.encoder.num_heads = e.i("num_heads");
  c.encoder.mlp_ratio = e.n("mlp_ratio");
  c.encoder.num_register_tokens = e.i("num_register_tokens");
  c.encoder.layerscale = e.b("layerscale");
  c.encoder.qkv_bias = e.b("qkv_bias");
  c.encoder.proj_bias = e.b("proj_bias");
  c.encoder.ffn_bias = e.b("ffn_bias");
  c.encoder.ln_eps = e.n("ln_eps");
  c.encoder.interpolate_antialias = e.b("interpolate_antialias");
  c.encoder.interpolate_offset = e.n("interpolate_offset");
  c.encoder.interpolate_mode = e.s("interpolate_mode");
  e.finish();

  auto d = top.sub("decoder");
  c.decoder.dim = d.i("dim");
  c.decoder.depth = d.i("depth");
  c.decoder.num_heads = d.i("num_heads");
  c.decoder.mlp_ratio = d.n("mlp_ratio");
  c.decoder.layerscale = d.b("layerscale");
  c.decoder.qk_norm = d.b("qk_norm");
  c.decoder.qk_norm_eps = c.decoder.qk_norm ? d.n("qk_norm_eps") : d.n_or("qk_norm_eps", c.decoder.qk_norm_eps);
  c.decoder.ln_eps = d.n("ln_eps");
  c.decoder.num_register_tokens = d.i("num_register_tokens");
  c.decoder.even_blocks = d.s("even_blocks");
  c.decoder.odd_blocks = d.s("odd_blocks");
  c.decoder.concat_last_n = d.i("concat_last_n");
  d.finish();

  auto r = top.sub("rope");
  c.rope.freq = r.n("freq");
  c.rope.F0 = r.n_or("F0", c.rope.F0);  // unused by RoPE2D
  c.rope.pos_shift = r.i("pos_shift");
  c.rope.special_token_pos = r.i("special_token_pos");
  r.finish();

  read_td(top.sub("point_decoder"), c.point_decoder);
  read_td(top.sub("conf_decoder"), c.conf_decoder);
  read_td(top.sub("camera_decoder"), c.camera_decoder);
  read_head(top.sub("point_head"), c.point_head);
  read_head(top.sub("conf_head"), c.conf_head);
  auto ch = top.sub("camera_head");
  c.camera_head.dim = ch.i("dim");
  c.camera_head.num_res_blocks = ch.i("num_res_blocks");
  ch.finish();
  top.finish();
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

namespace {
// Bounds far above any π³ size, so that a hostile config is refused instead of allocated.
constexpr int64_t kMaxDepth = 1024, kMaxWidth = 16384;
constexpr double kMaxMlpRatio = 64;
}  // namespace

void Pi3Config::validate(const std::string& what) const {
  auto positive = [&](int64_t v, const std::string& name) {
    if (v <= 0) fail("{}: {} must be positive, got {}", what, name, v);
  };
  auto heads_ok = [&](int64_t dim, int64_t heads, const char* name, bool rope) {
    positive(dim, std::string(name) + " dim");
    positive(heads, std::string(name) + " num_heads");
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
  // The type says whether the checkpoint has register tokens (how a config is read off shapes): the two must agree.
  if ((encoder.type == "dinov2_vit_reg") != (encoder.num_register_tokens > 0))
    fail("{}: encoder type \"{}\" with {} register tokens: dinov2_vit_reg has at least one, dinov2_vit none", what,
         encoder.type, encoder.num_register_tokens);
  // DINOv2's offset is added to the grid size before the scale factor is taken: from 1 on the resized table has
  // another size than the patch grid (the classic value is 0.1; π³ uses 0).
  if (!(encoder.interpolate_offset >= 0 && encoder.interpolate_offset < 1))
    fail("{}: encoder interpolate_offset {} must be in [0, 1)", what, encoder.interpolate_offset);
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
    positive(td->depth, std::string(name) + " depth");
    positive(td->out_dim, std::string(name) + " out_dim");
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
  // Norm epsilons: a negative or non-finite one turns every feature into NaN without an error.
  for (auto [eps, name] :
       {std::pair{encoder.ln_eps, "encoder ln_eps"}, std::pair{decoder.ln_eps, "decoder ln_eps"},
        std::pair{decoder.qk_norm_eps, "decoder qk_norm_eps"}, std::pair{point_decoder.ln_eps, "point_decoder ln_eps"},
        std::pair{point_decoder.qk_norm_eps, "point_decoder qk_norm_eps"},
        std::pair{conf_decoder.ln_eps, "conf_decoder ln_eps"},
        std::pair{conf_decoder.qk_norm_eps, "conf_decoder qk_norm_eps"},
        std::pair{camera_decoder.ln_eps, "camera_decoder ln_eps"},
        std::pair{camera_decoder.qk_norm_eps, "camera_decoder qk_norm_eps"}})
    if (!(eps > 0 && std::isfinite(eps))) fail("{}: {} must be positive and finite, got {}", what, name, eps);
  for (auto [r, name] :
       {std::pair{encoder.mlp_ratio, "encoder mlp_ratio"}, std::pair{decoder.mlp_ratio, "decoder mlp_ratio"},
        std::pair{point_decoder.mlp_ratio, "point_decoder mlp_ratio"},
        std::pair{conf_decoder.mlp_ratio, "conf_decoder mlp_ratio"},
        std::pair{camera_decoder.mlp_ratio, "camera_decoder mlp_ratio"}})
    if (!(r > 0 && r <= kMaxMlpRatio))
      fail("{}: {} must be above 0 and at most {}, got {}", what, name, kMaxMlpRatio, r);
  // Sizes far above any π³ (the published one: 1024 wide, depths 24 / 36 / 5), refused before anything is built
  // from them: a depth of 10^9 would otherwise allocate block after block until memory runs out.
  for (auto [v, name] :
       {std::pair{encoder.depth, "encoder depth"}, std::pair{decoder.depth, "decoder depth"},
        std::pair{point_decoder.depth, "point_decoder depth"}, std::pair{conf_decoder.depth, "conf_decoder depth"},
        std::pair{camera_decoder.depth, "camera_decoder depth"},
        std::pair{camera_head.num_res_blocks, "camera_head num_res_blocks"}})
    if (v > kMaxDepth) fail("{}: {} {} is above {} (no π³ is that deep)", what, name, v, kMaxDepth);
  for (auto [v, name] :
       {std::pair{encoder.embed_dim, "encoder embed_dim"},
        std::pair{point_decoder.embed_dim, "point_decoder embed_dim"},
        std::pair{conf_decoder.embed_dim, "conf_decoder embed_dim"},
        std::pair{camera_decoder.embed_dim, "camera_decoder embed_dim"},
        std::pair{point_decoder.out_dim, "point_decoder out_dim"},
        std::pair{conf_decoder.out_dim, "conf_decoder out_dim"},
        std::pair{camera_decoder.out_dim, "camera_decoder out_dim"}, std::pair{patch_size, "patch_size"},
        std::pair{encoder.pos_embed_grid, "encoder pos_embed_grid"},
        std::pair{encoder.num_register_tokens, "encoder num_register_tokens"},
        std::pair{decoder.num_register_tokens, "decoder num_register_tokens"}})
    if (v > kMaxWidth) fail("{}: {} {} is above {} (no π³ is that wide)", what, name, v, kMaxWidth);
  for (auto [w, r, name] : {std::tuple{encoder.embed_dim, encoder.mlp_ratio, "encoder"},
                            std::tuple{decoder.dim, decoder.mlp_ratio, "decoder"},
                            std::tuple{point_decoder.embed_dim, point_decoder.mlp_ratio, "point_decoder"},
                            std::tuple{conf_decoder.embed_dim, conf_decoder.mlp_ratio, "conf_decoder"},
                            std::tuple{camera_decoder.embed_dim, camera_decoder.mlp_ratio, "camera_decoder"}})
    if (mlp_hidden_width(w, r) < 1)
      fail("{}: {} mlp_ratio {} on width {} builds no hidden unit (int({} x {}) = 0)", what, name, r, w, w, r);
  // The position table is one entry per patch of an img_size square: a config that changes one of the three must
  // change the others (make-weights would write a table that its own config then contradicts).
  if (encoder.img_size != encoder.pos_embed_grid * patch_size)
    fail("{}: encoder img_size {} must be pos_embed_grid {} x patch_size {} = {}", what, encoder.img_size,
         encoder.pos_embed_grid, patch_size, encoder.pos_embed_grid * patch_size);
}

int64_t mlp_hidden_width(int64_t dim, double mlp_ratio) {
  const double h = static_cast<double>(dim) * mlp_ratio;
  if (!(h >= 0 && h < 9e18)) fail("pi3 config: mlp_ratio {} gives no usable hidden width for dim {}", mlp_ratio, dim);
  return static_cast<int64_t>(h);  // toward zero, as Python's int()
}

double mlp_ratio_for(int64_t hidden, int64_t dim) {
  double r = static_cast<double>(hidden) / static_cast<double>(dim);
  for (int i = 0; i < 4 && mlp_hidden_width(dim, r) < hidden; ++i) r = std::nextafter(r, 1e300);
  return r;
}

}  // namespace airalign::pi3
