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

double HeadsSpec::parameter_count() const {
  const auto mlp = [&](double in, double out) {
    const double h = static_cast<double>(hidden);
    return in * h + h + h * h + h + h * out + out;  // three Dense layers, weights and biases
  };
  double n = mlp(static_cast<double>(heading_in()), 2) + mlp(static_cast<double>(translation_in()), 1);
  if (standardize) n += 2.0 * static_cast<double>(cam_dim) + 2.0 * static_cast<double>(pts_dim);  // means, stds
  return n;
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

MlpImpl::MlpImpl(int64_t in, int64_t hidden, int64_t out) {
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

void MlpImpl::reset(at::Generator& gen) {
  l0->reset(gen);
  l2->reset(gen);
  l4->reset(gen);
}

at::Tensor unit_heading(const at::Tensor& raw) {
  return raw / raw.norm(2, /*dim=*/{-1}, /*keepdim=*/true).clamp_min(1e-12);
}

at::Tensor heading_degrees(const at::Tensor& unit) {
  return at::atan2(unit.select(-1, 1), unit.select(-1, 0)) * (180.0 / M_PI);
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
  heading_head = register_module("heading_head", Mlp(spec_.heading_in(), spec_.hidden, 2));
  translation_head = register_module("translation_head", Mlp(spec_.translation_in(), spec_.hidden, 1));
  if (spec_.standardize) {
    register_module("norm", Norm(spec_.cam_dim, spec_.pts_dim));
  }
}

HeadsTensors HeadsTensors::from_state(const HeadsSpec& spec, const std::vector<at::Tensor>& state) {
  const size_t want = 12 + (spec.standardize ? 4 : 0);
  if (state.size() != want) fail("heads: {} state tensors given, the model has {}", state.size(), want);
  HeadsTensors t;
  for (int h = 0; h < 2; ++h)
    for (int l = 0; l < 3; ++l) {
      t.weight[h][l] = state[static_cast<size_t>(6 * h + 2 * l)];
      t.bias[h][l] = state[static_cast<size_t>(6 * h + 2 * l + 1)];
    }
  if (spec.standardize) {  // registered in this order by NormImpl
    t.cam_mean = state[12];
    t.cam_std = state[13];
    t.pts_mean = state[14];
    t.pts_std = state[15];
  }
  return t;
}

namespace {
// x W^T + b for one model (x [N, in], W [out, in]) or for K stacked ones (x [K, N, in], W [K, out, in]).
at::Tensor dense(const at::Tensor& x, const at::Tensor& w, const at::Tensor& b) {
  if (w.dim() == 2) return at::linear(x, w, b);
  return at::baddbmm(b.unsqueeze(1), x, w.transpose(1, 2));
}
// (x − mean) / std, the buffers broadcast over the rows (of every fold when stacked).
at::Tensor standardized(const at::Tensor& x, const at::Tensor& mean, const at::Tensor& std) {
  if (x.dim() == 3) return (x - mean.unsqueeze(1)) / std.unsqueeze(1);
  return (x - mean) / std;
}
}  // namespace

HeadsOutput heads_forward(const HeadsSpec& spec, const HeadsTensors& t, const at::Tensor& f_cam_in,
                          const at::Tensor& f_pts_in) {
  const int64_t d = f_cam_in.dim();
  if ((d != 2 && d != 3) || f_pts_in.dim() != d || f_cam_in.size(-1) != spec.cam_dim ||
      f_pts_in.size(-1) != spec.pts_dim || f_cam_in.sizes().slice(0, d - 1) != f_pts_in.sizes().slice(0, d - 1) ||
      t.weight[0][0].dim() != d)
    fail("heads: features {} / {} do not match the model's widths [N, {}] / [N, {}]", c10::str(f_cam_in.sizes()),
         c10::str(f_pts_in.sizes()), spec.cam_dim, spec.pts_dim);
  at::Tensor f_cam = f_cam_in, f_pts = f_pts_in;
  if (spec.standardize) {
    f_cam = standardized(f_cam, t.cam_mean, t.cam_std);
    f_pts = standardized(f_pts, t.pts_mean, t.pts_std);
  }
  auto cat = [&](const std::string& which) {
    if (which == "cam") return f_cam;
    if (which == "pts") return f_pts;
    return at::cat({f_cam, f_pts}, -1);
  };
  auto mlp = [&](int h, at::Tensor x) {
    x = activate(dense(x, t.weight[h][0], t.bias[h][0]), spec.activation);
    x = activate(dense(x, t.weight[h][1], t.bias[h][1]), spec.activation);
    return dense(x, t.weight[h][2], t.bias[h][2]);
  };
  HeadsOutput o;
  o.heading_raw = mlp(0, cat(spec.heading_input));
  o.heading_unit = unit_heading(o.heading_raw);
  o.trans_logit = mlp(1, cat(spec.translation_input)).squeeze(-1);
  o.trans_norm = at::sigmoid(o.trans_logit);
  return o;
}

HeadsOutput AirAlignHeadsImpl::forward(const at::Tensor& f_cam, const at::Tensor& f_pts) const {
  if (f_cam.dim() != 2 || f_pts.dim() != 2)
    fail("heads: features {} / {} do not match the model's widths [N, {}] / [N, {}]", c10::str(f_cam.sizes()),
         c10::str(f_pts.sizes()), spec_.cam_dim, spec_.pts_dim);
  // Buffers are looked up by name (in named_state): module.to(device) replaces the tensors the constructor kept.
  std::vector<at::Tensor> state;
  for (const auto& p : named_parameters(true)) state.push_back(p.value());
  for (const auto& b : named_buffers(true)) state.push_back(b.value());
  return heads_forward(spec_, HeadsTensors::from_state(spec_, state), f_cam, f_pts);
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
