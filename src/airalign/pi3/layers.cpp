#include "airalign/pi3/layers.h"

#include <torch/torch.h>
#include <torch/version.h>

#include <cmath>

#include "airalign/common/error.h"
#include "airalign/pi3/attention_cpu.h"
#include "airalign/pi3/config.h"
#include "airalign/pi3/fused_cpu.h"

namespace airalign::pi3 {

namespace F = torch::nn::functional;

LinearImpl::LinearImpl(int64_t in, int64_t out, bool has_bias, BiasForm form) : bias_form(form) {
  // Uninitialised storage: weights come from a checkpoint (or an explicit random init), so the 959M-parameter
  // model never pays for a default initialisation it would throw away.
  weight = register_parameter("weight", torch::empty({out, in}), /*requires_grad=*/false);
  if (has_bias) bias = register_parameter("bias", torch::empty({out}), false);
}

bool bias_after_product_applies(const at::Tensor& input) {
  return input.device().is_cpu() && input.scalar_type() == at::kBFloat16;
}

at::Tensor LinearImpl::forward(const at::Tensor& x) const {
  const at::Tensor& in = x.scalar_type() == weight.scalar_type() ? x : x.to(weight.scalar_type());
  if (bias.defined() && bias_form == BiasForm::AfterProduct && bias_after_product_applies(in))
    return at::matmul(in, weight.t()).add_(bias);
  return at::linear(in, weight, bias);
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
  fc1 = register_module("fc1", Linear(dim, hidden, bias, BiasForm::AfterProduct));
  fc2 = register_module("fc2", Linear(hidden, dim, bias));
}

at::Tensor MlpImpl::forward(const at::Tensor& x) const {
  return fc2->forward(at::gelu(fc1->forward(x)));
}

// ---- RoPE2D ---------------------------------------------------------------------------------------------------

RopeTables RopeTables::reshaped(int64_t S, int64_t T) const {
  auto r = [&](const at::Tensor& t) { return t.reshape({S, 1, T, t.size(-1)}); };
  return {r(cos), r(sin)};
}

RopeTables make_rope_tables(const at::Tensor& pos, int64_t head_dim, double base, c10::ScalarType dtype,
                            int64_t positions) {
  TORCH_CHECK(pos.dim() == 3 && pos.size(2) == 2, "rope positions must be [S, T, 2]");
  TORCH_CHECK(head_dim % 4 == 0, "RoPE2D needs a head dim divisible by 4 (two axes, rotate-half pairs), got ",
              head_dim);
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
  // rotate_half(u) · sin = cat(-u₂, u₁) · sin = swap(u) · cat(-sin₁, sin₂) per axis: the sign goes into the table
  // (negation is exact, so every product is the same number)
  auto sign = torch::cat({-torch::ones({D / 2}, f32), torch::ones({D / 2}, f32)}).repeat({2}).to(dtype);
  return {torch::cat({gather(cos, py), gather(cos, px)}, -1),
          torch::cat({gather(sin, py), gather(sin, px)}, -1) * sign};
}

at::Tensor apply_rope(const at::Tensor& tokens, const RopeTables& t) {
  // u · cos + swap(u) · sin over both axes at once, swap exchanging the two quarters of each axis's half: four passes
  // over the tokens (the swap's copy, two products, their sum) where the per-axis form took eleven, with the same
  // rounding of each product and of their sum, so bit for bit the rotate-half form (tests/pi3/pi3_fixture_test.cpp)
  const auto sizes = tokens.sizes().vec();
  auto split = sizes;
  split.back() = 2;                   // axis
  split.push_back(2);                 // quarter
  split.push_back(sizes.back() / 4);  // [..., axis, quarter, head_dim / 4]
  auto swapped = tokens.reshape(split).flip({-2}).reshape(sizes);
  auto out = tokens * t.cos;
  return out.add_(swapped.mul_(t.sin));
}

// ---- attention -------------------------------------------------------------------------------------------------

namespace {
double attention_scale(const at::Tensor& q) {
  return 1.0 / std::sqrt(static_cast<double>(q.size(-1)));
}
bool reduced_precision(const at::Tensor& t) {
  return t.scalar_type() == at::kBFloat16 || t.scalar_type() == at::kHalf;
}
// Row-wise softmax of a score block; reduced-precision scores in float32, as autocast does.
at::Tensor score_softmax(const at::Tensor& s, c10::ScalarType out) {
  return reduced_precision(s) ? at::softmax(s, -1, at::kFloat).to(out) : at::_softmax(s, -1, false);
}
}  // namespace

at::Tensor attention_plain(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  return at::matmul(score_softmax(at::matmul(q * attention_scale(q), k.transpose(-2, -1)), q.scalar_type()), v);
}

at::Tensor attention_blocked(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, int64_t rows) {
  if (rows <= 0) fail("attention_blocked: rows must be positive, got {}", rows);
  const int64_t T = q.size(2);
  if (rows >= T) return attention_plain(q, k, v);
  const double scale = attention_scale(q);
  auto out = at::empty_like(q);
  auto kt = k.transpose(-2, -1);
  for (int64_t r = 0; r < T; r += rows) {
    const int64_t n = std::min(rows, T - r);
    out.narrow(2, r, n).copy_(at::matmul(score_softmax(at::matmul(q.narrow(2, r, n) * scale, kt), q.scalar_type()), v));
  }
  return out;
}

int64_t attention_block_rows(int64_t S, int64_t H, int64_t T) {
  const int64_t per_row = std::max<int64_t>(1, S * H * T * 4);
  return std::max<int64_t>(64, kAttentionBlockBytes / per_row / 64 * 64);
}

at::Tensor attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  const int64_t S = q.size(0), H = q.size(1), T = q.size(2);
  constexpr int64_t kChunkBytes = int64_t{512} << 20;
  // On a CPU with AVX2 and FMA or AVX-512, head dim 64: airalign's fused kernel (attention_cpu.h), with either
  // libtorch (on the project's AMD EPYC it runs twice as fast as 2.11's fused CPU kernel, docs/cpu.md §3). It holds
  // no more than 24 rows of scores per thread, so it needs no chunking. bf16 runs on the CPU's bf16 dot products
  // where it has avx512_bf16; elsewhere bf16 / f16 run it on float32 copies (scores, softmax and sums in float32, as
  // a fused kernel keeps them), the result rounded back.
  if (attention_kernel_applies(q, k, v)) return attention_kernel(q, k, v);
  if (reduced_precision(q) && attention_kernel_applies(q, k, v, /*float32_copies=*/true))
    return attention_kernel_on_float32_copies(q, k, v);
#if TORCH_VERSION_MAJOR >= 2
  // Fused kernels (flash / memory-efficient on CUDA, a blocked kernel on CPU); default scale 1/sqrt(d). Chunked so
  // that a fallback to its math form would hold at most ~512 MiB of scores.
  const int64_t per_seq = H * T * T * static_cast<int64_t>(q.element_size());
  auto run = [](const at::Tensor& a, const at::Tensor& b, const at::Tensor& c) {
    return at::scaled_dot_product_attention(a, b, c);
  };
#else
  // Otherwise query blocks in every dtype (attention_block_rows): a block's scores stay in cache from the product
  // through the softmax to the product with v, and no T x T matrix is ever made (8 views: 4.3 GB of f32 scores for 16
  // heads). Chunked over sequences so that even a block of the smallest height holds at most ~512 MiB.
  const int64_t per_seq = H * std::min<int64_t>(64, T) * T * 4;
  auto run = [](const at::Tensor& a, const at::Tensor& b, const at::Tensor& c) {
    return attention_blocked(a, b, c, attention_block_rows(a.size(0), a.size(1), a.size(2)));
  };
#endif
  const int64_t chunk = std::max<int64_t>(1, kChunkBytes / std::max<int64_t>(per_seq, 1));
  if (chunk >= S) return run(q, k, v);
  std::vector<at::Tensor> outs;
  for (int64_t s0 = 0; s0 < S; s0 += chunk) {
    int64_t n = std::min(chunk, S - s0);
    outs.push_back(run(q.narrow(0, s0, n), k.narrow(0, s0, n), v.narrow(0, s0, n)));
  }
  return torch::cat(outs, 0);
}

