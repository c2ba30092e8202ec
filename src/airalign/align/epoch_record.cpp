#include "airalign/align/epoch_record.h"

#include <fmt/format.h>

#include "airalign/io/json.h"

namespace airalign::align {

const std::vector<EpochRecordField>& epoch_record_fields() {
  using R = EpochRecord;
  static const std::vector<EpochRecordField> f = {
      {"fold", &R::fold},
      {"epoch", &R::epoch},
      {"lr", &R::lr},
      {"loss", &R::loss},
      {"l_head", &R::head},
      {"l_rel_ang", &R::rel_ang},
      {"l_trans", &R::trans},
      {"l_rel_dist", &R::rel_dist},
      {"val_dist", &R::val_dist},
      {"val_ang", &R::val_ang},
      {"val_score", &R::val_score},
      {"val_skipped_dist", &R::val_skipped_dist},
      {"val_skipped_ang", &R::val_skipped_ang},
      {"val_mae_deg", &R::val_mae_deg},
      {"val_mae_m", &R::val_mae_m},
      {"best_epoch", &R::best_epoch},
      {"best_score", &R::best_score},
      {"seconds", &R::seconds, 3},
  };
  return f;
}

nlohmann::json EpochRecord::to_json() const {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& f : epoch_record_fields()) std::visit([&](auto m) { j[f.name] = this->*m; }, f.member);
  return j;
}

EpochRecord EpochRecord::from_json(const nlohmann::json& j, const std::string& what) {
  EpochRecord r;
  for (const auto& f : epoch_record_fields())
    std::visit(
        [&](auto m) {
          using T = std::decay_t<decltype(r.*m)>;
          if constexpr (std::is_same_v<T, double>)
            r.*m = io::require_number(j, f.name, what);
          else
            r.*m = static_cast<T>(io::require_int(j, f.name, what));
        },
        f.member);
  return r;
}

std::string EpochRecord::csv_header() {
  std::string s;
  for (const auto& f : epoch_record_fields()) s += (s.empty() ? "" : ",") + std::string(f.name);
  return s;
}

std::string EpochRecord::csv_row() const {
  std::string s;
  for (const auto& f : epoch_record_fields()) {
    if (!s.empty()) s += ',';
    std::visit(
        [&](auto m) {
          const auto v = this->*m;
          if constexpr (std::is_same_v<decltype(v), const double>)
            s += f.csv_decimals >= 0 ? fmt::format("{:.{}f}", v, f.csv_decimals) : fmt::format("{:.9g}", v);
          else
            s += fmt::format("{}", v);
        },
        f.member);
  }
  return s + "\n";
}

}  // namespace airalign::align
