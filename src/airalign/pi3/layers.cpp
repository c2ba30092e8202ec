#include "airalign/pi3/layers.h"

#include <torch/torch.h>
#include <torch/version.h>

#include <cmath>

#include "airalign/common/error.h"

namespace airalign::pi3 {

namespace F = torch::nn::functional;

LinearImpl::LinearImpl(int64_t in, int64_t out, bool has_bias) {
  // Uninitialised storage: weights come from a checkpoint (or an explicit random init), so the 959M-parameter
  // model never pays for a default initialisation it would throw away.
  weight = register_parameter("weight", torch::empty({out, in}), /*requires_grad=*/false);
  if (has_bias) bias = register_parameter("bias", torch::empty({out}), false);
}

at::Tensor LinearImpl::forward(const at::Tensor& x) const {
  return at::linear(x.scalar_type() == weight.scalar_type() ? x : x.to(weight.scalar_type()), weight, bias);
}

LayerNormImpl::LayerNormImpl(int64_t dim, double eps_) : eps(eps_) {
  weight = register_parameter("weight", torch::empty({dim}), false);
  bias = register_parameter("bias", torch::empty({dim}), false);
}

at::Tensor LayerNormImpl::forward(const at::Tensor& x) const {
  const auto& xx = x.scalar_type() == weight.scalar_type() ? x : x.to(weight.scalar_type());
  return at::layer_norm(xx, {weight.size(0)}, weight, bias, eps);
}

LayerScaleImpl::LayerScaleImpl(int64_t dim) {
  gamma = register_parameter("gamma", torch::empty({dim}), false);
}

MlpImpl::MlpImpl(int64_t dim, int64_t hidden, bool bias) {
  fc1 = register_module("fc1", Linear(dim, hidden, bias));
  fc2 = register_module("fc2", Linear(hidden, dim, bias));
}

at::Tensor MlpImpl::forward(const at::Tensor& x) const {
  return fc2->forward(at::gelu(fc1->forward(x)));
}

// ---- RoPE2D ---------------------------------------------------------------------------------------------------

RopeTables RopeTables::reshaped(int64_t S, int64_t T) const {
  auto r = [&](const at::Tensor& t) { return t.reshape({S, 1, T, t.size(-1)}); };
  return {r(cos_y), r(sin_y), r(cos_x), r(sin_x)};
}

RopeTables make_rope_tables(const at::Tensor& pos, int64_t head_dim, double base, c10::ScalarType dtype,
                            int64_t positions) {
  TORCH_CHECK(pos.dim() == 3 && pos.size(2) == 2, "rope positions must be [S, T, 2]");
  const int64_t D = head_dim / 2;  // per axis
  auto f32 = torch::TensorOptions().dtype(torch::kFloat).device(pos.device());
  // inv_freq = 1 / base^(arange(0, D, 2) / D), in float32 as the reference computes it.
  auto inv_freq = 1.0 / torch::pow(base, torch::arange(0, D, 2, f32) / static_cast<double>(D));
  const int64_t max_pos = positions >= 0 ? positions : pos.max().item<int64_t>() + 1;
  auto t = torch::arange(max_pos, f32);
  auto freqs = torch::outer(t, inv_freq).to(dtype);  // angles in float32, then cast to the working dtype
  freqs = torch::cat({freqs, freqs}, -1);            // [P, D]
  auto cos = freqs.cos(), sin = freqs.sin();
  auto py = pos.select(2, 0), px = pos.select(2, 1);  // [S, T]
  auto gather = [](const at::Tensor& table, const at::Tensor& p) {
    return F::embedding(p, table).unsqueeze(1);  // [S, 1, T, D]
  };
  return {gather(cos, py), gather(sin, py), gather(cos, px), gather(sin, px)};
}

namespace {
at::Tensor rotate_half(const at::Tensor& x) {
  auto halves = x.chunk(2, -1);
  return torch::cat({-halves[1], halves[0]}, -1);
}
at::Tensor rope1d(const at::Tensor& u, const at::Tensor& cos, const at::Tensor& sin) {
  return u * cos + rotate_half(u) * sin;
}
}  // namespace

at::Tensor apply_rope(const at::Tensor& tokens, const RopeTables& t) {
  auto yx = tokens.chunk(2, -1);
  return torch::cat({rope1d(yx[0], t.cos_y, t.sin_y), rope1d(yx[1], t.cos_x, t.sin_x)}, -1);
}

// ---- attention -------------------------------------------------------------------------------------------------

namespace {
at::Tensor attention_math(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
#if TORCH_VERSION_MAJOR >= 2
  // Fused kernels (flash / memory-efficient on CUDA, a blocked kernel on CPU); default scale 1/sqrt(d).
  return at::scaled_dot_product_attention(q, k, v);
#else
  const double scale = 1.0 / std::sqrt(static_cast<double>(q.size(-1)));
  const bool reduced = q.scalar_type() == at::kBFloat16 || q.scalar_type() == at::kHalf;
  auto softmax = [&](const at::Tensor& s) {
    // as autocast does: the softmax of reduced-precision scores in float32
    return reduced ? at::softmax(s, -1, at::kFloat).to(q.scalar_type()) : at::_softmax(s, -1, false);
  };
  if (!reduced) return at::matmul(softmax(at::matmul(q * scale, k.transpose(-2, -1))), v);
  // bf16/f16: 64 query rows at a time against every key, so that a block's scores stay in cache from the product
  // through the softmax to the product with v (no T x T matrix): 15-20% faster than the whole matrix at π³'s sizes on
  // a 2-core AMX Xeon (frame 2 x 1029 and global 1 x 2058 tokens, 16 heads of 64); float32 gains nothing from it.
  // The same numbers: each row's softmax sees all keys.
  constexpr int64_t kRows = 64;
  const int64_t T = q.size(2);
  auto out = at::empty_like(q);
  auto kt = k.transpose(-2, -1);
  for (int64_t r = 0; r < T; r += kRows) {
    const int64_t n = std::min(kRows, T - r);
    out.narrow(2, r, n).copy_(at::matmul(softmax(at::matmul(q.narrow(2, r, n) * scale, kt)), v));
  }
  return out;
#endif
}
}  // namespace

at::Tensor attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  const int64_t S = q.size(0), H = q.size(1), T = q.size(2);
  // Bound the score matrix (S*H*T*T elements) to ~512 MiB per chunk of sequences.
  const int64_t per_seq = H * T * T * static_cast<int64_t>(q.element_size());
  const int64_t budget = int64_t{512} << 20;
  const int64_t chunk = std::max<int64_t>(1, budget / std::max<int64_t>(per_seq, 1));
  if (chunk >= S) return attention_math(q, k, v);
  std::vector<at::Tensor> outs;
  for (int64_t s0 = 0; s0 < S; s0 += chunk) {
    int64_t n = std::min(chunk, S - s0);
    outs.push_back(attention_math(q.narrow(0, s0, n), k.narrow(0, s0, n), v.narrow(0, s0, n)));
  }
  return torch::cat(outs, 0);
}

