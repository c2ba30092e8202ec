#include "airalign/align/heads.h"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <map>

#include "airalign/common/error.h"
#include "airalign/io/json.h"

namespace airalign::align {

int64_t HeadsSpec::heading_in() const {
  return heading_input == "cam" ? cam_dim : cam_dim + pts_dim;
}

int64_t HeadsSpec::translation_in() const {
  if (translation_input == "cam") return cam_dim;
  if (translation_input == "pts") return pts_dim;
  return cam_dim + pts_dim;
}

nlohmann::json HeadsSpec::to_json() const {
  return {{"cam_dim", cam_dim},
          {"pts_dim", pts_dim},
          {"hidden", hidden},
          {"activation", activation},
          {"heading_input", heading_input},
          {"translation_input", translation_input},
          {"standardize", standardize}};
}

HeadsSpec HeadsSpec::from(const TrainConfig& c, int64_t cam_dim, int64_t pts_dim) {
  HeadsSpec s;
  static_cast<TrainConfig::Heads&>(s) = c.heads;
  s.cam_dim = cam_dim;
  s.pts_dim = pts_dim;
  return s;
}

HeadsSpec HeadsSpec::from_json(const nlohmann::json& j, const std::string& what) {
  HeadsSpec s;
  s.cam_dim = io::require_int(j, "cam_dim", what);
  s.pts_dim = io::require_int(j, "pts_dim", what);
  s.hidden = io::require_int(j, "hidden", what);
  s.activation = io::require_string(j, "activation", what);
  s.heading_input = io::require_string(j, "heading_input", what);
  s.translation_input = io::require_string(j, "translation_input", what);
  s.standardize = io::require_bool(j, "standardize", what);
  if (s.cam_dim <= 0 || s.pts_dim <= 0) fail("{}: heads dims must be positive", what);
  s.validate(what);  // the vocabulary a training config accepts
  return s;
}

DenseImpl::DenseImpl(int64_t in, int64_t out) : in_features(in), out_features(out) {
  weight = register_parameter("weight", at::zeros({out, in}));
  bias = register_parameter("bias", at::zeros({out}));
}

void DenseImpl::reset(at::Generator& gen) {
  at::NoGradGuard ng;
  const double bound = 1.0 / std::sqrt(static_cast<double>(in_features));
  auto w = at::empty({out_features, in_features}, at::kFloat).uniform_(-bound, bound, gen);
  auto b = at::empty({out_features}, at::kFloat).uniform_(-bound, bound, gen);
  weight.copy_(w);
  bias.copy_(b);
}

MlpImpl::MlpImpl(int64_t in, int64_t hidden, int64_t out, std::string activation) : activation_(std::move(activation)) {
  l0 = register_module("0", Dense(in, hidden));
  l2 = register_module("2", Dense(hidden, hidden));
  l4 = register_module("4", Dense(hidden, out));
}

namespace {
at::Tensor activate(const at::Tensor& x, const std::string& a) {
  if (a == "gelu") return at::gelu(x);
  if (a == "gelu_tanh") return at::gelu(x, "tanh");
  if (a == "relu") return at::relu(x);
  if (a == "silu") return at::silu(x);
  fail("heads: unknown activation \"{}\"", a);
}
}  // namespace

at::Tensor MlpImpl::forward(const at::Tensor& x) const {
  auto h = activate(l0->forward(x), activation_);
  h = activate(l2->forward(h), activation_);
  return l4->forward(h);
}

void MlpImpl::reset(at::Generator& gen) {
  l0->reset(gen);
  l2->reset(gen);
  l4->reset(gen);
}

at::Tensor unit_heading(const at::Tensor& raw) {
  return raw / raw.norm(2, /*dim=*/{1}, /*keepdim=*/true).clamp_min(1e-12);
}

at::Tensor heading_degrees(const at::Tensor& unit) {
  return at::atan2(unit.select(1, 1), unit.select(1, 0)) * (180.0 / M_PI);
}

at::Tensor denormalize_translation(const at::Tensor& t_norm, double t_min, double t_max) {
  return t_norm * (t_max - t_min) + t_min;
}

namespace {
// The standardisation buffers live in a submodule so that their names read norm.cam_mean etc.
class NormImpl : public torch::nn::Module {
 public:
  NormImpl(int64_t cam, int64_t pts) {
    cam_mean = register_buffer("cam_mean", at::zeros({cam}));
    cam_std = register_buffer("cam_std", at::ones({cam}));
    pts_mean = register_buffer("pts_mean", at::zeros({pts}));
    pts_std = register_buffer("pts_std", at::ones({pts}));
  }
  at::Tensor cam_mean, cam_std, pts_mean, pts_std;
};
TORCH_MODULE(Norm);
}  // namespace

AirAlignHeadsImpl::AirAlignHeadsImpl(HeadsSpec spec) : spec_(std::move(spec)) {
  if (spec_.cam_dim <= 0 || spec_.pts_dim <= 0) fail("heads: feature widths must be positive");
  heading_head = register_module("heading_head", Mlp(spec_.heading_in(), spec_.hidden, 2, spec_.activation));
  translation_head =
      register_module("translation_head", Mlp(spec_.translation_in(), spec_.hidden, 1, spec_.activation));
  if (spec_.standardize) {
    register_module("norm", Norm(spec_.cam_dim, spec_.pts_dim));
  }
}

HeadsOutput AirAlignHeadsImpl::forward(const at::Tensor& f_cam_in, const at::Tensor& f_pts_in) const {
  if (f_cam_in.dim() != 2 || f_cam_in.size(1) != spec_.cam_dim || f_pts_in.dim() != 2 ||
      f_pts_in.size(1) != spec_.pts_dim || f_cam_in.size(0) != f_pts_in.size(0))
    fail("heads: features {} / {} do not match the model's widths [N, {}] / [N, {}]", c10::str(f_cam_in.sizes()),
         c10::str(f_pts_in.sizes()), spec_.cam_dim, spec_.pts_dim);
  at::Tensor f_cam = f_cam_in, f_pts = f_pts_in;
  if (spec_.standardize) {
    // Buffers are looked up by name: module.to(device) replaces the tensors the constructor kept.
    auto buffers = named_buffers(true);
    f_cam = (f_cam - *buffers.find("norm.cam_mean")) / *buffers.find("norm.cam_std");
    f_pts = (f_pts - *buffers.find("norm.pts_mean")) / *buffers.find("norm.pts_std");
  }
  auto cat = [&](const std::string& which) {
    if (which == "cam") return f_cam;
    if (which == "pts") return f_pts;
    return at::cat({f_cam, f_pts}, 1);
  };
  HeadsOutput o;
  o.heading_raw = heading_head->forward(cat(spec_.heading_input));
  o.heading_unit = unit_heading(o.heading_raw);
  o.trans_logit = translation_head->forward(cat(spec_.translation_input)).squeeze(1);
  o.trans_norm = at::sigmoid(o.trans_logit);
  return o;
}

void AirAlignHeadsImpl::reset_parameters(uint64_t seed) {
  at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  heading_head->reset(gen);
  translation_head->reset(gen);
}

void AirAlignHeadsImpl::set_standardization(const at::Tensor& cam_mean, const at::Tensor& cam_std,
                                            const at::Tensor& pts_mean, const at::Tensor& pts_std) {
  if (!spec_.standardize) fail("heads: standardisation is off for this model");
  at::NoGradGuard ng;
  auto buffers = named_buffers(true);
  buffers["norm.cam_mean"].copy_(cam_mean);
  buffers["norm.cam_std"].copy_(cam_std.clamp_min(1e-6));
  buffers["norm.pts_mean"].copy_(pts_mean);
  buffers["norm.pts_std"].copy_(pts_std.clamp_min(1e-6));
}

std::vector<std::pair<std::string, at::Tensor>> named_state(const AirAlignHeads& m) {
  std::vector<std::pair<std::string, at::Tensor>> out;
  for (const auto& p : m->named_parameters(true)) out.emplace_back(p.key(), p.value());
  for (const auto& b : m->named_buffers(true)) out.emplace_back(b.key(), b.value());
  return out;
}

void load_named_state(AirAlignHeads& m, const std::vector<std::pair<std::string, at::Tensor>>& tensors,
                      const std::string& what) {
  std::map<std::string, at::Tensor> given(tensors.begin(), tensors.end());
  at::NoGradGuard ng;
  auto mine = named_state(m);
  for (auto& [name, t] : mine) {
    auto it = given.find(name);
    if (it == given.end()) fail("{}: tensor \"{}\" is missing", what, name);
    if (it->second.sizes() != t.sizes())
      fail("{}: tensor \"{}\" has shape {}, the model expects {}", what, name, c10::str(it->second.sizes()),
           c10::str(t.sizes()));
    if (!at::isfinite(it->second).all().item<bool>())
      fail("{}: tensor \"{}\" holds NaN or infinite values", what, name);
    t.copy_(it->second);
    given.erase(it);
  }
  if (!given.empty()) fail("{}: unexpected tensor \"{}\" (not part of this model)", what, given.begin()->first);
}

}  // namespace airalign::align
