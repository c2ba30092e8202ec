// The ensemble of a training run's fold models (docs/method.md §5): with M selected models,
//   heading = atan2 of the mean of the M unit vectors ĥ_m (vector averaging: 350° and 10° give 0°, not 180°),
//   range   = mean of the M de-normalised translations t̃_m,
// and, per prediction, the spread across the members:
//   heading_spread_deg = mean over m of the circular distance (angles::circular_distance) between member m's heading
//                        and the ensemble heading (the mean angular deviation, degrees, in [0, 180]; 0 for M = 1),
//   range_std          = population standard deviation (divide by M) of the M translations (metres).
// Also what the on-board `airalign align` calls on one pair's features.
#pragma once

#include <ATen/ATen.h>
#include <c10/core/Device.h>
#include <nlohmann/json.hpp>

#include <memory>
#include <string>
#include <vector>

namespace airalign::align {

struct Prediction {
  double heading_deg = 0;         // (-180, 180]
  double range_m = 0;             // signed
  double heading_spread_deg = 0;  // >= 0
  double range_std = 0;           // >= 0
};

struct BatchPrediction {
  std::vector<double> heading_deg, range_m, heading_spread_deg, range_std;
  size_t size() const { return heading_deg.size(); }
};

// The combination rule on member outputs: unit [M, N, 2] (each member's ĥ), range [M, N] (each member's t̃, metres).
// Returns double tensors [N] on the CPU: heading (degrees), range, heading_spread_deg, range_std.
struct Combined {
  at::Tensor heading, range, heading_spread_deg, range_std;
};
Combined combine_members(const at::Tensor& unit, const at::Tensor& range);

struct EnsembleMember {
  int fold = 0;
  int64_t epoch = 0;
  double score = 0;
  std::string dir;
};

class Ensemble {
 public:
  // Loads every fold model listed in RUN/summary.json (fold_k/config.json + fold_k/best.safetensors, checked by
  // SHA-256, names and shapes) onto `device`. An unfinished or damaged RUN is an error that says what is missing.
  static Ensemble load(const std::string& run_dir, c10::Device device = c10::Device(c10::kCPU));

  // One pair: f_cam [cam_dim] (or [1, cam_dim]), f_pts [pts_dim] (or [1, pts_dim]), any float dtype and device.
  Prediction predict(const at::Tensor& f_cam, const at::Tensor& f_pts) const;
  // N pairs: f_cam [N, cam_dim], f_pts [N, pts_dim] (any float dtype, e.g. a store's f16 on the CPU), processed in
  // chunks of `chunk` rows moved to the ensemble's device and cast to float32 there.
  BatchPrediction predict_batch(const at::Tensor& f_cam, const at::Tensor& f_pts, int64_t chunk = 16384) const;

  int64_t cam_dim() const;
  int64_t pts_dim() const;
  size_t size() const;
  const std::vector<EnsembleMember>& members() const;
  // The feature settings the models were trained on (the training store's recipe, image size, backbone, ...).
  const nlohmann::json& store_info() const;
  // The values of store_info() that define the features, by the names `predict` compares with a store:
  // feature_recipe, recipe, image_size, resize_method, backbone_sha256, backbone_config (the record's
  // backbone.config), compute_dtype, store_dtype. A record that lacks any of them (a run of an older airalign) is
  // refused rather than assumed to match: the error starts with `context` and names RUN and the missing keys.
  // `predict` and `align` both go through here, so they refuse the same runs.
  nlohmann::json feature_settings(const std::string& context) const;
  // RUN/summary.json as training wrote it (per-fold scores, cross-validated score, held-out RMS errors).
  const nlohmann::json& summary() const;
  const std::string& run_dir() const;
  c10::Device device() const;

 private:
  Ensemble() = default;
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

}  // namespace airalign::align
