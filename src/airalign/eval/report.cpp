#include "airalign/eval/report.h"

#include <fmt/format.h>

#include <cmath>
#include <iterator>

namespace airalign::eval {

nlohmann::json metrics_json(const Metrics& m) {
  nlohmann::json j;
  j["rule"] = rule_name(m.rule);
  j["guard"] = rule_guard_description(m.rule);
  j["rows"] = m.rows;
  j["dist"] = m.dist;
  j["ang"] = m.ang;
  j["score"] = m.score;
  j["counted_dist"] = m.counted_dist;
  j["counted_ang"] = m.counted_ang;
  j["skipped_dist"] = m.skipped_dist;
  j["skipped_ang"] = m.skipped_ang;
  j["guarded_dist"] = m.guarded_dist;
  j["guarded_ang"] = m.guarded_ang;
  j["score_rowwise"] = m.score_rowwise;
  j["counted_both"] = m.counted_both;
  j["mae_deg"] = m.mae_deg;
  j["mae_m"] = m.mae_m;
  j["ang_180"] = m.ang_180;
  j["score_180"] = m.score_180;
  auto& buckets = j["buckets"] = nlohmann::json::array();
  for (const auto& b : m.buckets) {
    buckets.push_back({{"lo", b.lo},
                       {"hi", std::isfinite(b.hi) ? nlohmann::json(b.hi) : nlohmann::json(nullptr)},
                       {"rows", b.rows},
                       {"counted_dist", b.counted_dist},
                       {"counted_ang", b.counted_ang},
                       {"dist", b.dist},
                       {"ang", b.ang},
                       {"mae_deg", b.mae_deg},
                       {"mae_m", b.mae_m}});
  }
  return j;
}

namespace {

// A table cell: six decimals, as result.txt writes them, up to 1e9; beyond that (a diverged model's errors) the
// same six significant digits in exponent form, not a 300-digit integer part.
std::string cell(double v) {
  return std::fabs(v) < 1e9 ? fmt::format("{:.6f}", v) : fmt::format("{:.6e}", v);
}

}  // namespace

std::string metrics_table(const Metrics& m) {
  std::string s;
  auto out = std::back_inserter(s);
  fmt::format_to(out, "rule   {} ({})\n", rule_name(m.rule), rule_guard_description(m.rule));
  fmt::format_to(out, "rows   {}\n\n", m.rows);
  fmt::format_to(out, "dist   {}   mean |Δrange| / |range| over {} rows ({} left out)\n", cell(m.dist), m.counted_dist,
                 m.skipped_dist);
  fmt::format_to(out, "ang    {}   mean circular error / (heading mod 360) over {} rows ({} left out)\n", cell(m.ang),
                 m.counted_ang, m.skipped_ang);
  fmt::format_to(out, "score  {}   (dist + ang) / 2\n\n", cell(m.score));
  const char* guard = m.rule == Rule::Clamp1 ? "denominator clamped to 1" : "zero truth";
  fmt::format_to(out, "rows meeting the guard ({}): {} for dist, {} for ang\n", guard, m.guarded_dist, m.guarded_ang);
  if (m.rule == Rule::Lamp)
    fmt::format_to(out, "of those, scored 0 as exact: {} for dist, {} for ang\n", m.guarded_dist - m.skipped_dist,
                   m.guarded_ang - m.skipped_ang);
  fmt::format_to(out, "row-wise score (LaMP's final_score): {} over {} rows counted in both\n", cell(m.score_rowwise),
                 m.counted_both);
  fmt::format_to(out, "MAE    {} deg   {} m   (all rows)\n", cell(m.mae_deg), cell(m.mae_m));
  fmt::format_to(out, "/180   ang_180 {}   score_180 {}   (angle error / 180 instead of / heading)\n\n",
                 cell(m.ang_180), cell(m.score_180));
  fmt::format_to(out, "{:>13} {:>9} {:>10} {:>10} {:>11} {:>10}\n", "|range| (m)", "rows", "dist", "ang", "MAE deg",
                 "MAE m");
  for (const auto& b : m.buckets) {
    std::string label = std::isfinite(b.hi) ? fmt::format("[{:g}, {:g})", b.lo, b.hi) : fmt::format(">= {:g}", b.lo);
    auto mean = [](size_t n, double v) { return n ? cell(v) : std::string("-"); };
    fmt::format_to(out, "{:>13} {:>9} {:>10} {:>10} {:>11} {:>10}\n", label, b.rows, mean(b.counted_dist, b.dist),
                   mean(b.counted_ang, b.ang), mean(b.rows, b.mae_deg), mean(b.rows, b.mae_m));
  }
  return s;
}

}  // namespace airalign::eval
