#include "airalign/pi3/flops.h"

#include <cmath>

namespace airalign::pi3 {

namespace {

// One pre-norm block over T tokens of width C, attention sequences of length S, MLP hidden M.
double block(double T, double S, double C, double M) {
  return 2 * T * C * 3 * C     // qkv
         + 2 * T * S * C       // q kᵀ (all heads)
         + 2 * T * S * C       // attention · v
         + 2 * T * C * C       // proj
         + 2 * T * C * M * 2;  // fc1 + fc2
}

double td(const TransformerDecoderConfig& t, double tokens, double L) {
  double M = static_cast<double>(mlp_hidden_width(t.embed_dim, t.mlp_ratio));
  return 2 * tokens * t.in_dim * t.embed_dim + t.depth * block(tokens, L, t.embed_dim, M) +
         2 * tokens * t.embed_dim * t.out_dim;
}

double encoder_one(const Pi3Config& c, int64_t H, int64_t W) {
  const auto& e = c.encoder;
  double hw = static_cast<double>((H / c.patch_size) * (W / c.patch_size));
  double L = hw + 1 + e.num_register_tokens;
  double M = static_cast<double>(mlp_hidden_width(e.embed_dim, e.mlp_ratio));
  return 2 * hw * 3 * c.patch_size * c.patch_size * e.embed_dim + e.depth * block(L, L, e.embed_dim, M);
}

double decoder(const Pi3Config& c, int64_t N, double hw) {
  const auto& d = c.decoder;
  double L = hw + d.num_register_tokens, M = static_cast<double>(mlp_hidden_width(d.dim, d.mlp_ratio)), total = 0;
  for (int64_t i = 0; i < d.depth; ++i) {
    bool global = (i % 2 == 0 ? d.even_blocks : d.odd_blocks) == "global";
    total += block(N * L, global ? N * L : L, d.dim, M);
  }
  return total;
}

double camera_head(const Pi3Config& c, double views, double hw) {
  double C = c.camera_head.dim;
  return c.camera_head.num_res_blocks * 3 * 2 * views * hw * C * C + views * (2 * 2 * C * C + 2 * C * 12);
}

}  // namespace

double encoder_flops_per_image(const Pi3Config& c, int64_t H, int64_t W) {
  return encoder_one(c, H, W);
}

FlopCount forward_flops(const Pi3Config& c, int64_t B, int64_t N, int64_t H, int64_t W) {
  FlopCount f;
  const double hw = static_cast<double>((H / c.patch_size) * (W / c.patch_size));
  const double L = hw + c.decoder.num_register_tokens, V = static_cast<double>(B * N);
  f.encoder = V * encoder_one(c, H, W);
  f.decoder = B * decoder(c, N, hw);
  f.point_decoder = td(c.point_decoder, V * L, L);
  f.conf_decoder = td(c.conf_decoder, V * L, L);
  f.camera_decoder = td(c.camera_decoder, V * L, L);
  const double pp = static_cast<double>(c.patch_size * c.patch_size);
  f.heads = 2 * V * hw * c.point_head.in_dim * 3 * pp + 2 * V * hw * c.conf_head.in_dim * pp + camera_head(c, V, hw);
  return f;
}

FlopCount feature_flops_per_pair(const Pi3Config& c, int64_t H, int64_t W) {
  FlopCount f;
  const double hw = static_cast<double>((H / c.patch_size) * (W / c.patch_size));
  const double L = hw + c.decoder.num_register_tokens;
  f.decoder = decoder(c, 2, hw);
  f.point_decoder = td(c.point_decoder, 2 * L, L);
  f.camera_decoder = td(c.camera_decoder, 2 * L, L);
  f.heads = camera_head(c, 2, hw);
  return f;
}

}  // namespace airalign::pi3