std::string attention_backend(c10::Device device, c10::ScalarType dtype) {
  if (device.is_cpu()) {
    const std::string form = attention_kernel_form(dtype);
    if (!form.empty()) return "airalign fused kernel (" + form + ")";
  }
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
  return "math, query blocks of up to 72 MiB of scores";
#endif
}

AttentionImpl::AttentionImpl(int64_t dim, int64_t heads, bool qkv_bias, bool proj_bias, bool qk_norm,
                             double qk_norm_eps)
    : num_heads(heads) {
  qkv = register_module("qkv", Linear(dim, 3 * dim, qkv_bias, BiasForm::AfterProduct));
  if (qk_norm) {
    q_norm = register_module("q_norm", LayerNorm(dim / heads, qk_norm_eps));
    k_norm = register_module("k_norm", LayerNorm(dim / heads, qk_norm_eps));
  }
  proj = register_module("proj", Linear(dim, dim, proj_bias));
}

at::Tensor AttentionImpl::forward(const at::Tensor& x, const RopeTables* rope) const {
  const int64_t S = x.size(0), T = x.size(1), C = x.size(2), hd = C / num_heads;
  // channel layout of qkv: [3][heads][head dim] -> q, k, v [S, heads, T, hd]
  auto qkv5 = qkv->forward(x).reshape({S, T, 3, num_heads, hd});
  auto qkv_out = qkv5.permute({2, 0, 3, 1, 4});
  auto q = qkv_out[0], k = qkv_out[1], v = qkv_out[2];
  // On a CPU with AVX-512: the norm, its rounding and RoPE in one pass (fused_cpu.h), the same numbers up to the norm's
  // float32 summation order.
  QkNorm qn, kn;
  if (!q_norm.is_empty()) {
    qn = {q_norm->weight, q_norm->bias, q_norm->eps};
    kn = {k_norm->weight, k_norm->bias, k_norm->eps};
  }
  const at::Tensor no_table, &cos = rope ? rope->cos : no_table, &sin = rope ? rope->sin : no_table;
  if (qk_prep_kernel_applies(qkv5, qn, kn, cos, sin)) {
    auto prepared = qk_prep_kernel(qkv5, qn, kn, cos, sin);
    q = prepared.q;
    k = prepared.k;
  } else {
    if (!q_norm.is_empty()) {
      q = q_norm->forward(q).to(v.scalar_type());
      k = k_norm->forward(k).to(v.scalar_type());
    }
    if (rope) {
      q = apply_rope(q, *rope);
      k = apply_rope(k, *rope);
    }
  }
  auto o = attention(q, k, v).transpose(1, 2).reshape({S, T, C});  // heads merged head-major
  return proj->forward(o);
}