std::string attention_backend(c10::Device device, c10::ScalarType dtype) {
#if TORCH_VERSION_MAJOR >= 2
  auto q = at::zeros({1, 2, 8, 64}, at::TensorOptions().dtype(dtype).device(device));
  switch (at::_fused_sdp_choice(q, q, q)) {
    case 0:
      return "sdpa:math";
    case 1:
      return "sdpa:flash_attention";
    case 2:
      return "sdpa:efficient_attention";
    case 3:
      return "sdpa:cudnn_attention";
    case 4:
      return "sdpa:overrideable";
    default:
      return "sdpa:none";
  }
#else
  (void)device;
  return dtype == c10::kBFloat16 || dtype == c10::kHalf ? "math, 64-row query blocks" : "math";
#endif
}

AttentionImpl::AttentionImpl(int64_t dim, int64_t heads, bool qkv_bias, bool proj_bias, bool qk_norm,
                             double qk_norm_eps)
    : num_heads(heads) {
  qkv = register_module("qkv", Linear(dim, 3 * dim, qkv_bias));
  if (qk_norm) {
    q_norm = register_module("q_norm", LayerNorm(dim / heads, qk_norm_eps));
    k_norm = register_module("k_norm", LayerNorm(dim / heads, qk_norm_eps));
  }
  proj = register_module("proj", Linear(dim, dim, proj_bias));
}

