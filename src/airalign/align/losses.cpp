#include "airalign/align/losses.h"

#include <cmath>

#include "airalign/align/heads.h"
#include "airalign/common/error.h"
#include "airalign/eval/circular.h"

namespace airalign::align {

LossTargets make_loss_targets(const at::Tensor& heading, const at::Tensor& range, double t_min, double t_max,
                              at::ScalarType dtype) {
  if (!heading.defined() || !range.defined()) fail("loss targets: labels are missing");
  auto h = heading.to(at::kCPU, at::kDouble).contiguous();
  auto r = range.to(at::kCPU, at::kDouble).contiguous();
  if (h.dim() != 1 || r.sizes() != h.sizes()) fail("loss targets: heading and range must be [N] tensors of one size");
  const int64_t n = h.size(0);
  auto out = at::empty({n, 7}, at::kDouble);
  const double* ph = h.data_ptr<double>();
  const double* pr = r.data_ptr<double>();
  double* po = out.data_ptr<double>();
  const double span = t_max - t_min;
  for (int64_t i = 0; i < n; ++i) {
    const double rad = ph[i] * (M_PI / 180.0);
    const double g = eval::floor_mod360(ph[i]);
    double* row = po + 7 * i;
    row[0] = std::cos(rad);
    row[1] = std::sin(rad);
    row[2] = g;
    row[3] = g > kValidityThreshold ? 1.0 : 0.0;
    row[4] = (pr[i] - t_min) / span;
    row[5] = pr[i];
    row[6] = std::abs(pr[i]) > kValidityThreshold ? 1.0 : 0.0;
  }
  return {out.to(dtype)};
}

ValidityCounts count_left_out(const LossTargets& t) {
  ValidityCounts c;
  c.rows = t.rows();
  c.left_out_ang = c.rows - static_cast<int64_t>(t.ang_valid().sum().item<double>());
  c.left_out_dist = c.rows - static_cast<int64_t>(t.dist_valid().sum().item<double>());
  return c;
}

namespace {

// mean over valid rows of num / den; rows left out contribute neither value nor gradient (their denominator is
// replaced by 1 before dividing, so a zero truth cannot make an inf × 0 = NaN gradient).
at::Tensor masked_relative_mean(const at::Tensor& num, const at::Tensor& den, const at::Tensor& valid) {
  auto safe_den = at::where(valid > 0.5, den, at::ones_like(den));
  return (num / safe_den * valid).sum() / valid.sum().clamp_min(1.0);
}

}  // namespace

LossTerms airalign_loss(const at::Tensor& heading_unit, const at::Tensor& trans_norm, const LossTargets& tg,
                        const LossConfig& c) {
  const auto dtype = heading_unit.scalar_type();
  LossTerms L;
  L.head = at::smooth_l1_loss(heading_unit, tg.h().to(dtype), at::Reduction::Mean, c.smooth_l1_beta);
  L.trans = at::smooth_l1_loss(trans_norm, tg.t_bar().to(dtype), at::Reduction::Mean, c.smooth_l1_beta);
  auto zero = at::zeros({}, heading_unit.options());
  L.total = L.head + L.trans;
  if (c.rel_ang_loss) {
    auto theta_hat = heading_degrees(heading_unit);                               // (-180, 180]
    auto theta_hat_mod = at::where(theta_hat < 0, theta_hat + 360.0, theta_hat);  // floored mod 360
    auto theta_mod = tg.theta_mod().to(dtype);
    auto d = eval::circular_distance(theta_hat_mod, theta_mod);
    L.rel_ang = masked_relative_mean(d, theta_mod + c.eps, tg.ang_valid().to(dtype));
    L.total = L.total + c.lambda_ang * L.rel_ang;
  } else {
    L.rel_ang = zero;
  }
  if (c.rel_dist_loss) {
    auto t = tg.t().to(dtype);
    auto t_tilde = denormalize_translation(trans_norm, c.t_min, c.t_max);
    L.rel_dist = masked_relative_mean(at::abs(t_tilde - t), at::abs(t) + c.eps, tg.dist_valid().to(dtype));
    L.total = L.total + c.lambda_dist * L.rel_dist;
  } else {
    L.rel_dist = zero;
  }
  return L;
}

}  // namespace airalign::align