BlockImpl::BlockImpl(const BlockOptions& o) {
  norm1 = register_module("norm1", LayerNorm(o.dim, o.ln_eps));
  attn = register_module("attn", Attention(o.dim, o.num_heads, o.qkv_bias, o.proj_bias, o.qk_norm, o.qk_norm_eps));
  if (o.layerscale) ls1 = register_module("ls1", LayerScale(o.dim));
  norm2 = register_module("norm2", LayerNorm(o.dim, o.ln_eps));
  mlp = register_module("mlp", Mlp(o.dim, mlp_hidden_width(o.dim, o.mlp_ratio), o.ffn_bias));
  if (o.layerscale) ls2 = register_module("ls2", LayerScale(o.dim));
}

namespace {
// norm(x) for the matrix product `next`: where that product's dtype differs from the residual stream's (bf16 under
// float32) and the fused kernel takes it, the norm and the cast Linear would do in one pass (fused_cpu.h).
at::Tensor norm_for(const LayerNorm& norm, const at::Tensor& x, const Linear& next) {
  const auto dt = next->weight.scalar_type();
  if (dt != x.scalar_type() && layer_norm_rounded_applies(x, norm->weight, norm->bias, dt))
    return layer_norm_rounded(x, norm->weight, norm->bias, norm->eps, dt);
  return norm->forward(x);
}
// x + γ · branch in one pass (γ float32, the branch in the products' dtype, promoted as in x + γ · branch).
at::Tensor residual(const at::Tensor& x, const at::Tensor& branch, const LayerScale& ls) {
  return ls.is_empty() ? x + branch : at::addcmul(x, branch, ls->gamma);
}
}  // namespace

at::Tensor BlockImpl::forward(const at::Tensor& x_in, const RopeTables* rope) const {
  // The residual stream keeps the norm weights' dtype (float32 under bf16 compute).
  auto x = x_in.scalar_type() == norm1->weight.scalar_type() ? x_in : x_in.to(norm1->weight.scalar_type());
  x = residual(x, attn->forward(norm_for(norm1, x, attn->qkv), rope), ls1);
  return residual(x, mlp->forward(norm_for(norm2, x, mlp->fc1)), ls2);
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
