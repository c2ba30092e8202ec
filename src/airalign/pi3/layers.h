// The building blocks of π³ (docs/pi3.md §2–§5): linear/norm/layer-scale modules whose parameters carry
// the checkpoint's names, RoPE2D, softmax attention, the pre-norm block used by the encoder, the decoder and the
// transformer decoders, and the DINOv2-reg positional-embedding interpolation.
//
// Precision: `Linear`/`PatchEmbed` weights hold the compute dtype (bf16 on a GPU); norms, layer-scale, tokens and
// the residual stream hold the activation dtype (f32 whenever compute is bf16/f16), which is what the reference
// computes under CUDA bf16 autocast. Every forward casts its input to its own weight dtype.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/pimpl.h>

#include <map>
#include <tuple>

namespace airalign::pi3 {

// Where a Linear adds its bias. at::linear hands it to the product (one rounding of product + bias); on the CPU in
// bf16, oneDNN runs that as an accumulate-into-output product, 4-12 % slower than the plain product for the blocks'
// widening products (qkv, 3x the width; fc1, 4x) with either libtorch. Those two are built with AfterProduct: on the
// CPU in bf16 they round the plain product to bf16 and then add the bias (a second rounding; docs/cpu.md §4).
// Every other Linear, and these two in float32 or on a GPU, keep at::linear.
enum class BiasForm { InProduct, AfterProduct };
// Whether AfterProduct takes effect for this input: bf16 on the CPU.
bool bias_after_product_applies(const at::Tensor& input);

class LinearImpl : public torch::nn::Module {
 public:
  LinearImpl(int64_t in, int64_t out, bool bias = true, BiasForm form = BiasForm::InProduct);
  at::Tensor forward(const at::Tensor& x) const;
  at::Tensor weight, bias;  // weight [out, in] (PyTorch layout)
  BiasForm bias_form;
};
TORCH_MODULE(Linear);

class LayerNormImpl : public torch::nn::Module {
 public:
  LayerNormImpl(int64_t dim, double eps);
  at::Tensor forward(const at::Tensor& x) const;  // output in the weight's dtype
  at::Tensor weight, bias;
  double eps;
};
TORCH_MODULE(LayerNorm);

class LayerScaleImpl : public torch::nn::Module {
 public:
  explicit LayerScaleImpl(int64_t dim);
  at::Tensor gamma;  // the block applies it with its residual (x + γ · branch in one addcmul)
};
TORCH_MODULE(LayerScale);

class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int64_t dim, int64_t hidden, bool bias);
  at::Tensor forward(const at::Tensor& x) const;  // fc2(GELU_erf(fc1(x)))
  Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(Mlp);

// RoPE2D tables gathered for one position tensor: cos/sin for the y half and the x half, [S, 1, T, D] each.
struct RopeTables {
  // [S, 1, T, head_dim]: the y axis's half then the x axis's; sin with rotate-half's sign folded in (the first
  // quarter of each half negated)
  at::Tensor cos, sin;
  RopeTables reshaped(int64_t S, int64_t T) const;  // same data seen as S sequences of T tokens
};

// RoPE2D (croco/π³), frequency base `base`: θ_k = base^(-2k/D) computed in float32, angles p·θ in float32 and cast
// to the working dtype before cos/sin (docs/pi3.md §4). `head_dim` is the full head dim (D = head_dim / 2 per axis).
// `positions` bounds the values in `pos` (all < positions); -1 reads the bound from `pos`, which waits for the device
// (a GPU sync): callers that know it pass it. The tables do not depend on it beyond its being large enough.
RopeTables make_rope_tables(const at::Tensor& pos /*[S, T, 2] int64 (y, x)*/, int64_t head_dim, double base,
                            c10::ScalarType dtype, int64_t positions = -1);
// tokens [S, heads, T, head_dim]: first half rotated by y, second by x, rotate-half pairing.
at::Tensor apply_rope(const at::Tensor& tokens, const RopeTables& t);

