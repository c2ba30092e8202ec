// airalign's own fused softmax attention for float32 on x86-64 CPUs with AVX2 and FMA, or AVX-512: what `attention`
// runs on such a CPU with either libtorch (1.13 has no fused kernel; 2.x's ran at half this one's rate on the
// project's AMD EPYC: docs/cpu.md §3). Per (sequence, head) the keys and values are packed once into panels two
// vectors wide; each task then takes 24 query rows, computes their scores against every key with a register tile of
// 6 rows × 2 vectors, soft-maxes each row exactly (its maximum, then exp and sum over all keys) and multiplies the
// weights by the values with the same tile. Only 24 × T scores per thread exist at a time; no T × T matrix is made.
// Its numbers are the plain form's up to the order of sums and a polynomial exp of about 1 ulp
// (tests/pi3/precision_test.cpp). bf16 inputs run on avx512_bf16's dot products where the CPU has them (the same
// tiles, pairs of values per float32 lane). The instruction set is picked at run time, so one build serves all.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <string>

namespace airalign::pi3 {

inline constexpr int64_t kAttentionKernelHeadDim = 64;

// The instruction sets the kernel is built for (x86-64 builds only): 8-float vectors with FMA, or 16-float ones; and
// AVX-512 with avx512_bf16, whose dot products take bf16 inputs as they are (float32 inputs run the AVX-512 code).
enum class AttentionIsa { kNone, kAvx2, kAvx512, kAvx512Bf16 };
// The widest set this CPU has (kNone: not an x86-64 build, or a CPU without AVX2 and FMA).
AttentionIsa attention_kernel_best_isa();
// Whether this build and CPU can run the kernel with `isa` (kNone: never).
bool attention_kernel_supported(AttentionIsa isa = attention_kernel_best_isa());
const char* attention_isa_name(AttentionIsa isa);  // "AVX2, FMA", "AVX-512", "AVX-512 BF16", "none"
// What the kernel runs for tensors of this dtype on this CPU: "AVX-512" or "AVX2, FMA" (float32), "AVX-512 BF16"
// (bf16 where the CPU has avx512_bf16), "AVX-512, on float32 copies" (bf16 elsewhere, f16); "" where it runs none.
std::string attention_kernel_form(c10::ScalarType dtype);
// Whether the kernel takes these tensors: float32, or bf16 on a CPU with avx512_bf16, on the CPU, [S, heads, T, 64]
// of one shape, the last dim contiguous (any other strides), no autograd, on a CPU that attention_kernel_supported().
// With float32_copies: whether it takes their float32 copies (bf16 and f16 on any CPU, any strides).
bool attention_kernel_applies(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                              bool float32_copies = false);
// softmax(q kᵀ / 8) v; [S, heads, T, 64] of q's dtype, a view of [S, T, heads, 64] memory, with `isa` (kNone: the
// best one; bf16 needs kAvx512Bf16). bf16: scores, softmax and sums in float32, the weights rounded to bf16 for
// their product with v (as libtorch 2.x's fused CPU kernel does), the output rounded once. Runs on libtorch's thread
// count. Fails (airalign::Error) where attention_kernel_applies() is false or the CPU lacks `isa`.
at::Tensor attention_kernel(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v,
                            AttentionIsa isa = AttentionIsa::kNone);
// The kernel on float32 copies of q, k and v, the result rounded back to q's dtype: what `attention` runs for bf16
// on a CPU without avx512_bf16, and for f16. Fails where attention_kernel_applies(q, k, v, true) is false.
at::Tensor attention_kernel_on_float32_copies(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v);

}  // namespace airalign::pi3
