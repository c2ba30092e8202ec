// The one decimal-number grammar of airalign's text outputs (result.txt, predictions.csv), parsed without locale.
//
// A "decimal number" (docs/pairuav.md §7 says only "two numbers"; this is the grammar airalign accepts and writes):
//   number   := sign? mantissa exponent?
//   sign     := '+' | '-'
//   mantissa := digits ('.' digits?)? | '.' digits          -- so "5", "5.", "5.25" and ".5" are accepted
//   exponent := ('e' | 'E') sign? digits                   -- "1e3", "1E-3", "1e+3"; "1e" and "1e+" are not
// Nothing else: no blanks inside, no hex ("0x1p3"), no "nan"/"inf"/"infinity" (any case or sign), no digit
// separators. A value beyond the double range ("1e309") is an overflow error; a value below the smallest
// subnormal ("1e-400") becomes ±0, as Python's float() and strtod() make it (a scorer reading it sees 0).
#pragma once

#include <string>
#include <string_view>

namespace airalign::eval {

// Parses all of `text` as one number. Returns "" and sets `value` on success; otherwise a one-line problem
// description (the caller adds the file, line and field) and leaves `value` unchanged.
std::string parse_decimal(std::string_view text, double& value);

// "%.6f" of a finite value, locale-independent, with "-0.000000" written as "0.000000" (a value that rounds to
// zero is zero; self-pairs must read exactly "0.000000", docs/pairuav.md §7).
std::string format_fixed6(double value);

// Quotes a piece of an input line for an error message: printable ASCII as is, other bytes as \xNN.
std::string quote_for_message(std::string_view text, size_t max_chars = 40);

}  // namespace airalign::eval
