// Geometry features from the frozen π³ (docs/method.md §2): the engine that the extraction controller
// (pipeline/extract.h) drives to fill a feature store from a PairUAV split.
//
// The engine exploits what π³ is: the encoder output of an image does not depend on its partner, so each image of
// a scene is encoded once and reused by every pair holding it; π³ is permutation-equivariant, so one decoder run
// of an unordered pair {a, b} gives the features of both (a, b) and (b, a). Self-pairs run π³ on the image twice.
// The conf decoder and the pixel heads are not computed on this path.
#pragma once

#include <ATen/core/Tensor.h>
#include <nlohmann/json.hpp>

#include <string>
#include <utility>
#include <vector>

#include "airalign/io/image.h"
#include "airalign/pi3/model.h"

namespace airalign::features {

inline constexpr const char* kFeatureRecipe = "pi3.cam_more_mlps+point_dec_patch_mean.v1";
// What kFeatureRecipe computes, in words: the store's `recipe` record, compared by `predict` and `align`.
nlohmann::json feature_recipe_detail();

// Per-view vectors of unordered pairs: for pair k, view 0 is `a` and view 1 is `b`.
struct PairViewFeatures {
  at::Tensor cam;  // [P, 2, Dc]
  at::Tensor pts;  // [P, 2, Dp]
};

class FeatureExtractor {
 public:
  FeatureExtractor(pi3::Pi3 model, io::ImageSize size, io::ResizeMethod resize);

  const pi3::Pi3& model() const { return model_; }
  io::ImageSize image_size() const { return size_; }
  io::ResizeMethod resize() const { return resize_; }
  int64_t cam_dim() const;  // per view
  int64_t pts_dim() const;

  at::Tensor load(const std::string& path) const;  // decoded + resized [3, H, W] float [0, 1]
  // Encoder over images [V, 3, H, W] in chunks of `batch` -> patch tokens [V, hw, C] (activation dtype, device).
  at::Tensor encode(const at::Tensor& images, int64_t batch) const;
  // Decoder + camera/point feature heads for unordered pairs (index into `tokens`), in chunks of `batch` pairs;
  // float32 on the CPU.
  PairViewFeatures decode_pairs(const at::Tensor& tokens, const std::vector<std::pair<int64_t, int64_t>>& pairs,
                                int64_t batch) const;
  // One decoder run of all `pairs`, float32 left on the model's device and not waited for (nothing here waits for
  // the GPU: the caller copies a whole shard's features to the host at once).
  PairViewFeatures decode_batch(const at::Tensor& tokens, const std::vector<std::pair<int64_t, int64_t>>& pairs) const;

 private:
  pi3::Pi3 model_;
  io::ImageSize size_;
  io::ResizeMethod resize_;
};

// f_cam = [c_s; c_t], f_pts = [p_s; p_t] of the ordered pair (view `first` as source), float32 CPU.
std::pair<at::Tensor, at::Tensor> ordered_features(const PairViewFeatures& f, int64_t k, bool swapped);

// --batch auto. On CUDA: the largest batch (at most `cap` pairs) whose decoder run fits the device's free memory, from
// a probe that runs the feature path on one and on two pairs of random tokens and measures the allocator's peak
// (the fixed part and the cost of each further pair), keeping 15 % of the free memory in reserve for the encoder and
// fragmentation. On the CPU: 4 pairs (a pair's GEMMs already fill the cores; batching there only costs memory).
// Logs the figures and the choice.
int64_t auto_batch(const FeatureExtractor& fx, int64_t cap = 64);
// The arithmetic of auto_batch: pairs of `per_pair` bytes over `fixed` bytes that fit 85 % of `free`, in 1..cap.
int64_t batch_that_fits(int64_t free, int64_t fixed, int64_t per_pair, int64_t cap);

}  // namespace airalign::features
