// The challenge metric (docs/method.md §6, docs/pairuav.md §6): mean relative distance error, mean relative angle
// error, and their mean. The same function scores held-out folds in training and `airalign eval`
// (one implementation per idea: model selection scores what `eval` scores).
//
// Per row, with t the true range, θ the true heading, and g = floor_mod360(θ) (common/circular.h):
//   Rule::Default (docs/method.md §6): dist counts when |t| > 1e-9, e_dist = |t̂ - t| / |t|;
//                  ang counts when g > 1e-9, e_ang = circular_distance(floor_mod360(θ̂), g) / g.
//   Rule::Lamp    (LaMP's compute_metrics_np, docs/pairuav.md §6, term for term): e_ang = |wrap180(θ̂ - θ)| / g and
//                  e_dist = |t̂ - t| / |t| when g > 1e-12 (resp. |t| > 1e-12); a row with g <= 1e-12 (resp.
//                  |t| <= 1e-12) scores 0 when its absolute error is <= 1e-12 and is left out otherwise.
//   Rule::Clamp1  every row counts: e_dist = |t̂ - t| / max(|t|, 1), e_ang = circular_distance(...) / max(g, 1).
// dist and ang are the means over the rows that count; score = (dist + ang) / 2 of those aggregate means (the
// leaderboard's final_score, docs/pairuav.md §6, §11), not a per-row mean.
// A mean over zero rows is defined as 0; the counted/skipped counts tell why (e.g. every truth was 0).
// mae_deg (circular distance in degrees) and mae_m (|Δrange|) are plain means over all rows, whatever the rule;
// ang_180 = mae_deg / 180 is the "/180" angle variant some peers used (docs/pairuav.md §6 candidate (b)).
#pragma once

#include <cstddef>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace airalign::eval {

enum class Rule { Default, Lamp, Clamp1 };

// The default rule's validity threshold (docs/method.md §6): a row counts in the distance mean when
// |true range| > this, in the angle mean when the true heading mod 360 > this. The training loss's relative terms
// use the same rule (§4).
inline constexpr double kDefaultZero = 1e-9;

Rule parse_rule(const std::string& name);  // "default" | "lamp" | "clamp1"; fails otherwise
const char* rule_name(Rule rule);
// One line on what the rule does with zero truths, for reports ("left out when |range| <= 1e-9", ...).
std::string rule_guard_description(Rule rule);

// |true range| buckets of the breakdown table, [lo, hi). The last bucket is open-ended (hi = +inf), so a truth
// beyond the nominal ±132 m (docs/pairuav.md §3.1) still lands in a bucket.
const std::vector<double>& range_bucket_edges();  // {0, 5, 15, 35, 55, 80, 115, +inf}

struct BucketMetrics {
  double lo = 0, hi = std::numeric_limits<double>::infinity();
  size_t rows = 0;
  size_t counted_dist = 0, counted_ang = 0;  // rows of this bucket in the dist / ang means
  double dist = 0, ang = 0;                  // means under the rule over those rows (0 when none)
  double mae_deg = 0, mae_m = 0;             // over all rows of the bucket (0 when empty)
};

struct Metrics {
  Rule rule = Rule::Default;
  size_t rows = 0;
  double dist = 0, ang = 0, score = 0;
  size_t counted_dist = 0, counted_ang = 0;  // rows in the dist / ang means
  size_t skipped_dist = 0, skipped_ang = 0;  // rows left out of them (rows = counted + skipped)
  // Rows that met the rule's zero guard: Default: truth <= 1e-9 (all skipped); Lamp: truth <= 1e-12 (scored 0
  // when exact, skipped otherwise); Clamp1: denominator below 1 and clamped (none skipped).
  size_t guarded_dist = 0, guarded_ang = 0;
  // LaMP's own final_score: the mean of per-row (e_dist + e_ang) / 2 over rows counted in both means. Equals
  // `score` when no row is skipped; reported for comparison with LaMP's numbers.
  double score_rowwise = 0;
  size_t counted_both = 0;
  double mae_deg = 0, mae_m = 0;
  double ang_180 = 0, score_180 = 0;   // mae_deg / 180, and (dist + ang_180) / 2
  std::vector<BucketMetrics> buckets;  // one per range_bucket_edges() interval, by |true range|
};

// All four vectors must have the same length and hold finite values (fails naming the first bad row otherwise).
// Headings in degrees (any representation: they are taken mod 360), ranges in metres (signed).
Metrics evaluate(const std::vector<double>& pred_heading, const std::vector<double>& pred_range,
                 const std::vector<double>& true_heading, const std::vector<double>& true_range,
                 Rule rule = Rule::Default);

// `airalign eval`: two tables (result.txt, predictions.csv or a labelled feature store) read in full and checked,
// matched by pair index and scored. `rule`: none for the rule the predictions' training run selected its epochs
// with (RUN/heldout_predictions.csv, or a predict folder whose predict.json names the run), else Default; an
// explicit rule that differs from the run's is used, with a warning. Fails (airalign::Error) naming the file on
// bad input and when no row matches.
struct ScoredFiles {
  Metrics metrics;
  std::string pred, truth;    // the paths as read
  Rule rule = Rule::Default;  // the rule scored with
};
ScoredFiles score_files(const std::filesystem::path& pred, const std::filesystem::path& truth,
                        std::optional<Rule> rule = std::nullopt);

}  // namespace airalign::eval
