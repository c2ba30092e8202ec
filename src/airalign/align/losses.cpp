#include "airalign/align/losses.h"

#include <cmath>

#include "airalign/align/heads.h"
#include "airalign/common/circular.h"
#include "airalign/common/error.h"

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
    const double g = angles::floor_mod360(ph[i]);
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

// mean over valid rows of num / den along the last dimension; rows left out contribute neither value nor gradient
// (their denominator is replaced by 1 before dividing, so a zero truth cannot make an inf × 0 = NaN gradient).
at::Tensor masked_relative_mean(const at::Tensor& num, const at::Tensor& den, const at::Tensor& valid) {
  auto safe_den = at::where(valid > 0.5, den, at::ones_like(den));
  return (num / safe_den * valid).sum(-1) / valid.sum(-1).clamp_min(1.0);
}

// The loss of docs/method.md §4 with every mean over the last dimension; `rows` (1 / 0 per row, or undefined: all
// rows count) masks padding out of every term. The smooth-L1 means are plain means when no mask is given.
LossTerms loss_terms(const at::Tensor& heading_unit, const at::Tensor& trans_norm, const LossTargets& tg,
                     const at::Tensor& rows, const LossConfig& c) {
  const auto dtype = heading_unit.scalar_type();
  LossTerms L;
  if (!rows.defined()) {
    L.head = at::smooth_l1_loss(heading_unit, tg.h().to(dtype), at::Reduction::Mean, c.smooth_l1_beta);
    L.trans = at::smooth_l1_loss(trans_norm, tg.t_bar().to(dtype), at::Reduction::Mean, c.smooth_l1_beta);
  } else {
    auto n = rows.sum(-1).clamp_min(1.0);
    auto head = at::smooth_l1_loss(heading_unit, tg.h().to(dtype), at::Reduction::None, c.smooth_l1_beta).sum(-1);
    auto trans = at::smooth_l1_loss(trans_norm, tg.t_bar().to(dtype), at::Reduction::None, c.smooth_l1_beta);
    L.head = (head * rows).sum(-1) / (2.0 * n);  // the mean over the 2 components of every real row
    L.trans = (trans * rows).sum(-1) / n;
  }
  auto zero = at::zeros_like(L.head);
  auto counts = [&](const at::Tensor& valid) { return rows.defined() ? valid.to(dtype) * rows : valid.to(dtype); };
  L.total = L.head + L.trans;
  if (c.rel_ang_loss) {
    auto theta_hat = heading_degrees(heading_unit);                               // (-180, 180]
    auto theta_hat_mod = at::where(theta_hat < 0, theta_hat + 360.0, theta_hat);  // floored mod 360
    auto theta_mod = tg.theta_mod().to(dtype);
    auto d = angles::circular_distance(theta_hat_mod, theta_mod);
    L.rel_ang = masked_relative_mean(d, theta_mod + c.eps, counts(tg.ang_valid()));
    L.total = L.total + c.lambda_ang * L.rel_ang;
  } else {
    L.rel_ang = zero;
  }
  if (c.rel_dist_loss) {
    auto t = tg.t().to(dtype);
    auto t_tilde = denormalize_translation(trans_norm, c.t_min, c.t_max);
    L.rel_dist = masked_relative_mean(at::abs(t_tilde - t), at::abs(t) + c.eps, counts(tg.dist_valid()));
    L.total = L.total + c.lambda_dist * L.rel_dist;
  } else {
    L.rel_dist = zero;
  }
  return L;
}

}  // namespace

LossTerms airalign_loss(const at::Tensor& heading_unit, const at::Tensor& trans_norm, const LossTargets& tg,
                        const LossConfig& c) {
  return loss_terms(heading_unit, trans_norm, tg, at::Tensor(), c);
}

LossTerms airalign_loss_folds(const at::Tensor& heading_unit, const at::Tensor& trans_norm, const LossTargets& tg,
                              const at::Tensor& rows, const LossConfig& c) {
  if (heading_unit.dim() != 3 || trans_norm.dim() != 2 || rows.sizes() != trans_norm.sizes() || tg.table.dim() != 3 ||
      tg.table.size(0) != rows.size(0) || tg.table.size(1) != rows.size(1))
    fail("loss: fold-batched inputs must be [K, B, 2], [K, B], targets [K, B, 7] and rows [K, B]; got {}, {}, {}, {}",
         c10::str(heading_unit.sizes()), c10::str(trans_norm.sizes()), c10::str(tg.table.sizes()),
         c10::str(rows.sizes()));
  return loss_terms(heading_unit, trans_norm, tg, rows.to(heading_unit.scalar_type()), c);
}

}  // namespace airalign::align
