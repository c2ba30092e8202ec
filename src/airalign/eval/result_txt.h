// result.txt: the challenge's submission table (docs/pairuav.md §7), one `heading range` row per pair in the official
// order (docs/pairuav.md §5). Also the format of the truth files `airalign eval` reads.
//
// Grammar, enforced strictly (numbers as in eval/number.h):
//   file := (line '\n')* line?      -- the final newline is optional; a line may end in "\r\n" instead of "\n"
//   line := number sep number
//   sep  := blank+ | blank* ',' blank*            -- blank = space or tab; at most one comma
// Rejected, each with its own message "<file>:<line>: ...": an empty line, a blank line, a blank before the first
// number or after the second, a missing or empty field, a third field, more than one comma, trailing characters
// after a number ("12.5x"), NaN, inf, a value that overflows a double, a NUL byte anywhere, any other control or
// non-ASCII byte (including a UTF-8 byte-order mark), and a '\r' that does not end a line. An empty file is read
// as zero rows (a consumer that needs rows, like `airalign eval`, says so). The whole file is read and checked
// before anything is returned.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace airalign::eval {

struct ResultRows {
  std::vector<double> heading;  // degrees, as written (no wrapping)
  std::vector<double> range;    // metres, signed
  size_t size() const { return heading.size(); }
};

ResultRows read_result_txt(const std::filesystem::path& path);
// `name` is the file name used in error messages.
ResultRows parse_result_txt(std::string_view text, const std::string& name);

// One row as written: "%.6f %.6f\n" (locale-independent), with a value that prints as "-0.000000" written as
// "0.000000" (the same number; keeps self-pair rows exactly "0.000000 0.000000"). Fails on a non-finite value.
std::string format_result_line(double heading, double range);

// Writes all rows atomically (temp file + rename: an error leaves no partial file). Fails, naming the row
// (0-based pair index), on a non-finite value or when the two vectors differ in length.
void write_result_txt(const std::filesystem::path& path, const std::vector<double>& headings,
                      const std::vector<double>& ranges);

}  // namespace airalign::eval
