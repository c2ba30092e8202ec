// One row of RUN/log.csv and of a checkpoint's history: what one epoch of one round did. The fields come from one
// table (epoch_record_fields()), which gives log.csv its header and rows and the checkpoint its JSON, and reads the
// JSON back: a new field cannot be forgotten in one of them.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

namespace airalign::align {

struct EpochRecord {
  int fold = 0;
  int64_t epoch = 0;  // 1-based
  double lr = 0, loss = 0, head = 0, rel_ang = 0, trans = 0, rel_dist = 0;
  double val_dist = 0, val_ang = 0, val_score = 0, val_mae_deg = 0, val_mae_m = 0;
  int64_t val_skipped_dist = 0, val_skipped_ang = 0;
  int64_t best_epoch = 0;
  double best_score = 0, seconds = 0;

  nlohmann::json to_json() const;
  // Every field of the table is required; `what` names the source in errors.
  static EpochRecord from_json(const nlohmann::json& j, const std::string& what);
  static std::string csv_header();  // log.csv's first line, without the newline
  std::string csv_row() const;      // one log.csv line, with the newline
};

struct EpochRecordField {
  const char* name;  // log.csv column and JSON key
  std::variant<int EpochRecord::*, int64_t EpochRecord::*, double EpochRecord::*> member;
  // log.csv writes a double with 9 significant digits, or with this many decimals when >= 0 (the seconds: their
  // digits beyond the millisecond are noise).
  int csv_decimals = -1;
};

// In log.csv's column order.
const std::vector<EpochRecordField>& epoch_record_fields();

}  // namespace airalign::align
