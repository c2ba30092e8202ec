#include "airalign/data/synth_render.h"

#include <algorithm>
#include <cmath>

#include "airalign/data/synth_shade.h"

namespace airalign::data::synth_detail {

// Adaptive anti-aliasing: one sample at every pixel corner (shared by 4 pixels); where the 4 corners of a pixel
// differ by more than kRefine in some channel (an edge, a window, a road marking), S x S more samples inside it.
// About 1.5 rays per pixel instead of S^2 on these scenes, for the same edges as plain S x S supersampling.
std::vector<uint8_t> render(const Scene& s, const SynthCamera& cam, int supersample) {
  const int W = cam.width, H = cam.height, S = std::max(1, supersample);
  constexpr double kRefine = 0.04;
  std::vector<uint8_t> out(static_cast<size_t>(W) * static_cast<size_t>(H) * 3);
  auto sample = [&](double u, double v) {
    Vec3 o, d;
    camera_ray(cam, u, v, o, d);
    Hit h = trace(s, o, d);
    return clamp01(h.hit ? shade(s, h, d) : kSky);
  };
  auto put = [&](int i, int j, Vec3 c) {
    uint8_t* px = &out[(static_cast<size_t>(i) * static_cast<size_t>(W) + static_cast<size_t>(j)) * 3];
    px[0] = static_cast<uint8_t>(std::lround(c.x * 255.0));
    px[1] = static_cast<uint8_t>(std::lround(c.y * 255.0));
    px[2] = static_cast<uint8_t>(std::lround(c.z * 255.0));
  };
  if (S == 1) {
    for (int i = 0; i < H; ++i)
      for (int j = 0; j < W; ++j) put(i, j, sample(j + 0.5, i + 0.5));
    return out;
  }
  std::vector<Vec3> top(static_cast<size_t>(W) + 1), bottom(static_cast<size_t>(W) + 1);
  for (int j = 0; j <= W; ++j) top[static_cast<size_t>(j)] = sample(j, 0);
  for (int i = 0; i < H; ++i) {
    for (int j = 0; j <= W; ++j) bottom[static_cast<size_t>(j)] = sample(j, i + 1);
    for (int j = 0; j < W; ++j) {
      const Vec3 c[4] = {top[static_cast<size_t>(j)], top[static_cast<size_t>(j) + 1], bottom[static_cast<size_t>(j)],
                         bottom[static_cast<size_t>(j) + 1]};
      Vec3 lo = c[0], hi = c[0], sum;
      for (const Vec3& v : c) {
        lo = {std::min(lo.x, v.x), std::min(lo.y, v.y), std::min(lo.z, v.z)};
        hi = {std::max(hi.x, v.x), std::max(hi.y, v.y), std::max(hi.z, v.z)};
        sum = sum + v;
      }
      if (std::max({hi.x - lo.x, hi.y - lo.y, hi.z - lo.z}) <= kRefine) {
        put(i, j, sum * 0.25);
        continue;
      }
      Vec3 acc = sum * 0.25;  // the corners count as one sample
      for (int sy = 0; sy < S; ++sy)
        for (int sx = 0; sx < S; ++sx) acc = acc + sample(j + (sx + 0.5) / S, i + (sy + 0.5) / S);
      put(i, j, acc * (1.0 / (S * S + 1)));
    }
    std::swap(top, bottom);
  }
  return out;
}

}  // namespace airalign::data::synth_detail
