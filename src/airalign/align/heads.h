// AirAlign's two heads (docs/method.md §3): 3-layer MLPs Linear(in, h) → act → Linear(h, h) → act →
// Linear(h, out) on the frozen π³ pair features.
//   heading_head:     input f_cam (or [f_cam; f_pts]), 2 outputs L2-normalised to ĥ = (cos θ̂, sin θ̂).
//   translation_head: input [f_cam; f_pts] (or f_cam, or f_pts), 1 output through a sigmoid: t̂ ∈ (0, 1).
// Parameter names follow PyTorch's nn.Sequential numbering (heading_head.0.weight, heading_head.2.bias, ...), so
// named_parameters() is the key list of best.safetensors. With standardisation on, the per-feature mean/std of
// the round's training rows are buffers (norm.cam_mean, norm.cam_std, norm.pts_mean, norm.pts_std) applied in
// forward(), so they travel with the weights.
#pragma once

#include <ATen/ATen.h>
#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>

#include "airalign/align/config.h"

namespace airalign::align {

// What rebuilds the heads: the training config's heads settings (TrainConfig::Heads, which holds their defaults)
// and the widths of the features they read.
struct HeadsSpec : TrainConfig::Heads {
  int64_t cam_dim = 0, pts_dim = 0;  // widths of f_cam and f_pts

  static HeadsSpec from(const TrainConfig& c, int64_t cam_dim, int64_t pts_dim);
  int64_t heading_in() const;      // input width of the heading head
  int64_t translation_in() const;  // input width of the translation head
  // The parameters (and standardisation buffers) of heads of this spec, in floating point: no product overflows
  // however large a damaged config's widths are.
  double parameter_count() const;
  nlohmann::json to_json() const;
  static HeadsSpec from_json(const nlohmann::json& j, const std::string& what);
};

// One Linear layer with PyTorch's parameter names (weight [out, in], bias [out]).
class DenseImpl : public torch::nn::Module {
 public:
  DenseImpl(int64_t in, int64_t out);
  // PyTorch's nn.Linear initialisation (kaiming_uniform with a = √5 → U(±1/√in) for weight and bias), seeded.
  void reset(at::Generator& gen);
  at::Tensor weight, bias;
  int64_t in_features, out_features;
};
TORCH_MODULE(Dense);

// The three layers of one head; heads_forward runs them (with the activation between them).
class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int64_t in, int64_t hidden, int64_t out);
  void reset(at::Generator& gen);
  Dense l0{nullptr}, l2{nullptr}, l4{nullptr};  // registered as "0", "2", "4"
};
TORCH_MODULE(Mlp);

struct HeadsOutput {
  at::Tensor heading_raw;   // [N, 2] before normalisation
  at::Tensor heading_unit;  // [N, 2] ĥ
  at::Tensor trans_logit;   // [N]
  at::Tensor trans_norm;    // [N] t̂ = sigmoid(logit)
};

// The tensors the forward pass reads: one model's parameters and standardisation buffers, or those of K models
// stacked along a leading fold dimension (weights [K, out, in], biases [K, out], buffers [K, dim]; the
// fold-batched trainer, align/fold_batch_training.h).
struct HeadsTensors {
  at::Tensor weight[2][3], bias[2][3];              // [heading, translation head][layer "0", "2", "4"]
  at::Tensor cam_mean, cam_std, pts_mean, pts_std;  // defined only with spec.standardize

  // From tensors in the order of named_state(): the parameters (named_parameters() order), then the buffers.
  static HeadsTensors from_state(const HeadsSpec& spec, const std::vector<at::Tensor>& state);
};

// The heads' forward pass (docs/method.md §3) on f_cam [N, cam_dim], f_pts [N, pts_dim] with one model's tensors,
// or on [K, N, ·] inputs with K stacked models' (then every output has the leading K). The module's forward() is
// this function on its own tensors, so both paths compute the same function.
HeadsOutput heads_forward(const HeadsSpec& spec, const HeadsTensors& t, const at::Tensor& f_cam,
                          const at::Tensor& f_pts);

// ĥ = raw / max(‖raw‖₂, 1e-12) over the last dimension, as torch.nn.functional.normalize.
at::Tensor unit_heading(const at::Tensor& raw);
// θ̂ in degrees, in (-180, 180], from (cos, sin) vectors in the last dimension (docs/method.md §3: atan2(ĥ₂, ĥ₁)).
at::Tensor heading_degrees(const at::Tensor& unit);
// t̃ = t̂ (t_max − t_min) + t_min (docs/method.md §3).
at::Tensor denormalize_translation(const at::Tensor& t_norm, double t_min, double t_max);

class AirAlignHeadsImpl : public torch::nn::Module {
 public:
  explicit AirAlignHeadsImpl(HeadsSpec spec);
  // f_cam [N, cam_dim], f_pts [N, pts_dim] in the parameters' dtype and device.
  HeadsOutput forward(const at::Tensor& f_cam, const at::Tensor& f_pts) const;
  // Re-initialises every layer from `seed` (heading head first, then translation head, layer by layer).
  void reset_parameters(uint64_t seed);
  // Sets the standardisation buffers (only when spec.standardize); std values are clamped to >= 1e-6.
  void set_standardization(const at::Tensor& cam_mean, const at::Tensor& cam_std, const at::Tensor& pts_mean,
                           const at::Tensor& pts_std);
  const HeadsSpec& spec() const { return spec_; }

  Mlp heading_head{nullptr}, translation_head{nullptr};

 private:
  HeadsSpec spec_;
};
TORCH_MODULE(AirAlignHeads);

// Every parameter and buffer by its full name ("heading_head.0.weight", "norm.cam_mean", ...), in a fixed order.
std::vector<std::pair<std::string, at::Tensor>> named_state(const AirAlignHeads& m);
// Copies `tensors` (name → tensor) into the model's parameters and buffers with shape checks: every name must be
// present, none may be extra. `what` names the file in errors.
void load_named_state(AirAlignHeads& m, const std::vector<std::pair<std::string, at::Tensor>>& tensors,
                      const std::string& what);

}  // namespace airalign::align
