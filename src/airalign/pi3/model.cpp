#include "airalign/pi3/model.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <chrono>
#include <set>

#include "airalign/common/error.h"
#include "airalign/common/runtime.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/config_resolve.h"

namespace airalign::pi3 {

namespace {
void tap(Taps* taps, const std::string& name, const at::Tensor& t) {
  if (taps) (*taps)[name] = t.detach().contiguous();
}
bool is_reduced(c10::ScalarType t) {
  return t == c10::kBFloat16 || t == c10::kHalf;
}
}  // namespace

Precision Precision::make(c10::ScalarType dtype, c10::Device device) {
  Precision p;
  p.compute = dtype;
  p.act = is_reduced(dtype) ? c10::kFloat : dtype;
  p.head = p.act;
  p.device = device;
  return p;
}

// ---- encoder ----------------------------------------------------------------------------------------------------

ConvProjImpl::ConvProjImpl(int64_t patch, int64_t dim) {
  weight = register_parameter("weight", torch::empty({dim, 3, patch, patch}), false);
  bias = register_parameter("bias", torch::empty({dim}), false);
}

PatchEmbedImpl::PatchEmbedImpl(int64_t p, int64_t dim) : patch(p) {
  proj = register_module("proj", ConvProj(p, dim));
}

at::Tensor PatchEmbedImpl::forward(const at::Tensor& x) const {
  const auto& w = proj->weight;
  auto y = at::conv2d(x.to(w.scalar_type()), w, proj->bias, {patch, patch});  // [V, dim, ph, pw]
  return y.flatten(2).transpose(1, 2);                                        // token t = y*pw + x
}

EncoderImpl::EncoderImpl(const Pi3Config& c) : cfg(c.encoder), patch_size(c.patch_size) {
  const auto& e = c.encoder;
  const int64_t G = e.pos_embed_grid;
  cls_token = register_parameter("cls_token", torch::empty({1, 1, e.embed_dim}), false);
  pos_embed = register_parameter("pos_embed", torch::empty({1, 1 + G * G, e.embed_dim}), false);
  if (e.num_register_tokens > 0)
    register_tokens =
        register_parameter("register_tokens", torch::empty({1, e.num_register_tokens, e.embed_dim}), false);
  patch_embed = register_module("patch_embed", PatchEmbed(c.patch_size, e.embed_dim));
  blocks = register_module("blocks", torch::nn::ModuleList());
  BlockOptions o{e.embed_dim, e.num_heads,  e.mlp_ratio, e.qkv_bias, e.proj_bias,
                 e.ffn_bias,  e.layerscale, false,       1e-5,       e.ln_eps};
  for (int64_t i = 0; i < e.depth; ++i) blocks->push_back(Block(o));
  norm = register_module("norm", LayerNorm(e.embed_dim, e.ln_eps));
}

at::Tensor EncoderImpl::pos_embed_for(int64_t ph, int64_t pw, c10::ScalarType dtype) const {
  // The resized table depends only on the grid size: compute it once per (grid, dtype, device).
  auto key = std::make_tuple(ph, pw, static_cast<int>(dtype), pos_embed.device().str());
  std::lock_guard<std::mutex> lock(cache_mu_);
  auto it = pos_cache_.find(key);
  if (it != pos_cache_.end() && it->second.device() == pos_embed.device()) return it->second;
  auto t = interpolate_pos_embed(pos_embed, ph, pw, cfg.interpolate_antialias, cfg.interpolate_offset,
                                 cfg.interpolate_mode, dtype);
  pos_cache_[key] = t;
  return t;
}

void EncoderImpl::set_pos_embed_for(int64_t ph, int64_t pw, const at::Tensor& table) const {
  const int64_t D = pos_embed.size(2);
  if (table.dim() != 3 || table.size(0) != 1 || table.size(1) != 1 + ph * pw || table.size(2) != D)
    fail("pos-embed table for a {}x{} grid must be [1, {}, {}], got {}", ph, pw, 1 + ph * pw, D,
         c10::str(table.sizes()));
  const auto act = cls_token.scalar_type();
  std::lock_guard<std::mutex> lock(cache_mu_);
  pos_cache_[std::make_tuple(ph, pw, static_cast<int>(act), pos_embed.device().str())] =
      table.to(pos_embed.device(), act);
}

at::Tensor EncoderImpl::forward(const at::Tensor& x, Taps* taps) const {
  const int64_t V = x.size(0), ph = x.size(2) / patch_size, pw = x.size(3) / patch_size, hw = ph * pw;
  const auto act = cls_token.scalar_type();
  const int64_t C = cls_token.size(2), R = cfg.num_register_tokens;
  auto t = patch_embed->forward(x).to(act);
  tap(taps, "enc_patch_embed", t);
  t = torch::cat({cls_token.expand({V, 1, C}), t}, 1);
  auto pe = pos_embed_for(ph, pw, act);
  tap(taps, "enc_pos_embed_interp", pe);
  t = t + pe;
  if (R > 0) t = torch::cat({t.narrow(1, 0, 1), register_tokens.expand({V, R, C}), t.narrow(1, 1, hw)}, 1);
  tap(taps, "enc_tokens_in", t);
  for (size_t i = 0; i < blocks->size(); ++i) {
    t = blocks->at<BlockImpl>(i).forward(t, nullptr);
    if (taps) tap(taps, "enc_block_" + std::to_string(i), t);
  }
  t = norm->forward(t);
  tap(taps, "enc_cls_token", t.select(1, 0));
  if (R > 0) tap(taps, "enc_reg_tokens", t.narrow(1, 1, R));
  auto patches = t.narrow(1, 1 + R, hw).contiguous();
  tap(taps, "enc_patch_tokens", patches);
  return patches;
}

// ---- transformer decoders and heads ------------------------------------------------------------------------------

TransformerDecoderImpl::TransformerDecoderImpl(const TransformerDecoderConfig& c) : cfg(c) {
  projects = register_module("projects", Linear(c.in_dim, c.embed_dim, true));
  blocks = register_module("blocks", torch::nn::ModuleList());
  BlockOptions o{c.embed_dim, c.num_heads,  c.mlp_ratio, true,          true,
                 true,        c.layerscale, c.qk_norm,   c.qk_norm_eps, c.ln_eps};
  for (int64_t i = 0; i < c.depth; ++i) blocks->push_back(Block(o));
  linear_out = register_module("linear_out", Linear(c.embed_dim, c.out_dim, true));
}

at::Tensor TransformerDecoderImpl::forward(const at::Tensor& hidden, const RopeTables& rope) const {
  const auto act = blocks->at<BlockImpl>(0).norm1->weight.scalar_type();
  auto x = projects->forward(hidden).to(act);
  for (size_t i = 0; i < blocks->size(); ++i) x = blocks->at<BlockImpl>(i).forward(x, &rope);
  return linear_out->forward(x).to(act);
}

LinearPts3dImpl::LinearPts3dImpl(const PointHeadConfig& c) : patch(c.patch_size), k(c.output_dim) {
  proj = register_module("proj", Linear(c.in_dim, c.output_dim * c.patch_size * c.patch_size, true));
}

at::Tensor LinearPts3dImpl::forward(const at::Tensor& tokens, int64_t ph, int64_t pw) const {
  const int64_t V = tokens.size(0);
  auto f = proj->forward(tokens).transpose(1, 2).reshape({V, k * patch * patch, ph, pw});
  // feature c·p² + i·p + j of cell (py, px) -> channel c, pixel (p·py + i, p·px + j)
  return at::pixel_shuffle(f, patch).permute({0, 2, 3, 1});  // [V, H, W, k]
}

ResConvBlockImpl::ResConvBlockImpl(int64_t dim) {
  res_conv1 = register_module("res_conv1", Linear(dim, dim, true));
  res_conv2 = register_module("res_conv2", Linear(dim, dim, true));
  res_conv3 = register_module("res_conv3", Linear(dim, dim, true));
}

at::Tensor ResConvBlockImpl::forward(const at::Tensor& x) const {
  auto r = at::relu(res_conv1->forward(x));
  r = at::relu(res_conv2->forward(r));
  r = at::relu(res_conv3->forward(r));
  return x + r;  // identity skip (in = out)
}

CameraHeadImpl::CameraHeadImpl(const CameraHeadConfig& c) {
  res_conv = register_module("res_conv", torch::nn::ModuleList());
  for (int64_t i = 0; i < c.num_res_blocks; ++i) res_conv->push_back(ResConvBlock(c.dim));
  more_mlps = register_module("more_mlps", torch::nn::ModuleList());
  more_mlps->push_back(Linear(c.dim, c.dim, true));  // more_mlps.0
  more_mlps->push_back(torch::nn::ReLU());           // more_mlps.1
  more_mlps->push_back(Linear(c.dim, c.dim, true));  // more_mlps.2
  more_mlps->push_back(torch::nn::ReLU());           // more_mlps.3
  fc_t = register_module("fc_t", Linear(c.dim, 3, true));
  fc_rot = register_module("fc_rot", Linear(c.dim, 9, true));
}

CameraHeadOutput CameraHeadImpl::forward(const at::Tensor& tokens, bool with_pose) const {
  CameraHeadOutput o;
  auto x = tokens;
  for (size_t i = 0; i < res_conv->size(); ++i) x = res_conv->at<ResConvBlockImpl>(i).forward(x);
  o.resconv = x;
  o.avgpool = x.mean(1);  // adaptive average pool of the patch grid to 1x1
  auto m = at::relu(more_mlps->at<LinearImpl>(0).forward(o.avgpool));
  o.more_mlps = at::relu(more_mlps->at<LinearImpl>(2).forward(m));
  if (with_pose) {
    o.fc_t = fc_t->forward(o.more_mlps);
    o.fc_rot = fc_rot->forward(o.more_mlps);
    // libtorch's SVD of a NaN matrix fails with "failed to converge", naming neither the cause nor the model.
    if (!at::isfinite(o.fc_rot).all().item<bool>())
      fail(
          "pi3 camera head: the rotation it predicts is NaN or infinite (damaged or NaN weights, or a dtype the model "
          "overflows in): no pose can be made");
    auto R = svd_orthogonalize(o.fc_rot);
    const int64_t V = tokens.size(0);
    o.poses = torch::zeros({V, 4, 4}, o.fc_t.options());
    o.poses.narrow(1, 0, 3).narrow(2, 0, 3).copy_(R);
    o.poses.narrow(1, 0, 3).select(2, 3).copy_(o.fc_t);
    o.poses.select(1, 3).select(1, 3).fill_(1.0);
  }
  return o;
}

at::Tensor svd_orthogonalize(const at::Tensor& r9) {
  auto M = r9.reshape({-1, 3, 3});
  M = M / M.norm(2, {-1}, /*keepdim=*/true).clamp_min(1e-12);  // unit rows
  auto [U, S, Vh] = at::linalg_svd(M, /*full_matrices=*/false);
  auto d = at::linalg_det(at::matmul(U, Vh));  // ±1: fix the sign of the smallest singular direction
  auto ones = torch::ones_like(d);
  auto scale = torch::stack({ones, ones, d}, -1).unsqueeze(-2);  // scales U's columns
  return at::matmul(U * scale, Vh);
}

// ---- π³ ---------------------------------------------------------------------------------------------------------

Pi3Impl::Pi3Impl(const Pi3Config& c) : cfg_(c) {
  c.validate("pi3 config");
  const int64_t R = c.decoder.num_register_tokens, C = c.decoder.dim;
  register_token = register_parameter("register_token", torch::empty({1, 1, R, C}), false);
  image_mean = register_buffer(
      "image_mean", torch::tensor(std::vector<double>(c.image_mean.begin(), c.image_mean.end()), torch::kFloat)
                        .reshape({1, 3, 1, 1}));
  image_std = register_buffer(
      "image_std",
      torch::tensor(std::vector<double>(c.image_std.begin(), c.image_std.end()), torch::kFloat).reshape({1, 3, 1, 1}));
  encoder = register_module("encoder", Encoder(c));
  decoder = register_module("decoder", torch::nn::ModuleList());
  BlockOptions o{C,
                 c.decoder.num_heads,
                 c.decoder.mlp_ratio,
                 true,
                 true,
                 true,
                 c.decoder.layerscale,
                 c.decoder.qk_norm,
                 c.decoder.qk_norm_eps,
                 c.decoder.ln_eps};
  for (int64_t i = 0; i < c.decoder.depth; ++i) decoder->push_back(Block(o));
  point_decoder = register_module("point_decoder", TransformerDecoder(c.point_decoder));
  point_head = register_module("point_head", LinearPts3d(c.point_head));
  conf_decoder = register_module("conf_decoder", TransformerDecoder(c.conf_decoder));
  conf_head = register_module("conf_head", LinearPts3d(c.conf_head));
  camera_decoder = register_module("camera_decoder", TransformerDecoder(c.camera_decoder));
  camera_head = register_module("camera_head", CameraHead(c.camera_head));
}

bool Pi3Impl::is_global_block(int64_t i) const {
  return (i % 2 == 0 ? cfg_.decoder.even_blocks : cfg_.decoder.odd_blocks) == "global";
}

at::Tensor Pi3Impl::positions(int64_t V, int64_t ph, int64_t pw) const {
  // (y, x) per token: registers at special_token_pos, patch (row, col) shifted by pos_shift.
  auto opts = torch::TensorOptions().dtype(torch::kLong).device(prec_.device);
  auto ys = torch::arange(ph, opts).view({ph, 1}).expand({ph, pw});
  auto xs = torch::arange(pw, opts).view({1, pw}).expand({ph, pw});
  auto grid = torch::stack({ys, xs}, -1).reshape({ph * pw, 2}) + cfg_.rope.pos_shift;
  const int64_t R = cfg_.decoder.num_register_tokens;
  auto special = torch::full({R, 2}, cfg_.rope.special_token_pos, opts);
  return torch::cat({special, grid}, 0).unsqueeze(0).expand({V, R + ph * pw, 2}).contiguous();
}

int64_t Pi3Impl::position_bound(int64_t ph, int64_t pw) const {
  int64_t b = std::max(ph, pw) - 1 + cfg_.rope.pos_shift;
  if (cfg_.decoder.num_register_tokens > 0) b = std::max(b, cfg_.rope.special_token_pos);
  return std::max<int64_t>(b, 0) + 1;
}

at::Tensor Pi3Impl::patch_mean(const at::Tensor& x) const {
  const int64_t R = cfg_.decoder.num_register_tokens;
  return x.narrow(1, R, x.size(1) - R).mean(1);
}

at::Tensor Pi3Impl::encode(const at::Tensor& images, Taps* taps) const {
  if (images.dim() != 4 || images.size(1) != 3)
    fail("pi3: encoder input must be [views, 3, H, W], got {}", c10::str(images.sizes()));
  const int64_t p = cfg_.patch_size;
  if (images.size(2) % p != 0 || images.size(3) % p != 0 || images.size(2) == 0 || images.size(3) == 0)
    fail("pi3: image size {}x{} is not a positive multiple of the patch size {}", images.size(2), images.size(3), p);
  auto x = images.to(prec_.device, prec_.act);
  x = (x - image_mean) / image_std;
  tap(taps, "enc_input", x);
  return encoder->forward(x, taps);
}

DecoderOutput Pi3Impl::decode(const at::Tensor& tokens, int64_t B, int64_t N, int64_t ph, int64_t pw,
                              Taps* taps) const {
  const int64_t BN = B * N, R = cfg_.decoder.num_register_tokens, C = cfg_.decoder.dim, L = R + ph * pw;
  if (tokens.dim() != 3 || tokens.size(0) != BN || tokens.size(1) != ph * pw || tokens.size(2) != C)
    fail("pi3: decoder input must be [{}, {}, {}], got {}", BN, ph * pw, C, c10::str(tokens.sizes()));
  auto reg = register_token.reshape({1, R, C}).expand({BN, R, C});
  auto hidden = torch::cat({reg, tokens.to(prec_.act)}, 1);
  auto pos = positions(BN, ph, pw);
  tap(taps, "dec_pos", pos);
  const int64_t hd = C / cfg_.decoder.num_heads;
  RopeTables frame = make_rope_tables(pos, hd, cfg_.rope.freq, prec_.compute, position_bound(ph, pw));
  RopeTables global = frame.reshaped(B, N * L);
  const int64_t depth = static_cast<int64_t>(decoder->size()), keep = cfg_.decoder.concat_last_n;
  std::vector<at::Tensor> outs;
  for (int64_t i = 0; i < depth; ++i) {
    const bool g = is_global_block(i);
    hidden = decoder->at<BlockImpl>(i).forward(
        hidden.reshape(g ? std::vector<int64_t>{B, N * L, C} : std::vector<int64_t>{BN, L, C}), g ? &global : &frame);
    auto per_view = hidden.reshape({BN, L, C});
    if (taps) tap(taps, "dec_block_" + std::to_string(i), per_view);
    if (i >= depth - keep) outs.push_back(per_view);
  }
  DecoderOutput o{torch::cat(outs, -1), pos};
  tap(taps, "dec_out", o.hidden);
  return o;
}

namespace {
RopeTables td_tables(const TransformerDecoderImpl& td, const at::Tensor& pos, double base, c10::ScalarType dt,
                     int64_t bound) {
  return make_rope_tables(pos, td.cfg.embed_dim / td.cfg.num_heads, base, dt, bound);
}
}  // namespace

ViewFeatures Pi3Impl::features(const at::Tensor& tokens, int64_t B, int64_t N, int64_t ph, int64_t pw) const {
  auto dec = decode(tokens, B, N, ph, pw);
  const int64_t R = cfg_.decoder.num_register_tokens, hw = ph * pw, bound = position_bound(ph, pw);
  const double base = cfg_.rope.freq;
  auto cam_hidden =
      camera_decoder->forward(dec.hidden, td_tables(*camera_decoder, dec.pos, base, prec_.compute, bound));
  auto cam = camera_head->forward(cam_hidden.narrow(1, R, hw).to(prec_.head), false);
  auto pts_hidden = point_decoder->forward(dec.hidden, td_tables(*point_decoder, dec.pos, base, prec_.compute, bound));
  return {cam.more_mlps, patch_mean(pts_hidden)};
}

bool on_feature_path(const std::string& key) {
  for (const char* prefix : {"conf_decoder.", "conf_head.", "point_head.", "camera_head.fc_t.", "camera_head.fc_rot."})
    if (key.rfind(prefix, 0) == 0) return false;
  return true;
}

Pi3Output Pi3Impl::forward(const at::Tensor& images, Taps* taps) const {
  if (parts_ == Parts::Features)
    fail(
        "pi3: this model was loaded for features only (no confidence decoder, point head or camera pose); load it "
        "whole for the full forward pass");
  if (images.dim() != 5 || images.size(2) != 3)
    fail("pi3: input images must be [B, N, 3, H, W], got {}", c10::str(images.sizes()));
  const int64_t B = images.size(0), N = images.size(1), H = images.size(3), W = images.size(4);
  const int64_t p = cfg_.patch_size, ph = H / p, pw = W / p, hw = ph * pw, R = cfg_.decoder.num_register_tokens;
  tap(taps, "images", images);
  auto tokens = encode(images.reshape({B * N, 3, H, W}), taps);
  auto dec = decode(tokens, B, N, ph, pw, taps);
  const double base = cfg_.rope.freq;
  const int64_t bound = position_bound(ph, pw);
  auto point_hidden =
      point_decoder->forward(dec.hidden, td_tables(*point_decoder, dec.pos, base, prec_.compute, bound));
  tap(taps, "point_dec_out", point_hidden);
  tap(taps, "point_dec_patch_mean", patch_mean(point_hidden));
  auto conf_hidden = conf_decoder->forward(dec.hidden, td_tables(*conf_decoder, dec.pos, base, prec_.compute, bound));
  tap(taps, "conf_dec_out", conf_hidden);
  auto cam_hidden =
      camera_decoder->forward(dec.hidden, td_tables(*camera_decoder, dec.pos, base, prec_.compute, bound));
  tap(taps, "camera_dec_out", cam_hidden);

  Pi3Output out;
  auto raw = point_head->forward(point_hidden.narrow(1, R, hw).to(prec_.head), ph, pw);  // [BN, H, W, 3]
  tap(taps, "point_head_raw", raw);
  auto z = torch::exp(raw.narrow(-1, 2, 1));
  out.local_points = torch::cat({raw.narrow(-1, 0, 2) * z, z}, -1).reshape({B, N, H, W, 3});
  out.conf = conf_head->forward(conf_hidden.narrow(1, R, hw).to(prec_.head), ph, pw).reshape({B, N, H, W, 1});
  auto cam = camera_head->forward(cam_hidden.narrow(1, R, hw).to(prec_.head), true);
  tap(taps, "cam_resconv_out", cam.resconv);
  tap(taps, "cam_avgpool", cam.avgpool);
  tap(taps, "cam_more_mlps", cam.more_mlps);
  tap(taps, "cam_fc_t", cam.fc_t);
  tap(taps, "cam_fc_rot", cam.fc_rot);
  out.camera_poses = cam.poses.reshape({B, N, 4, 4});
  // camera-to-world: R·p + t per pixel
  auto Rm = cam.poses.narrow(1, 0, 3).narrow(2, 0, 3);  // [BN, 3, 3]
  auto t = cam.poses.narrow(1, 0, 3).select(2, 3);      // [BN, 3]
  auto lp = out.local_points.reshape({B * N, H * W, 3});
  out.points = (at::matmul(lp, Rm.transpose(1, 2)) + t.unsqueeze(1)).reshape({B, N, H, W, 3});
  tap(taps, "camera_poses", out.camera_poses);
  tap(taps, "local_points", out.local_points);
  tap(taps, "conf", out.conf);
  tap(taps, "points", out.points);
  return out;
}

std::map<std::string, c10::ScalarType> Pi3Impl::target_dtypes(const Precision& p) const {
  std::map<std::string, c10::ScalarType> out;
  for (const auto& kv : named_parameters(true)) out[kv.key()] = p.act;
  for (const auto& kv : named_buffers(true)) out[kv.key()] = p.act;
  for (const auto& m : named_modules("", /*include_self=*/false)) {
    const std::string& name = m.key();
    const bool in_head =
        name.rfind("point_head", 0) == 0 || name.rfind("conf_head", 0) == 0 || name.rfind("camera_head", 0) == 0;
    const bool matmul = dynamic_cast<const LinearImpl*>(m.value().get()) != nullptr ||
                        dynamic_cast<const ConvProjImpl*>(m.value().get()) != nullptr;
    for (const auto& kv : m.value()->named_parameters(/*recurse=*/false)) {
      auto full = name + "." + kv.key();
      if (in_head)
        out[full] = p.head;
      else if (matmul)
        out[full] = p.compute;
    }
  }
  return out;
}

void Pi3Impl::set_precision(const Precision& p) {
  auto targets = target_dtypes(p);
  torch::NoGradGuard ng;
  for (auto& kv : named_parameters(true)) {
    auto& t = kv.value();
    auto dt = targets.at(kv.key());
    if (t.scalar_type() != dt || t.device() != p.device) t.set_data(t.to(p.device, dt));
  }
  for (auto& kv : named_buffers(true)) {
    auto& t = kv.value();
    auto dt = targets.at(kv.key());
    if (t.scalar_type() != dt || t.device() != p.device) t.set_data(t.to(p.device, dt));
  }
  prec_ = p;
  encoder->clear_cache();
}

std::vector<std::pair<std::string, std::vector<int64_t>>> state_layout(const Pi3Impl& m) {
  std::vector<std::pair<std::string, std::vector<int64_t>>> out;
  for (const auto& kv : m.named_parameters(true)) out.emplace_back(kv.key(), kv.value().sizes().vec());
  for (const auto& kv : m.named_buffers(true)) out.emplace_back(kv.key(), kv.value().sizes().vec());
  return out;
}

int64_t count_parameters(const Pi3Impl& m) {
  int64_t n = 0;
  for (const auto& kv : m.named_parameters(true)) n += kv.value().numel();
  return n;
}

LoadStats load_weights(Pi3Impl& model, std::shared_ptr<const io::SafetensorsFile> file, const Precision& p,
                       Parts parts) {
  auto t0 = std::chrono::steady_clock::now();
  std::map<std::string, at::Tensor> slots;
  std::set<std::string> parameter_names;
  for (auto& kv : model.named_parameters(true)) {
    slots.emplace(kv.key(), kv.value());
    parameter_names.insert(kv.key());
  }
  for (auto& kv : model.named_buffers(true)) slots.emplace(kv.key(), kv.value());

  std::vector<std::string> missing, unexpected, mismatched;
  for (const auto& [name, t] : slots) {
    const auto* e = file->find(name);
    if (!e) {
      missing.push_back(name);
    } else if (e->shape != t.sizes().vec()) {
      mismatched.push_back(
          fmt::format("{} (file {}, model {})", name, c10::str(c10::IntArrayRef(e->shape)), c10::str(t.sizes())));
    } else if (e->dtype != "F32" && e->dtype != "F16" && e->dtype != "BF16" && e->dtype != "F64") {
      mismatched.push_back(fmt::format("{} (dtype {}, expected a floating-point dtype)", name, e->dtype));
    }
  }
  for (const auto& e : file->tensors())
    if (!slots.count(e.name)) unexpected.push_back(e.name);
  if (!missing.empty() || !unexpected.empty() || !mismatched.empty()) {
    auto list = [](const std::vector<std::string>& v) {
      std::string s;
      for (size_t i = 0; i < v.size() && i < 20; ++i) s += "\n    " + v[i];
      if (v.size() > 20) s += fmt::format("\n    ... and {} more", v.size() - 20);
      return s;
    };
    std::string msg = fmt::format("{}: the checkpoint does not fit the pi3 model ({} model tensors, {} in the file)",
                                  file->path(), slots.size(), file->tensors().size());
    if (!missing.empty()) msg += fmt::format("\n  missing keys ({}):{}", missing.size(), list(missing));
    if (!unexpected.empty()) msg += fmt::format("\n  unexpected keys ({}):{}", unexpected.size(), list(unexpected));
    if (!mismatched.empty()) msg += fmt::format("\n  mismatched keys ({}):{}", mismatched.size(), list(mismatched));
    msg += "\n  (is the pi3 config right for this checkpoint? see docs/pi3.md §9)";
    throw Error(msg);
  }

  LoadStats st;
  auto targets = model.target_dtypes(p);
  torch::NoGradGuard ng;
  std::vector<std::pair<uint64_t, uint64_t>> paged;  // data-section ranges of zero-copy tensors
  for (auto& [name, slot] : slots) {
    if (parts == Parts::Features && !on_feature_path(name)) {
      // Checked above like every key; left empty (frees the construction's storage), never read.
      slot.set_data(torch::empty({0}, torch::TensorOptions().dtype(targets.at(name)).device(p.device)));
      ++st.skipped;
      if (parameter_names.count(name)) st.skipped_parameters += static_cast<int64_t>(file->find(name)->numel);
      continue;
    }
    auto src = io::tensor(*file, name);  // CPU, aliasing the mapping when aligned
    auto dst = src.scalar_type() == targets.at(name) && p.device.is_cpu() ? src : src.to(p.device, targets.at(name));
    const auto* e = file->find(name);
    if (src.numel() > 0 && file->aliases_mapping(dst.data_ptr())) {
      ++st.zero_copy;
      paged.emplace_back(e->begin, e->end);
    } else {
      ++st.converted;
      // The converted copy is all the model keeps: the file pages read to make it need not stay resident.
      if (src.numel() > 0 && file->aliases_mapping(src.data_ptr()))
        st.bytes_released += file->release(e->begin, e->end);
    }
    slot.set_data(dst);
    ++st.tensors;
  }
  model.set_precision(p);  // no-op for tensors already in place; records the precision
  model.set_parts(parts);
  if (st.zero_copy > 0) {
    // The whole data section when every tensor aliases it (one call), else only the ranges in use.
    if (parts == Parts::All && st.converted == 0) {
      st.prefault_seconds = file->prefault();
      st.bytes_paged = file->header().data_size;
    } else {
      st.prefault_seconds = file->prefault(paged);
      for (const auto& [b, e] : paged) st.bytes_paged += e - b;
    }
  }
  model.weights_file = std::move(file);
  st.parameters = count_parameters(model);
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return st;
}

LoadedPi3 load_pi3(const std::string& weights_path, const std::string& config_path, const Precision& p, Parts parts) {
  auto file = io::SafetensorsFile::open(weights_path);
  LoadedPi3 out;
  out.config = resolve_config(config_path, *file);
  out.model = Pi3(out.config.config);
  out.stats = load_weights(*out.model, file, p, parts);
  return out;
}

void init_random_weights(Pi3Impl& model, uint64_t seed) {
  torch::NoGradGuard ng;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  model.set_precision(Precision::make(torch::kFloat, torch::kCPU));
  for (const auto& m : model.named_modules("", false)) {
    auto* mod = m.value().get();
    if (auto* lin = dynamic_cast<LinearImpl*>(mod)) {
      double std = 1.0 / std::sqrt(static_cast<double>(lin->weight.size(1)));
      if (m.key() == "point_head.proj") std *= 0.35;  // keeps e^s (depth) moderate
      lin->weight.normal_(0.0, std, gen);
      if (lin->bias.defined()) lin->bias.normal_(0.0, 0.02, gen);
    } else if (auto* conv = dynamic_cast<ConvProjImpl*>(mod)) {
      conv->weight.normal_(0.0, 1.0 / std::sqrt(static_cast<double>(conv->weight[0].numel())), gen);
      conv->bias.normal_(0.0, 0.02, gen);
    } else if (auto* ln = dynamic_cast<LayerNormImpl*>(mod)) {
      ln->weight.normal_(1.0, 0.1, gen);
      ln->bias.normal_(0.0, 0.02, gen);
    } else if (auto* ls = dynamic_cast<LayerScaleImpl*>(mod)) {
      ls->gamma.uniform_(0.1, 0.5, gen);
    }
  }
  auto& enc = *model.encoder;
  enc.cls_token.normal_(0.0, 0.5, gen);
  enc.pos_embed.normal_(0.0, 0.5, gen);
  if (enc.register_tokens.defined()) enc.register_tokens.normal_(0.0, 0.5, gen);
  model.register_token.normal_(0.0, 0.5, gen);
  const auto& c = model.config();
  for (int i = 0; i < 3; ++i) {
    model.image_mean.view({3})[i] = c.image_mean[i];
    model.image_std.view({3})[i] = c.image_std[i];
  }
  enc.clear_cache();
}

}  // namespace airalign::pi3
