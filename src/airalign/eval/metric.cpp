#include "airalign/metric.h"

#include <algorithm>
#include <cmath>

#include "airalign/common/circular.h"
#include "airalign/common/error.h"

namespace airalign::eval {

using namespace angles;  // the circular difference the metric and the loss share

namespace {

constexpr double kLampEps = 1e-12;  // LaMP's compute_metrics_np eps (docs/pairuav.md §6)

// Neumaier-compensated sum: millions of terms of very different sizes (docs/pairuav.md §4: 2.77M test rows).
struct Mean {
  double sum = 0, comp = 0;
  size_t n = 0;
  void add(double x) {
    double t = sum + x;
    if (!std::isfinite(t)) {  // a term or the sum beyond double range: the mean is infinite, not inf - inf = NaN
      sum = t;
      ++n;
      return;
    }
    comp += std::abs(sum) >= std::abs(x) ? (sum - t) + x : (x - t) + sum;
    sum = t;
    ++n;
  }
  double value() const {
    if (n == 0) return 0.0;
    return std::isfinite(sum) ? (sum + comp) / static_cast<double>(n) : sum;
  }
};

// One term of the dist or ang mean: counted (with its value) or left out.
struct Term {
  bool counted;
  bool guarded;
  double value;
};

Term dist_term(double pred, double truth, Rule rule) {
  double err = std::abs(pred - truth), den = std::abs(truth);
  switch (rule) {
    case Rule::Default:
      if (den > kDefaultZero) return {true, false, err / den};
      return {false, true, 0};
    case Rule::Lamp:
      if (den > kLampEps) return {true, false, err / den};
      return {err <= kLampEps, true, 0};
    case Rule::Clamp1:
      return {true, den < 1, err / std::max(den, 1.0)};
  }
  return {false, false, 0};
}

Term ang_term(double pred, double truth, Rule rule) {
  double g = floor_mod360(truth);
  switch (rule) {
    case Rule::Default:
      if (g > kDefaultZero) return {true, false, circular_distance(floor_mod360(pred), g) / g};
      return {false, true, 0};
    case Rule::Lamp: {
      // LaMP: angle_abs = |((pred - gt + 180) % 360) - 180|, the denominator |gt % 360|.
      double err = std::abs(wrap180(pred - truth));
      if (g > kLampEps) return {true, false, err / g};
      return {err <= kLampEps, true, 0};
    }
    case Rule::Clamp1:
      return {true, g < 1, circular_distance(floor_mod360(pred), g) / std::max(g, 1.0)};
  }
  return {false, false, 0};
}

size_t bucket_of(double abs_range) {
  const auto& e = range_bucket_edges();
  size_t b = std::upper_bound(e.begin(), e.end(), abs_range) - e.begin();  // first edge > abs_range
  return std::min(b, e.size() - 1) - 1;
}

}  // namespace

Rule parse_rule(const std::string& name) {
  if (name == "default") return Rule::Default;
  if (name == "lamp") return Rule::Lamp;
  if (name == "clamp1") return Rule::Clamp1;
  fail("unknown metric rule \"{}\" (expected default, lamp or clamp1)", name);
}

const char* rule_name(Rule rule) {
  switch (rule) {
    case Rule::Default:
      return "default";
    case Rule::Lamp:
      return "lamp";
    case Rule::Clamp1:
      return "clamp1";
  }
  return "?";
}

std::string rule_guard_description(Rule rule) {
  switch (rule) {
    case Rule::Default:
      return "rows with |true range| <= 1e-9 are left out of dist, rows with true heading mod 360 <= 1e-9 out of ang";
    case Rule::Lamp:
      return "rows with |true range| (resp. true heading mod 360) <= 1e-12 score 0 when the error is <= 1e-12 and "
             "are left out otherwise";
    case Rule::Clamp1:
      return "every row counts; denominators below 1 (m or deg) are clamped to 1";
  }
  return "?";
}

const std::vector<double>& range_bucket_edges() {
  static const std::vector<double> edges{0, 5, 15, 35, 55, 80, 115, std::numeric_limits<double>::infinity()};
  return edges;
}

Metrics evaluate(const std::vector<double>& pred_heading, const std::vector<double>& pred_range,
                 const std::vector<double>& true_heading, const std::vector<double>& true_range, Rule rule) {
  const size_t n = true_heading.size();
  if (pred_heading.size() != n || pred_range.size() != n || true_range.size() != n)
    fail("metric: length mismatch: {} predicted headings, {} predicted ranges, {} true headings, {} true ranges",
         pred_heading.size(), pred_range.size(), n, true_range.size());

  const auto& edges = range_bucket_edges();
  struct BucketAcc {
    Mean dist, ang, deg, m;
  };
  std::vector<BucketAcc> acc(edges.size() - 1);
  Mean dist, ang, both, deg, m;
  Metrics out;
  out.rule = rule;
  out.rows = n;
  for (size_t i = 0; i < n; ++i) {
    const double ph = pred_heading[i], pr = pred_range[i], th = true_heading[i], tr = true_range[i];
    if (!std::isfinite(ph) || !std::isfinite(pr) || !std::isfinite(th) || !std::isfinite(tr))
      fail("metric: row {} is not finite: predicted ({}, {}), true ({}, {})", i, ph, pr, th, tr);
    Term d = dist_term(pr, tr, rule), a = ang_term(ph, th, rule);
    double err_deg = circular_distance(floor_mod360(ph), floor_mod360(th));
    double err_m = std::abs(pr - tr);
    BucketAcc& b = acc[bucket_of(std::abs(tr))];
    if (d.counted) dist.add(d.value), b.dist.add(d.value);
    if (a.counted) ang.add(a.value), b.ang.add(a.value);
    if (d.counted && a.counted) both.add(0.5 * (d.value + a.value));
    out.guarded_dist += d.guarded;
    out.guarded_ang += a.guarded;
    deg.add(err_deg), b.deg.add(err_deg);
    m.add(err_m), b.m.add(err_m);
  }
  out.dist = dist.value();
  out.ang = ang.value();
  out.score = 0.5 * (out.dist + out.ang);
  out.counted_dist = dist.n;
  out.counted_ang = ang.n;
  out.skipped_dist = n - dist.n;
  out.skipped_ang = n - ang.n;
  out.score_rowwise = both.value();
  out.counted_both = both.n;
  out.mae_deg = deg.value();
  out.mae_m = m.value();
  out.ang_180 = out.mae_deg / 180.0;
  out.score_180 = 0.5 * (out.dist + out.ang_180);
  for (size_t k = 0; k < acc.size(); ++k) {
    BucketMetrics bm;
    bm.lo = edges[k];
    bm.hi = edges[k + 1];
    bm.rows = acc[k].deg.n;
    bm.counted_dist = acc[k].dist.n;
    bm.counted_ang = acc[k].ang.n;
    bm.dist = acc[k].dist.value();
    bm.ang = acc[k].ang.value();
    bm.mae_deg = acc[k].deg.value();
    bm.mae_m = acc[k].m.value();
    out.buckets.push_back(bm);
  }
  return out;
}

}  // namespace airalign::eval
