// bf16 over the full depth of π³: the published architecture (24 encoder + 36 decoder + 3 x 5 transformer-decoder
// blocks, 959M parameters) with seeded random weights in the real layout, run in f32 and in bf16 (trunk matmuls in
// bf16, residual stream, norms and heads in f32: pi3/model.h Precision) on the same two views, on the test device.
// The tolerances are what bf16 reaches here, measured, with a margin; docs/pi3.md §5 states them.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <iostream>

#include "airalign/config.h"
#include "airalign/pi3/model.h"
#include "test_util.h"

namespace airalign::pi3 {
namespace {

// Relative L2 error ||a - ref|| / ||ref||, in float64 on the CPU.
double rel_l2(const at::Tensor& a, const at::Tensor& ref) {
  auto x = a.to(at::kCPU, at::kDouble), r = ref.to(at::kCPU, at::kDouble);
  return (x - r).norm().item<double>() / std::max(1e-30, r.norm().item<double>());
}

// Two smooth, different views (the fixture's image formula) at 112 x 112: 8 x 8 patches.
at::Tensor two_views() {
  auto h = at::arange(112, at::kDouble).view({1, 1, 112, 1});
  auto w = at::arange(112, at::kDouble).view({1, 1, 1, 112});
  auto c = at::arange(3, at::kDouble).view({1, 3, 1, 1});
  std::vector<at::Tensor> views;
  for (int n = 0; n < 2; ++n)
    views.push_back((0.5 + 0.45 * at::sin(0.31 * h * (1 + 0.1 * c) + 0.17 * w + 1.7 * c + 0.9 * n) *
                               at::cos(0.05 * (h - w) + 0.4 * n))
                        .clamp(0, 1));
  return at::cat(views, 0).unsqueeze(0).to(at::kFloat);  // [1, 2, 3, 112, 112]
}

TEST(Pi3Precision, Bf16OverTheFullDepthStaysWithinItsMeasuredTolerances) {
  if (AIRALIGN_SANITIZED) GTEST_SKIP() << "a 959M-parameter model under ASan: the normal builds run this test";
  Pi3 m(Pi3Config::full());
  init_random_weights(*m, 11);
  const auto dev = test::device();
  const auto imgs = two_views().to(dev);
  at::NoGradGuard ng;
  m->set_precision(Precision::make(at::kFloat, dev));
  Taps f32;
  m->forward(imgs, &f32);
  m->set_precision(Precision::make(at::kBFloat16, dev));
  Taps bf;
  m->forward(imgs, &bf);
  // Measured on the CPU here (Intel Xeon with AMX and avx512_bf16, 2 threads), seeds 3, 5 and 11, libtorch 1.13
  // and 2.11 alike (relative L2 against the f32 run): encoder output 5.2e-3..5.4e-3, decoder output 6.2e-3..6.8e-3,
  // c_v (cam_more_mlps) 5.9e-3..6.5e-3, p_v (point_dec_patch_mean) 5.6e-3..7.1e-3, poses 3.3e-3..6.1e-3, local
  // points 1.10e-2..1.17e-2, conf 7.6e-3..8.4e-3. The bounds are about 1.7x the worst seen. Random weights, not the
  // trained checkpoint: its activations may spread otherwise (docs/pi3.md §5).
  struct Bound {
    const char* tap;
    double rel;
  };
  for (const auto& b : {Bound{"enc_patch_tokens", 9e-3}, Bound{"dec_out", 1.2e-2}, Bound{"cam_more_mlps", 1.1e-2},
                        Bound{"point_dec_patch_mean", 1.2e-2}, Bound{"camera_poses", 1.1e-2},
                        Bound{"local_points", 2e-2}, Bound{"conf", 1.5e-2}}) {
    ASSERT_TRUE(f32.count(b.tap) && bf.count(b.tap)) << b.tap;
    const double e = rel_l2(bf.at(b.tap), f32.at(b.tap));
    std::cout << "bf16 vs f32 over the full depth on " << dev.str() << ": " << b.tap << " relative L2 " << e
              << " (bound " << b.rel << ")\n";
    EXPECT_LE(e, b.rel) << b.tap;
    EXPECT_GT(e, 0.0) << b.tap << ": bf16 gave f32's numbers, so it did not run in bf16";
  }
  // and the heads really run in f32 under bf16 (the reference forces them to f32)
  EXPECT_EQ(bf.at("cam_more_mlps").scalar_type(), at::kFloat);
}

}  // namespace
}  // namespace airalign::pi3
