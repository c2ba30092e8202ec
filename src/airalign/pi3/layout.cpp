#include "airalign/pi3/layout.h"

#include <cmath>

#include "airalign/common/error.h"

namespace airalign::pi3 {
namespace {

using Shape = std::vector<int64_t>;

// A config read from a file's metadata or JSON is hostile input: its dims and depths are bounded here, before
// anything is built from them, so that no product overflows and no loop runs away.
constexpr size_t kMaxLayoutTensors = 1 << 20;  // the published model has 1,210

int64_t mul(int64_t a, int64_t b) {
  int64_t r = 0;
  if (__builtin_mul_overflow(a, b, &r)) fail("pi3 config: dimensions {} x {} overflow", a, b);
  return r;
}

class Builder {
 public:
  explicit Builder(CheckpointLayout& out) : out_(out) {}

  void param(const std::string& name, Shape shape) {
    if (out_.tensors.size() >= kMaxLayoutTensors)
      fail("pi3 config: the layout would hold more than {} tensors (depths too large)", kMaxLayoutTensors);
    int64_t n = 1;
    for (int64_t d : shape) n = mul(n, d);
    if (__builtin_add_overflow(out_.parameters, n, &out_.parameters)) fail("pi3 config: parameter count overflows");
    out_.tensors.emplace_back(name, std::move(shape));
  }
  void buffer(const std::string& name, Shape shape) {
    out_.tensors.emplace_back(name, std::move(shape));
    ++out_.buffers;
  }

  void linear(const std::string& p, int64_t in, int64_t out, bool bias = true) {
    param(p + ".weight", {out, in});
    if (bias) param(p + ".bias", {out});
  }
  void norm(const std::string& p, int64_t dim) {
    param(p + ".weight", {dim});
    param(p + ".bias", {dim});
  }
  // BlockImpl: norm1, attn (qkv, q_norm, k_norm, proj), ls1, norm2, mlp (fc1, fc2), ls2.
  void block(const std::string& p, int64_t dim, int64_t heads, double mlp_ratio, bool qkv_bias, bool proj_bias,
             bool ffn_bias, bool layerscale, bool qk_norm) {
    norm(p + ".norm1", dim);
    linear(p + ".attn.qkv", dim, mul(3, dim), qkv_bias);
    if (qk_norm) {
      norm(p + ".attn.q_norm", dim / heads);
      norm(p + ".attn.k_norm", dim / heads);
    }
    linear(p + ".attn.proj", dim, dim, proj_bias);
    if (layerscale) param(p + ".ls1.gamma", {dim});
    norm(p + ".norm2", dim);
    const int64_t hidden = mlp_hidden_width(dim, mlp_ratio);
    linear(p + ".mlp.fc1", dim, hidden, ffn_bias);
    linear(p + ".mlp.fc2", hidden, dim, ffn_bias);
    if (layerscale) param(p + ".ls2.gamma", {dim});
  }
  void transformer_decoder(const std::string& p, const TransformerDecoderConfig& c) {
    linear(p + ".projects", c.in_dim, c.embed_dim);
    for (int64_t i = 0; i < c.depth; ++i)
      block(p + ".blocks." + std::to_string(i), c.embed_dim, c.num_heads, c.mlp_ratio, true, true, true, c.layerscale,
            c.qk_norm);
    linear(p + ".linear_out", c.embed_dim, c.out_dim);
  }
  void point_head(const std::string& p, const PointHeadConfig& c) {
    linear(p + ".proj", c.in_dim, mul(c.output_dim, mul(c.patch_size, c.patch_size)));
  }

 private:
  CheckpointLayout& out_;
};

}  // namespace

CheckpointLayout checkpoint_layout(const Pi3Config& c) {
  c.validate("pi3 config");
  CheckpointLayout out;
  Builder b(out);
  const auto& e = c.encoder;
  const auto& d = c.decoder;
  b.param("register_token", {1, 1, d.num_register_tokens, d.dim});
  b.param("encoder.cls_token", {1, 1, e.embed_dim});
  b.param("encoder.pos_embed", {1, mul(e.pos_embed_grid, e.pos_embed_grid) + 1, e.embed_dim});
  if (e.num_register_tokens > 0) b.param("encoder.register_tokens", {1, e.num_register_tokens, e.embed_dim});
  b.param("encoder.patch_embed.proj.weight", {e.embed_dim, 3, c.patch_size, c.patch_size});
  b.param("encoder.patch_embed.proj.bias", {e.embed_dim});
  for (int64_t i = 0; i < e.depth; ++i)
    b.block("encoder.blocks." + std::to_string(i), e.embed_dim, e.num_heads, e.mlp_ratio, e.qkv_bias, e.proj_bias,
            e.ffn_bias, e.layerscale, false);
  b.norm("encoder.norm", e.embed_dim);
  for (int64_t i = 0; i < d.depth; ++i)
    b.block("decoder." + std::to_string(i), d.dim, d.num_heads, d.mlp_ratio, true, true, true, d.layerscale, d.qk_norm);
  b.transformer_decoder("point_decoder", c.point_decoder);
  b.point_head("point_head", c.point_head);
  b.transformer_decoder("conf_decoder", c.conf_decoder);
  b.point_head("conf_head", c.conf_head);
  b.transformer_decoder("camera_decoder", c.camera_decoder);
  const int64_t h = c.camera_head.dim;
  for (int64_t i = 0; i < c.camera_head.num_res_blocks; ++i)
    for (int k = 1; k <= 3; ++k)
      b.linear("camera_head.res_conv." + std::to_string(i) + ".res_conv" + std::to_string(k), h, h);
  b.linear("camera_head.more_mlps.0", h, h);  // more_mlps.1 and .3 are ReLUs
  b.linear("camera_head.more_mlps.2", h, h);
  b.linear("camera_head.fc_t", h, 3);
  b.linear("camera_head.fc_rot", h, 9);
  b.buffer("image_mean", {1, 3, 1, 1});
  b.buffer("image_std", {1, 3, 1, 1});
  return out;
}

}  // namespace airalign::pi3
