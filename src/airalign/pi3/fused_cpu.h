// Element-wise passes of π³'s blocks fused on x86-64 CPUs with AVX-512, where libtorch would run several.
//
// q and k for attention in one pass over the qkv projection's output: each head's LayerNorm (the decoder's qk-norm,
// optional) in float32, rounded to the model's dtype as the reference's `.to(v.dtype)` rounds it, then RoPE2D in that
// dtype's arithmetic (each product and their sum rounded as libtorch rounds them), each result written once. What
// `Attention::forward` (layers.h) runs instead of libtorch's cast, norm, cast and the four RoPE passes, which took
// 5 of a decoder block's 60 ms at 448 px in bf16 on the project's AMD EPYC (1.4 ms fused; docs/cpu.md §4).
// The numbers are the unfused form's up to the norm's float32 rounding: its mean and variance are summed in another
// order (tests/pi3/fused_cpu_test.cpp).
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <string>

namespace airalign::pi3 {

// What the fused passes take over for a model of this compute dtype on this CPU: "q/k norm and RoPE (AVX-512)" for
// float32, "q/k norm and RoPE, block norms rounded to bf16 (AVX-512)" for bf16; "" where none runs (another dtype,
// a CPU without AVX-512). `airalign info` shows it.
std::string fused_passes_form(c10::ScalarType dtype);

// A head's LayerNorm: weight and bias [head_dim] (float32), eps. Undefined weight: no norm.
struct QkNorm {
  at::Tensor weight, bias;
  double eps = 1e-5;
  bool defined() const { return weight.defined(); }
};

struct QkPrepared {
  at::Tensor q, k;  // [S, heads, T, head_dim] of the qkv's dtype: views of [S, T, heads, head_dim] memory
};

// Whether the fused pass takes these: qkv [S, T, 3, heads, head_dim] (the projection's output seen per head, last
// dim contiguous) of float32 or bf16 on the CPU, without autograd; head_dim a multiple of 4 and at most 512; norms
// (each defined or not, both the same) float32 [head_dim] on the CPU; rope tables (cos and sin, both defined or
// neither) of the qkv's dtype, [S, 1, T, head_dim] or broadcastable to it, last dim contiguous; at least one of norm
// and rope; a CPU with AVX-512 (avx512f, avx512bw and avx512vl).
bool qk_prep_kernel_applies(const at::Tensor& qkv, const QkNorm& q_norm, const QkNorm& k_norm, const at::Tensor& cos,
                            const at::Tensor& sin);

// n = LayerNorm(x) in float32 (x itself without a norm), rounded to the dtype; then, with rope tables,
// out = round(round(n · cos) + round(swap(n) · sin)), swap exchanging the two quarters of each axis's half (the sign of
// rotate-half is in the sin table, layers.h RopeTables). Runs on libtorch's threads (intraop_parallel_for). Fails
// (airalign::Error) where qk_prep_kernel_applies() is false.
QkPrepared qk_prep_kernel(const at::Tensor& qkv, const QkNorm& q_norm, const QkNorm& k_norm, const at::Tensor& cos,
                          const at::Tensor& sin);

// A block's LayerNorm (float32 residual stream, float32 weights) with its output rounded to `dtype` (bf16) for the
// matrix product that follows, in one pass: what libtorch does as layer_norm and then a cast. The same numbers up to
// the norm's float32 summation order. Whether it takes x [..., C] (float32, CPU, contiguous, no autograd), weight
// and bias [C] (float32, contiguous), dtype bf16, on a CPU with AVX-512 (as qk_prep_kernel_applies):
bool layer_norm_rounded_applies(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias,
                                c10::ScalarType dtype);
// Fails (airalign::Error) where layer_norm_rounded_applies() is false.
at::Tensor layer_norm_rounded(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias, double eps,
                              c10::ScalarType dtype);

}  // namespace airalign::pi3
