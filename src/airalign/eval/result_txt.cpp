#include "airalign/eval/result_txt.h"

#include <cmath>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/eval/number.h"
#include "airalign/eval/text_lines.h"

namespace airalign::eval {

namespace {

bool is_blank(char c) {
  return c == ' ' || c == '\t';
}

size_t token_end(std::string_view line, size_t pos) {
  while (pos < line.size() && !is_blank(line[pos]) && line[pos] != ',') ++pos;
  return pos;
}

size_t skip_blanks(std::string_view line, size_t pos) {
  while (pos < line.size() && is_blank(line[pos])) ++pos;
  return pos;
}

double parse_field(std::string_view token, int field, const std::string& name, size_t line_no) {
  double v = 0;
  std::string problem = parse_decimal(token, v);
  if (!problem.empty()) fail("{}:{}: field {}: {}", name, line_no, field, problem);
  return v;
}

}  // namespace

ResultRows parse_result_txt(std::string_view text, const std::string& name) {
  ResultRows rows;
  for_each_line(text, name, [&](std::string_view line, size_t line_no) {
    check_line_bytes(line, name, line_no);
    if (line.empty()) fail("{}:{}: empty line (expected `heading range`)", name, line_no);
    if (skip_blanks(line, 0) == line.size()) fail("{}:{}: blank line (expected `heading range`)", name, line_no);
    if (is_blank(line[0])) fail("{}:{}: blank before the first number", name, line_no);
    if (line[0] == ',') fail("{}:{}: missing first field (the line starts with a comma)", name, line_no);

    size_t end1 = token_end(line, 0);
    double heading = parse_field(line.substr(0, end1), 1, name, line_no);
    size_t pos = skip_blanks(line, end1);
    if (pos == line.size()) fail("{}:{}: missing second field (one number on the line)", name, line_no);
    if (line[pos] == ',') {
      pos = skip_blanks(line, pos + 1);
      if (pos == line.size()) fail("{}:{}: empty second field after the comma", name, line_no);
      if (line[pos] == ',') fail("{}:{}: more than one comma (empty field between them)", name, line_no);
    }
    size_t end2 = token_end(line, pos);
    double range = parse_field(line.substr(pos, end2 - pos), 2, name, line_no);
    if (end2 != line.size()) {
      size_t rest = skip_blanks(line, end2);
      if (rest == line.size()) fail("{}:{}: blank after the second number", name, line_no);
      fail("{}:{}: a third field {} (expected exactly two numbers)", name, line_no,
           quote_for_message(line.substr(rest)));
    }
    rows.heading.push_back(heading);
    rows.range.push_back(range);
  });
  return rows;
}

ResultRows read_result_txt(const std::filesystem::path& path) {
  return parse_result_txt(read_file(path), path.string());
}

std::string format_result_line(double heading, double range) {
  if (!std::isfinite(heading) || !std::isfinite(range)) fail("result row ({}, {}) is not finite", heading, range);
  std::string s = format_fixed6(heading);
  s += ' ';
  s += format_fixed6(range);
  s += '\n';
  return s;
}

void write_result_txt(const std::filesystem::path& path, const std::vector<double>& headings,
                      const std::vector<double>& ranges) {
  if (headings.size() != ranges.size())
    fail("{}: {} headings but {} ranges", path.string(), headings.size(), ranges.size());
  std::string out;
  out.reserve(headings.size() * 22);
  for (size_t i = 0; i < headings.size(); ++i) {
    if (!std::isfinite(headings[i]) || !std::isfinite(ranges[i]))
      fail("{}: row {} (pair index {}) is not finite: heading {}, range {}", path.string(), i + 1, i, headings[i],
           ranges[i]);
    out += format_result_line(headings[i], ranges[i]);
  }
  write_file_atomic(path, out);
}

}  // namespace airalign::eval
