// The metric as people and programs read it: a text table and a JSON object (the `airalign eval` outputs, also
// usable by the trainer's logs).
#pragma once

#include <nlohmann/json.hpp>

#include <string>

#include "airalign/metric.h"

namespace airalign::eval {

// Keys: rule, rows, dist, ang, score, counted_dist, counted_ang, skipped_dist, skipped_ang, guarded_dist,
// guarded_ang, score_rowwise, counted_both, mae_deg, mae_m, ang_180, score_180, guard (text), buckets: [{lo, hi
// (null when open-ended), rows, counted_dist, counted_ang, dist, ang, mae_deg, mae_m}].
nlohmann::json metrics_json(const Metrics& m);

// A human-readable report: the three scores, what was left out and why, MAEs, the /180 variant, and the
// |range| bucket table. Ends with a newline.
std::string metrics_table(const Metrics& m);

}  // namespace airalign::eval
