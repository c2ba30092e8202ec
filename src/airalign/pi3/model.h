// π³ (github.com/yyfz/Pi3): DINOv2-reg encoder, alternating frame/global decoder with 5 registers, point / conf /
// camera transformer decoders, pixel heads and the camera head (docs/pi3.md §2). Module and parameter
// names equal the official checkpoint's keys, so named_parameters() + named_buffers() *is* its key list.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/container/modulelist.h>

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <tuple>

#include "airalign/pi3/config.h"
#include "airalign/pi3/config_resolve.h"
#include "airalign/pi3/layers.h"

namespace airalign::io {
class SafetensorsFile;
}

namespace airalign::pi3 {

// Intermediate tensors by name (tests/data/pi3_tiny/README.md's names), filled when a forward is given a Taps*.
using Taps = std::map<std::string, at::Tensor>;

// Where and in which precision the model runs. compute: matmul weights and their inputs; act: residual stream,
// norms, tokens; head: point/conf/camera heads (float32 whenever compute is reduced, as in the reference).
struct Precision {
  c10::ScalarType compute = c10::kFloat;
  c10::ScalarType act = c10::kFloat;
  c10::ScalarType head = c10::kFloat;
  c10::Device device = c10::kCPU;
  static Precision make(c10::ScalarType dtype, c10::Device device);
};

// The patch-embedding convolution's parameters (kernel = stride = patch): proj.weight [dim, 3, p, p], proj.bias.
class ConvProjImpl : public torch::nn::Module {
 public:
  ConvProjImpl(int64_t patch, int64_t dim);
  at::Tensor weight, bias;
};
TORCH_MODULE(ConvProj);

class PatchEmbedImpl : public torch::nn::Module {
 public:
  PatchEmbedImpl(int64_t patch, int64_t dim);
  at::Tensor forward(const at::Tensor& x) const;  // [V,3,H,W] -> [V, ph*pw, dim] (row-major grid)
  ConvProj proj{nullptr};
  int64_t patch;
};
TORCH_MODULE(PatchEmbed);

class EncoderImpl : public torch::nn::Module {
 public:
  explicit EncoderImpl(const Pi3Config& c);
  // images normalised, [V, 3, H, W] -> final-norm patch tokens [V, ph*pw, dim]
  at::Tensor forward(const at::Tensor& x, Taps* taps) const;
  at::Tensor pos_embed_for(int64_t ph, int64_t pw, c10::ScalarType dtype) const;  // cached per grid size
  // Uses `table` ([1, 1 + ph*pw, dim]) as the resized pos-embed for this grid from now on: the fixture tests use it
  // to separate libtorch's own float32 resize kernel (which differs between libtorch releases by about one float32
  // ulp, docs/pi3.md §3) from everything after it.
  void set_pos_embed_for(int64_t ph, int64_t pw, const at::Tensor& table) const;
  void clear_cache() const {
    std::lock_guard<std::mutex> lock(cache_mu_);
    pos_cache_.clear();
  }

