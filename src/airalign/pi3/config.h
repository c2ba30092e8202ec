// π³ configuration: every dimension, depth and numerical constant of the network (docs/pi3.md §1, §8). Read from
// JSON (the schema of docs/pi3.md §8, strictly: every value that changes the numbers must be there, unknown keys
// are errors), embedded in a checkpoint's `__metadata__` ("airalign_config"), or the published model's when a
// checkpoint has exactly its layout (docs/pi3.md §9): pi3/config_resolve.h.
#pragma once

#include <nlohmann/json.hpp>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace airalign::io {
class SafetensorsFile;
}

namespace airalign::pi3 {

struct EncoderConfig {
  std::string type = "dinov2_vit_reg";
  int64_t img_size = 518;
  int64_t pos_embed_grid = 37;
  int64_t embed_dim = 1024;
  int64_t depth = 24;
  int64_t num_heads = 16;
  double mlp_ratio = 4.0;
  int64_t num_register_tokens = 4;
  bool layerscale = true;
  bool qkv_bias = true;
  bool proj_bias = true;
  bool ffn_bias = true;
  double ln_eps = 1e-6;
  bool interpolate_antialias = true;
  double interpolate_offset = 0.0;
  std::string interpolate_mode = "bicubic";
};

struct DecoderConfig {
  int64_t dim = 1024;
  int64_t depth = 36;
  int64_t num_heads = 16;
  double mlp_ratio = 4.0;
  bool layerscale = true;
  bool qk_norm = true;
  double qk_norm_eps = 1e-5;  // the block builder does not forward its eps to q/k-norm: PyTorch's default
  double ln_eps = 1e-6;
  int64_t num_register_tokens = 5;
  std::string even_blocks = "frame";
  std::string odd_blocks = "global";
  int64_t concat_last_n = 2;
};

struct RopeConfig {
  double freq = 100.0;
  double F0 = 1.0;  // unused by RoPE2D; kept for the schema
  int64_t pos_shift = 1;
  int64_t special_token_pos = 0;
};

// point_decoder, conf_decoder, camera_decoder: Linear in->embed, `depth` RoPE blocks (frame-local), Linear out.
struct TransformerDecoderConfig {
  int64_t in_dim = 2048;
  int64_t embed_dim = 1024;
  int64_t depth = 5;
  int64_t num_heads = 16;
  double mlp_ratio = 4.0;
  int64_t out_dim = 1024;
  bool layerscale = false;
  bool qk_norm = false;
  double qk_norm_eps = 1e-5;
  double ln_eps = 1e-6;
};

struct PointHeadConfig {
  int64_t in_dim = 1024;
  int64_t output_dim = 3;
  int64_t patch_size = 14;
};

struct CameraHeadConfig {
  int64_t dim = 512;
  int64_t num_res_blocks = 2;
};

struct Pi3Config {
  std::string model = "pi3";
  int64_t patch_size = 14;
  std::array<double, 3> image_mean{0.485, 0.456, 0.406};
  std::array<double, 3> image_std{0.229, 0.224, 0.225};
  EncoderConfig encoder;
  DecoderConfig decoder;
  RopeConfig rope;
  TransformerDecoderConfig point_decoder;
  TransformerDecoderConfig conf_decoder;
  TransformerDecoderConfig camera_decoder{2048, 1024, 5, 16, 4.0, 512};
  PointHeadConfig point_head{1024, 3, 14};
  PointHeadConfig conf_head{1024, 1, 14};
  CameraHeadConfig camera_head;

  // The published π³ (yyfz233/Pi3), docs/pi3.md §8.
  static Pi3Config full() { return Pi3Config{}; }
  // A small π³ of the real architecture (every module and key of the published model, the tiny fixture's
  // dimensions: encoder 64-d x 2 blocks, decoder 64-d x 4, transformer decoders 48-d x 2): the demo's random
  // backbone and the benchmarks' "tiny".
  static Pi3Config small();

  // Throws airalign::Error naming `what` and the offending field: a missing value (only `model`, `rope.F0` and the
  // qk_norm_eps of blocks without qk-norm may be left out), a wrong type, an unknown key, an inconsistent config.
  static Pi3Config from_json(const nlohmann::json& j, const std::string& what);
  static Pi3Config from_file(const std::string& path);
  nlohmann::json to_json() const;

  // Checks the dimensions fit together (encoder dim = decoder dim, decoder output = transformer-decoder input, ...).
  void validate(const std::string& what) const;

  // Feature widths of AirAlign's per-view vectors: c_v (camera head) and p_v (point decoder output).
  int64_t camera_feature_dim() const { return camera_head.dim; }
  int64_t point_feature_dim() const { return point_decoder.out_dim; }
};

// A block's MLP hidden width for its width and mlp_ratio: the reference's int(dim * mlp_ratio), a truncation of the
// double product (a ratio of 2.3 on 48 gives 110, not a rounded 110.4). Every builder of a block uses this.
int64_t mlp_hidden_width(int64_t dim, double mlp_ratio);
// The ratio a config states for a hidden width read off a checkpoint: hidden / dim, raised by the last bits where
// the division's rounding would make mlp_hidden_width give one less.
double mlp_ratio_for(int64_t hidden, int64_t dim);

}  // namespace airalign::pi3
