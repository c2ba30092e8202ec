#include "airalign/eval/predictions_csv.h"

#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <unordered_map>
#include <unordered_set>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/eval/number.h"
#include "airalign/eval/text_lines.h"

namespace airalign::eval {

namespace {

const char* const kColumns[5] = {"pair_index", "heading", "range", "heading_spread_deg", "range_std"};

std::vector<std::string_view> split_commas(std::string_view line) {
  std::vector<std::string_view> out;
  size_t pos = 0;
  while (true) {
    size_t c = line.find(',', pos);
    if (c == std::string_view::npos) {
      out.push_back(line.substr(pos));
      return out;
    }
    out.push_back(line.substr(pos, c - pos));
    pos = c + 1;
  }
}

bool valid_column_name(std::string_view s) {
  if (s.empty()) return false;
  for (char c : s)
    if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
          c == '-'))
      return false;
  return true;
}

std::string_view first_line(std::string_view text) {
  std::string_view line = text.substr(0, text.find('\n'));
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

bool is_blank_line(std::string_view line) {
  for (char c : line)
    if (c != ' ' && c != '\t') return false;
  return true;
}

int64_t parse_pair_index(std::string_view s, const std::string& name, size_t line_no) {
  if (s.empty()) fail("{}:{}: empty pair_index", name, line_no);
  for (char c : s)
    if (c < '0' || c > '9')
      fail("{}:{}: pair_index {} is not a non-negative integer (digits only)", name, line_no, quote_for_message(s));
  int64_t v = 0;
  auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (r.ec != std::errc() || r.ptr != s.data() + s.size())
    fail("{}:{}: pair_index {} is too large", name, line_no, quote_for_message(s));
  return v;
}

}  // namespace

bool looks_like_predictions_csv(std::string_view text) {
  std::string_view line = first_line(text);
  return line.substr(0, line.find(',')) == "pair_index";
}

Predictions parse_predictions_csv(std::string_view text, const std::string& name) {
  Predictions out;
  size_t columns = 0;
  std::unordered_map<int64_t, size_t> seen;  // pair_index -> line
  for_each_line(text, name, [&](std::string_view line, size_t line_no) {
    check_line_bytes(line, name, line_no);
    if (line_no == 1) {
      auto fields = split_commas(line);
      for (size_t k = 0; k < 5; ++k)
        if (k >= fields.size() || fields[k] != kColumns[k])
          fail("{}:1: header must start with \"{}\", got {}", name, kPredictionsHeader, quote_for_message(line, 120));
      std::unordered_set<std::string_view> names(fields.begin(), fields.begin() + 5);
      for (size_t k = 5; k < fields.size(); ++k) {
        if (!valid_column_name(fields[k]))
          fail("{}:1: extra column {} needs a name of letters, digits, '_', '.' or '-'", name, k + 1);
        if (!names.insert(fields[k]).second)
          fail("{}:1: column name {} appears twice", name, quote_for_message(fields[k]));
        out.extra_columns.emplace_back(fields[k]);
      }
      columns = fields.size();
      return;
    }
    if (line.empty()) fail("{}:{}: empty line", name, line_no);
    if (is_blank_line(line)) fail("{}:{}: blank line", name, line_no);
    auto fields = split_commas(line);
    if (fields.size() != columns)
      fail("{}:{}: {} fields, the header has {} columns", name, line_no, fields.size(), columns);
    PredictionRow row;
    row.pair_index = parse_pair_index(fields[0], name, line_no);
    double* targets[4] = {&row.heading, &row.range, &row.heading_spread_deg, &row.range_std};
    for (size_t k = 1; k < 5; ++k) {
      std::string problem = parse_decimal(fields[k], *targets[k - 1]);
      if (!problem.empty()) fail("{}:{}: column {}: {}", name, line_no, kColumns[k], problem);
    }
    if (row.heading_spread_deg < 0 || row.range_std < 0)
      fail("{}:{}: negative spread (heading_spread_deg {}, range_std {})", name, line_no, row.heading_spread_deg,
           row.range_std);
    auto [it, fresh] = seen.emplace(row.pair_index, line_no);
    if (!fresh) fail("{}:{}: pair_index {} repeated (first on line {})", name, line_no, row.pair_index, it->second);
    out.rows.push_back(row);
  });
  if (columns == 0) fail("{}: empty file (expected the header \"{}\")", name, kPredictionsHeader);
  return out;
}

Predictions read_predictions_csv(const std::filesystem::path& path) {
  return parse_predictions_csv(read_file(path), path.string());
}

std::string encode_predictions_csv(const std::vector<PredictionRow>& rows, const std::string& name) {
  std::string out = std::string(kPredictionsHeader) + "\n";
  out.reserve(rows.size() * 48 + out.size());
  std::unordered_set<int64_t> seen;
  for (size_t i = 0; i < rows.size(); ++i) {
    const auto& r = rows[i];
    if (r.pair_index < 0) fail("{}: row {}: negative pair_index {}", name, i, r.pair_index);
    if (!std::isfinite(r.heading) || !std::isfinite(r.range) || !std::isfinite(r.heading_spread_deg) ||
        !std::isfinite(r.range_std))
      fail("{}: row {} (pair_index {}) is not finite: heading {}, range {}, heading_spread_deg {}, range_std {}", name,
           i, r.pair_index, r.heading, r.range, r.heading_spread_deg, r.range_std);
    if (r.heading_spread_deg < 0 || r.range_std < 0)
      fail("{}: row {} (pair_index {}) has a negative spread", name, i, r.pair_index);
    if (!seen.insert(r.pair_index).second) fail("{}: pair_index {} repeated (row {})", name, r.pair_index, i);
    // fmt's "{}" is the shortest representation that reads back to the same double, locale-independent.
    fmt::format_to(std::back_inserter(out), "{},{},{},{},{}\n", r.pair_index, r.heading, r.range, r.heading_spread_deg,
                   r.range_std);
  }
  return out;
}

void write_predictions_csv(const std::filesystem::path& path, const std::vector<PredictionRow>& rows) {
  write_file_atomic(path, encode_predictions_csv(rows, path.string()));
}

}  // namespace airalign::eval