  at::Tensor cls_token, pos_embed, register_tokens;
  PatchEmbed patch_embed{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  LayerNorm norm{nullptr};
  EncoderConfig cfg;
  int64_t patch_size;

 private:
  mutable std::mutex cache_mu_;
  mutable std::map<std::tuple<int64_t, int64_t, int, std::string>, at::Tensor> pos_cache_;
};
TORCH_MODULE(Encoder);

class TransformerDecoderImpl : public torch::nn::Module {
 public:
  explicit TransformerDecoderImpl(const TransformerDecoderConfig& c);
  at::Tensor forward(const at::Tensor& hidden, const RopeTables& rope) const;  // frame-local blocks
  Linear projects{nullptr}, linear_out{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  TransformerDecoderConfig cfg;
};
TORCH_MODULE(TransformerDecoder);

// LinearPts3d: Linear to k·p² per patch token, pixel-shuffled to [V, H, W, k].
class LinearPts3dImpl : public torch::nn::Module {
 public:
  LinearPts3dImpl(const PointHeadConfig& c);
  at::Tensor forward(const at::Tensor& tokens /*[V, hw, C]*/, int64_t ph, int64_t pw) const;
  Linear proj{nullptr};
  int64_t patch, k;
};
TORCH_MODULE(LinearPts3d);

class ResConvBlockImpl : public torch::nn::Module {
 public:
  explicit ResConvBlockImpl(int64_t dim);
  at::Tensor forward(const at::Tensor& x) const;  // x + relu(L3(relu(L2(relu(L1 x)))))
  Linear res_conv1{nullptr}, res_conv2{nullptr}, res_conv3{nullptr};
};
TORCH_MODULE(ResConvBlock);

struct CameraHeadOutput {
  at::Tensor resconv;              // [V, hw, C] after the residual blocks
  at::Tensor avgpool;              // [V, C] mean over the patch grid
  at::Tensor more_mlps;            // [V, C] AirAlign's c_v
  at::Tensor fc_t, fc_rot, poses;  // [V,3], [V,9], [V,4,4] (undefined when only features were asked for)
};

class CameraHeadImpl : public torch::nn::Module {
 public:
  explicit CameraHeadImpl(const CameraHeadConfig& c);
  CameraHeadOutput forward(const at::Tensor& tokens /*[V, hw, C]*/, bool with_pose) const;
  torch::nn::ModuleList res_conv{nullptr}, more_mlps{nullptr};
  Linear fc_t{nullptr}, fc_rot{nullptr};
};
TORCH_MODULE(CameraHead);

// Rotation closest to the row-normalised 3×3 (docs/pi3.md §2.6, step 5): R = U diag(1, 1, det(U Vᵀ)) Vᵀ.
at::Tensor svd_orthogonalize(const at::Tensor& r9 /*[V, 9]*/);

struct Pi3Output {
  at::Tensor points, local_points, conf, camera_poses;  // [B,N,H,W,3], [B,N,H,W,3], [B,N,H,W,1], [B,N,4,4]
};

struct DecoderOutput {
  at::Tensor hidden;  // [B*N, L, C*concat_last_n], registers included
  at::Tensor pos;     // [B*N, L, 2] int64
};

// AirAlign's per-view feature vectors (docs/method.md §2.3).
struct ViewFeatures {
  at::Tensor cam;  // [V, camera_head.dim]   c_v: camera head after res blocks, avg-pool and more_mlps
  at::Tensor pts;  // [V, point_decoder.out_dim]  p_v: patch-token mean of the point decoder's output
};

// Which of π³'s weights a load fills. Features: what Pi3Impl::features() runs (encoder, decoder, camera decoder and
// camera head up to more_mlps, point decoder); the confidence decoder and head, the point head and the camera
// head's fc_t / fc_rot stay empty (0 elements), so they take no memory and their pages of the file are never read.
enum class Parts { All, Features };
// Whether a checkpoint key is one that Parts::Features loads.
bool on_feature_path(const std::string& key);

class Pi3Impl : public torch::nn::Module {
 public:
  explicit Pi3Impl(const Pi3Config& c);

  // Full π³: images [B, N, 3, H, W] in [0, 1] (H, W multiples of the patch size). Refused on a model loaded with
  // Parts::Features.
  Pi3Output forward(const at::Tensor& images, Taps* taps = nullptr) const;

  // Encoder per view: images [V, 3, H, W] in [0, 1] -> patch tokens [V, ph*pw, dim] (activation dtype).
  at::Tensor encode(const at::Tensor& images, Taps* taps = nullptr) const;
  // Alternating decoder over B view-sets of N views; tokens [B*N, ph*pw, dim].
  DecoderOutput decode(const at::Tensor& tokens, int64_t B, int64_t N, int64_t ph, int64_t pw,
                       Taps* taps = nullptr) const;
  // The feature path: decoder, camera decoder + camera head up to more_mlps, point decoder + patch mean; no conf
  // decoder, no pixel heads, no SVD.
  ViewFeatures features(const at::Tensor& tokens, int64_t B, int64_t N, int64_t ph, int64_t pw) const;

