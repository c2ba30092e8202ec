#include "airalign/features/extract.h"

#include <ATen/ATen.h>
#include <spdlog/spdlog.h>
#include <torch/cuda.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "airalign/common/device_info.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/io/json.h"

namespace airalign::features {

nlohmann::json feature_recipe_detail() {
  return {{"f_cam",
           "[c_s; c_t]; c_v = pi3 camera head after its residual blocks, the mean over the patch grid and "
           "more_mlps (the input of fc_t / fc_rot)"},
          {"f_pts", "[p_s; p_t]; p_v = mean over patch tokens (registers excluded) of the point decoder output"},
          {"views", "pi3 run on (source, target) as N = 2 views; (b, a) taken from the run of (a, b) by equivariance"}};
}

namespace fs = std::filesystem;
using io::json;

FeatureExtractor::FeatureExtractor(pi3::Pi3 model, io::ImageSize size, io::ResizeMethod resize)
    : model_(std::move(model)), size_(size), resize_(resize) {
  const int64_t p = model_->config().patch_size;
  if (size_.height <= 0 || size_.width <= 0 || size_.height % p != 0 || size_.width % p != 0)
    usage_fail("image size {}x{} must be a positive multiple of the patch size {}", size_.height, size_.width, p);
}

int64_t FeatureExtractor::cam_dim() const {
  return model_->config().camera_feature_dim();
}
int64_t FeatureExtractor::pts_dim() const {
  return model_->config().point_feature_dim();
}

at::Tensor FeatureExtractor::load(const std::string& path) const {
  return io::load_image(path, size_, resize_);
}

at::Tensor FeatureExtractor::encode(const at::Tensor& images, int64_t batch) const {
  at::NoGradGuard ng;
  const auto dev = model_->precision().device;
  if (dev.is_cpu()) adapt_threads();  // once per scene: fit the threads to the cores other processes leave free
  std::vector<at::Tensor> out;
  for (int64_t i = 0; i < images.size(0); i += batch) {
    auto chunk = images.narrow(0, i, std::min(batch, images.size(0) - i));
    // To a GPU from page-locked memory, asynchronously: the copy overlaps the kernels queued before it.
    if (dev.is_cuda() && chunk.device().is_cpu()) chunk = chunk.contiguous().pin_memory().to(dev, true);
    out.push_back(model_->encode(chunk));
  }
  return at::cat(out, 0);
}

PairViewFeatures FeatureExtractor::decode_batch(const at::Tensor& tokens,
                                                const std::vector<std::pair<int64_t, int64_t>>& pairs) const {
  at::NoGradGuard ng;
  const int64_t p = model_->config().patch_size, ph = size_.height / p, pw = size_.width / p;
  const auto n = static_cast<int64_t>(pairs.size());
  std::vector<int64_t> idx;
  for (const auto& [a, b] : pairs) {
    idx.push_back(a);
    idx.push_back(b);
  }
  auto sel = at::tensor(idx, at::kLong);
  // A copy from pageable memory would wait for the kernels queued before it; from page-locked memory it does not.
  sel = tokens.is_cuda() ? sel.pin_memory().to(tokens.device(), true) : sel.to(tokens.device());
  auto f = model_->features(tokens.index_select(0, sel), n, 2, ph, pw);
  return {f.cam.to(at::kFloat).reshape({n, 2, -1}), f.pts.to(at::kFloat).reshape({n, 2, -1})};
}

PairViewFeatures FeatureExtractor::decode_pairs(const at::Tensor& tokens,
                                                const std::vector<std::pair<int64_t, int64_t>>& pairs,
                                                int64_t batch) const {
  std::vector<at::Tensor> cams, pts;
  for (size_t i = 0; i < pairs.size(); i += static_cast<size_t>(batch)) {
    const size_t n = std::min(pairs.size() - i, static_cast<size_t>(batch));
    auto f = decode_batch(tokens, {pairs.begin() + static_cast<long>(i), pairs.begin() + static_cast<long>(i + n)});
    cams.push_back(f.cam);
    pts.push_back(f.pts);
  }
  if (cams.empty()) return {at::empty({0, 2, cam_dim()}), at::empty({0, 2, pts_dim()})};
  return {at::cat(cams, 0).cpu(), at::cat(pts, 0).cpu()};
}

int64_t batch_that_fits(int64_t free, int64_t fixed, int64_t per_pair, int64_t cap) {
  const double budget = 0.85 * static_cast<double>(free) - static_cast<double>(fixed);
  const double n = per_pair > 0 ? std::floor(budget / static_cast<double>(per_pair)) : static_cast<double>(cap);
  return std::clamp<int64_t>(static_cast<int64_t>(std::max(1.0, std::min(n, static_cast<double>(cap)))), 1, cap);
}

int64_t auto_batch(const FeatureExtractor& fx, int64_t cap) {
  const auto dev = fx.model()->precision().device;
  if (!dev.is_cuda()) {
    spdlog::info("extract: --batch auto on the CPU: 4 pairs per decoder batch");
    return 4;
  }
  at::NoGradGuard ng;
  const auto sz = fx.image_size();
  auto tokens = fx.encode(at::rand({2, 3, sz.height, sz.width}), 2);
  device_synchronize(dev);
  auto peak_of = [&](const std::vector<std::pair<int64_t, int64_t>>& pairs) {
    const int64_t before = device_allocated_bytes(dev);
    reset_device_peak_memory(dev);
    (void)fx.decode_pairs(tokens, pairs, static_cast<int64_t>(pairs.size()));
    device_synchronize(dev);
    return device_peak_memory_bytes(dev) - before;
  };
  const int64_t one = peak_of({{0, 1}}), two = peak_of({{0, 1}, {1, 0}});
  const int64_t per_pair = std::max<int64_t>(two - one, 1), fixed = std::max<int64_t>(one - per_pair, 0);
  tokens = at::Tensor();
  const int64_t free = device_free_memory_bytes(dev);
  const int64_t b = batch_that_fits(free, fixed, per_pair, cap);
  spdlog::info(
      "extract: --batch auto on {}: {:.2f} GB free, a decoder run takes {:.2f} GB + {:.2f} GB per pair: {} "
      "pairs per batch (at most {})",
      dev.str(), free / 1e9, fixed / 1e9, per_pair / 1e9, b, cap);
  return b;
}

std::pair<at::Tensor, at::Tensor> ordered_features(const PairViewFeatures& f, int64_t k, bool swapped) {
  auto c = f.cam[k], p = f.pts[k];
  int64_t s = swapped ? 1 : 0, t = swapped ? 0 : 1;
  return {at::cat({c[s], c[t]}, 0), at::cat({p[s], p[t]}, 0)};
}

}  // namespace airalign::features
