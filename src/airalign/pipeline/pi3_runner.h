// π³ on its own, loaded once and run on tensors the caller prepares (the Python module's Pi3 class, docs/python.md):
// the full forward (π³'s own outputs) and the feature path AirAlign pools (docs/method.md §2). A const runner may be
// used from several threads (each call builds its own graph; no gradients).
#pragma once

#include <ATen/core/Tensor.h>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <memory>
#include <string>

#include "airalign/pipeline/pi3_tools.h"

namespace airalign::pi3 {
struct LoadedPi3;
}

namespace airalign::pipeline {

struct Pi3Maps {
  at::Tensor points, local_points, conf, camera_poses;  // as pi3::Pi3Output (pi3/model.h)
};

struct Pi3PooledFeatures {
  at::Tensor cam, pts;  // [B·N, cam_dim], [B·N, pts_dim]: f_cam and f_pts per view, batch-major
};

class Pi3Runner {
 public:
  // The --weights/--config/--dtype/--device of `airalign pi3`, with the same checks and messages.
  explicit Pi3Runner(const Pi3RunOptions& options);

  // [B, N, 3, H, W] (or [N, 3, H, W], taken as B = 1) floating-point RGB in [0, 1] (values beyond [-0.5, 2], another
  // scale, are refused, as the Aligner refuses them), finite, moved to the model's
  // device and activation dtype: no copy when it already is there. Fails naming what is wrong (UsageError for the
  // shape and dtype, Error for NaN or infinite values).
  at::Tensor prepare(const at::Tensor& images) const;
  Pi3Maps forward(const at::Tensor& prepared) const;
  Pi3PooledFeatures features(const at::Tensor& prepared) const;

  nlohmann::json config_json() const;  // the resolved π³ config
  const std::string& config_source() const;
  std::string device() const;
  std::string dtype() const;  // the compute dtype that runs
  int64_t parameters() const;

 private:
  std::shared_ptr<const pi3::LoadedPi3> loaded_;
};

}  // namespace airalign::pipeline