  // Moves/casts every parameter to `p` (trunk matmul weights -> compute, heads -> head, the rest -> act).
  void set_precision(const Precision& p);
  const Precision& precision() const { return prec_; }
  const Pi3Config& config() const { return cfg_; }
  Parts parts() const { return parts_; }
  void set_parts(Parts p) { parts_ = p; }  // load_weights records what it filled
  // dtype each parameter/buffer should have under `p`.
  std::map<std::string, c10::ScalarType> target_dtypes(const Precision& p) const;

  at::Tensor register_token, image_mean, image_std;
  Encoder encoder{nullptr};
  torch::nn::ModuleList decoder{nullptr};
  TransformerDecoder point_decoder{nullptr}, conf_decoder{nullptr}, camera_decoder{nullptr};
  LinearPts3d point_head{nullptr}, conf_head{nullptr};
  CameraHead camera_head{nullptr};

  // Held so that zero-copy parameters (aliasing a mapped checkpoint) keep their file alive.
  std::shared_ptr<const io::SafetensorsFile> weights_file;

 private:
  at::Tensor positions(int64_t V, int64_t ph, int64_t pw) const;
  int64_t position_bound(int64_t ph, int64_t pw) const;  // every value of positions() is below it (host-side)
  at::Tensor patch_mean(const at::Tensor& x) const;  // [V, L, C] -> mean over patch tokens [V, C]
  bool is_global_block(int64_t i) const;
  Pi3Config cfg_;
  Precision prec_;
  Parts parts_ = Parts::All;
};
TORCH_MODULE(Pi3);

// Every parameter and buffer with its name and shape (the checkpoint layout), in registration order.
std::vector<std::pair<std::string, std::vector<int64_t>>> state_layout(const Pi3Impl& m);

struct LoadStats {
  int64_t tensors = 0, zero_copy = 0, converted = 0;
  int64_t parameters = 0;  // element count of the parameters loaded (buffers excluded)
  int64_t skipped = 0, skipped_parameters = 0;  // tensors (and their parameter elements) left empty by Parts
  uint64_t bytes_paged = 0;                     // bytes of the file's data section paged in (zero-copy tensors)
  uint64_t bytes_released = 0;                  // file pages dropped again after their tensor was converted
  double seconds = 0;           // the whole load, prefault included
  double prefault_seconds = 0;  // paging in the mapping that zero-copy tensors alias (0 when none do)
};

// Strict load: every key of the model present in the file with the same shape and every key of the file used.
// On failure the error lists missing, unexpected and mismatched keys. Tensors already in the target dtype on the
// CPU alias the mapping (no copy); the mapping is then paged in at once (SafetensorsFile::prefault), so the first
// forward pass runs as fast as the next. With Parts::Features every key is still checked (names, shapes, dtypes),
// but only the feature path's tensors are read, converted or paged in.
LoadStats load_weights(Pi3Impl& model, std::shared_ptr<const io::SafetensorsFile> file, const Precision& p,
                       Parts parts = Parts::All);

// Builds a model from a checkpoint: config from `config_path` or inferred, then a strict load.
struct LoadedPi3 {
  Pi3 model{nullptr};
  ResolvedConfig config;
  LoadStats stats;
};
LoadedPi3 load_pi3(const std::string& weights_path, const std::string& config_path, const Precision& p,
                   Parts parts = Parts::All);

// Seeded random weights in the real layout (for tests, benchmarks and the offline demo): Linear weights
// N(0, 1/fan_in), biases N(0, 0.02²), norms γ=1+N(0, 0.1²) β=N(0, 0.02²), layer-scale γ~U(0.1, 0.5),
// tokens/pos-embed N(0, 0.5²), image mean/std the ImageNet values. Same seed, same weights.
void init_random_weights(Pi3Impl& model, uint64_t seed);

int64_t count_parameters(const Pi3Impl& m);

}  // namespace airalign::pi3