// softmax(q kᵀ / sqrt(d)) v over [S, heads, T, d]. On a CPU with AVX2 and FMA or AVX-512 and head dim 64, with
// either libtorch: airalign's fused kernel (attention_cpu.h; bf16/f16 on float32 copies). Otherwise libtorch 2.x:
// the fused scaled_dot_product_attention (chunked over sequences to bound a fallback's score matrix to about
// 512 MiB); 1.13: attention_blocked with attention_block_rows() query rows (no T×T score matrix, in any dtype),
// over chunks of sequences.
at::Tensor attention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v);

// The two exact forms of softmax attention (scale 1/sqrt(d), no mask) behind `attention` on libtorch 1.13, public
// for tests and bench_attention. attention_plain makes the whole [S, heads, T, T] score matrix; attention_blocked
// takes `rows` query rows at a time against every key ([S, heads, rows, T] scores at a time). The same numbers up
// to rounding: each row's softmax sees every key. bf16/f16 scores are soft-maxed in float32, as autocast does.
at::Tensor attention_plain(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v);
at::Tensor attention_blocked(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v, int64_t rows);
// The block the 1.13 path uses for S sequences of T tokens and H heads: the largest multiple of 64 rows whose
// float32 scores (S·H·rows·T·4 bytes) fit kAttentionBlockBytes, at least 64. 72 MiB gives 512 rows for a pair's
// global attention at 448 (T = 2058) and 128 for 8 views (T = 8232), the fastest block sizes measured on a
// 2-core Xeon (docs/cpu.md §3): as fast as the whole matrix for a pair, 27 % faster for 8 views.
inline constexpr int64_t kAttentionBlockBytes = int64_t{72} << 20;
int64_t attention_block_rows(int64_t S, int64_t H, int64_t T);

// The kernel `attention` runs on this device and dtype, for π³'s head dim 64: "airalign fused kernel (AVX-512)",
// "(AVX2, FMA)", "(AVX-512 BF16)" (attention_kernel_form: bf16 on avx512_bf16, or "..., on float32 copies)" for
// bf16/f16 elsewhere); else with libtorch 2.x its fused
// scaled_dot_product_attention and the backend that picks ("sdpa:flash_attention", "sdpa:math", ...), with 1.13
// "math, query blocks" (attention_blocked).
std::string attention_backend(c10::Device device, c10::ScalarType dtype);

class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int64_t dim, int64_t num_heads, bool qkv_bias, bool proj_bias, bool qk_norm, double qk_norm_eps);
  at::Tensor forward(const at::Tensor& x, const RopeTables* rope) const;
  Linear qkv{nullptr}, proj{nullptr};
  LayerNorm q_norm{nullptr}, k_norm{nullptr};
  int64_t num_heads;
};
TORCH_MODULE(Attention);

struct BlockOptions {
  int64_t dim, num_heads;
  double mlp_ratio = 4.0;
  bool qkv_bias = true, proj_bias = true, ffn_bias = true;
  bool layerscale = true;
  bool qk_norm = false;
  double qk_norm_eps = 1e-5;
  double ln_eps = 1e-6;
};

// Pre-norm transformer block: x += ls1(attn(norm1 x)); x += ls2(mlp(norm2 x)). LayerScale and q/k-norm optional.
class BlockImpl : public torch::nn::Module {
 public:
  explicit BlockImpl(const BlockOptions& o);
  at::Tensor forward(const at::Tensor& x, const RopeTables* rope) const;
  LayerNorm norm1{nullptr}, norm2{nullptr};
  Attention attn{nullptr};
  LayerScale ls1{nullptr}, ls2{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(Block);

// DINOv2-reg pos-embed resize (docs/pi3.md §3): grid part cast to float32, bicubic antialiased by output size (offset
// 0) or by scale factor (grid + offset)/grid when `offset` != 0; result cast to `out_dtype`. [1, 1 + ph*pw, D].
at::Tensor interpolate_pos_embed(const at::Tensor& pos_embed /*[1, 1+G*G, D]*/, int64_t ph, int64_t pw, bool antialias,
                                 double offset, const std::string& mode, c10::ScalarType out_dtype);

}  // namespace airalign::pi3