at::Tensor AttentionImpl::forward(const at::Tensor& x, const RopeTables* rope) const {
  const int64_t S = x.size(0), T = x.size(1), C = x.size(2), hd = C / num_heads;
  // channel layout of qkv: [3][heads][head dim] -> q, k, v [S, heads, T, hd]
  auto qkv_out = qkv->forward(x).reshape({S, T, 3, num_heads, hd}).permute({2, 0, 3, 1, 4});
  auto q = qkv_out[0], k = qkv_out[1], v = qkv_out[2];
  if (!q_norm.is_empty()) {
    q = q_norm->forward(q).to(v.scalar_type());
    k = k_norm->forward(k).to(v.scalar_type());
  }
  if (rope) {
    q = apply_rope(q, *rope);
    k = apply_rope(k, *rope);
  }
  auto o = attention(q, k, v).transpose(1, 2).reshape({S, T, C});  // heads merged head-major
  return proj->forward(o);
}

BlockImpl::BlockImpl(const BlockOptions& o) {
  norm1 = register_module("norm1", LayerNorm(o.dim, o.ln_eps));
  attn = register_module("attn", Attention(o.dim, o.num_heads, o.qkv_bias, o.proj_bias, o.qk_norm, o.qk_norm_eps));
  if (o.layerscale) ls1 = register_module("ls1", LayerScale(o.dim));
  norm2 = register_module("norm2", LayerNorm(o.dim, o.ln_eps));
  mlp = register_module("mlp", Mlp(o.dim, static_cast<int64_t>(std::llround(o.dim * o.mlp_ratio)), o.ffn_bias));
  if (o.layerscale) ls2 = register_module("ls2", LayerScale(o.dim));
}

at::Tensor BlockImpl::forward(const at::Tensor& x_in, const RopeTables* rope) const {
  // The residual stream keeps the norm weights' dtype (float32 under bf16 compute).
  auto x = x_in.scalar_type() == norm1->weight.scalar_type() ? x_in : x_in.to(norm1->weight.scalar_type());
  auto a = attn->forward(norm1->forward(x), rope);
  x = ls1.is_empty() ? x + a : x + ls1->forward(a);
  auto m = mlp->forward(norm2->forward(x));
  return ls2.is_empty() ? x + m : x + ls2->forward(m);
}

// ---- pos-embed interpolation -------------------------------------------------------------------------------------

at::Tensor interpolate_pos_embed(const at::Tensor& pos_embed, int64_t ph, int64_t pw, bool antialias, double offset,
                                 const std::string& mode, c10::ScalarType out_dtype) {
  const int64_t n = pos_embed.size(1) - 1, D = pos_embed.size(2);
  const auto M = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(n))));
  if (M * M != n) fail("encoder.pos_embed: {} grid slots do not form a square grid", n);
  if (ph == M && pw == M) return pos_embed.to(out_dtype);  // stored table used as is (square input at img_size)
  auto pe = pos_embed.to(torch::kFloat);                   // float32 island, whatever the model dtype
  auto cls = pe.narrow(1, 0, 1);
  auto grid = pe.narrow(1, 1, n).reshape({1, M, M, D}).permute({0, 3, 1, 2});
  auto opts = F::InterpolateFuncOptions().align_corners(false).antialias(antialias);
  opts = mode == "bilinear" ? opts.mode(torch::kBilinear) : opts.mode(torch::kBicubic);
  if (offset != 0.0) {
    // classic DINOv2: scale factor (size + offset) / grid
    opts = opts.scale_factor(std::vector<double>{(static_cast<double>(ph) + offset) / static_cast<double>(M),
                                                 (static_cast<double>(pw) + offset) / static_cast<double>(M)})
               .recompute_scale_factor(false);
  } else {
    opts = opts.size(std::vector<int64_t>{ph, pw});
  }
  auto g = F::interpolate(grid, opts);
  if (g.size(2) != ph || g.size(3) != pw)
    fail("pos-embed interpolation produced a {}x{} grid, expected {}x{}", g.size(2), g.size(3), ph, pw);
  g = g.permute({0, 2, 3, 1}).reshape({1, ph * pw, D});
  return torch::cat({cls, g}, 1).to(out_dtype);
}

}  // namespace airalign::pi3
