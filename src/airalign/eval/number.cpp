#include "airalign/eval/number.h"

#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <cstdint>
#include <system_error>

namespace airalign::eval {

namespace {

bool is_digit(char c) {
  return c >= '0' && c <= '9';
}

char lower(char c) {
  return (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c;
}

bool starts_with_word(std::string_view s, std::string_view word) {
  if (s.size() < word.size()) return false;
  for (size_t i = 0; i < word.size(); ++i)
    if (lower(s[i]) != word[i]) return false;
  return true;
}

}  // namespace

std::string quote_for_message(std::string_view text, size_t max_chars) {
  std::string out = "\"";
  size_t n = 0;
  for (char ch : text) {
    if (n++ == max_chars) {
      out += "...";
      break;
    }
    auto c = static_cast<unsigned char>(ch);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += ch;
    } else if (c >= 0x20 && c < 0x7f) {
      out += ch;
    } else {
      out += fmt::format("\\x{:02X}", c);
    }
  }
  return out + "\"";
}

std::string parse_decimal(std::string_view s, double& value) {
  const size_t n = s.size();
  if (n == 0) return "empty number";
  size_t i = 0;
  bool negative = false;
  if (s[0] == '+' || s[0] == '-') {
    negative = s[0] == '-';
    ++i;
  }
  if (starts_with_word(s.substr(i), "nan")) return fmt::format("NaN is not allowed: {}", quote_for_message(s));
  if (starts_with_word(s.substr(i), "inf")) return fmt::format("infinity is not allowed: {}", quote_for_message(s));

  // Mantissa; remember where its first significant digit sits for the underflow/overflow decision below.
  size_t int_begin = i;
  while (i < n && is_digit(s[i])) ++i;
  size_t int_digits = i - int_begin;
  size_t frac_begin = i, frac_digits = 0;
  if (i < n && s[i] == '.') {
    frac_begin = ++i;
    while (i < n && is_digit(s[i])) ++i;
    frac_digits = i - frac_begin;
  }
  if (int_digits + frac_digits == 0) return fmt::format("not a number: {}", quote_for_message(s));
  int64_t exponent = 0;
  if (i < n && (s[i] == 'e' || s[i] == 'E')) {
    size_t j = i + 1;
    bool exp_negative = false;
    if (j < n && (s[j] == '+' || s[j] == '-')) exp_negative = s[j++] == '-';
    size_t exp_begin = j;
    while (j < n && is_digit(s[j])) {
      if (exponent < 1000000000) exponent = exponent * 10 + (s[j] - '0');  // saturates; only its sign matters then
      ++j;
    }
    if (j == exp_begin)
      return fmt::format("incomplete exponent in {} (expected digits after {})", quote_for_message(s),
                         quote_for_message(s.substr(0, j)));
    if (exp_negative) exponent = -exponent;
    i = j;
  }
  if (i != n)
    return fmt::format("trailing characters {} after the number {}", quote_for_message(s.substr(i)),
                       quote_for_message(s.substr(0, i)));

  // from_chars is locale-independent and correctly rounded; it does not take a leading '+'.
  const char* begin = s.data() + (s[0] == '+' ? 1 : 0);
  double v = 0;
  auto r = std::from_chars(begin, s.data() + n, v, std::chars_format::general);
  if (r.ec == std::errc::result_out_of_range) {
    // Decimal exponent of the first significant digit: negative means the value is tiny (underflow), otherwise
    // it is huge (overflow). A mantissa of all zeros never lands here.
    int64_t lead = 0;
    size_t k = int_begin;
    while (k < int_begin + int_digits && s[k] == '0') ++k;
    if (k < int_begin + int_digits) {
      lead = static_cast<int64_t>(int_begin + int_digits - k) - 1;
    } else {
      size_t z = 0;
      while (z < frac_digits && s[frac_begin + z] == '0') ++z;
      lead = -static_cast<int64_t>(z) - 1;
    }
    if (lead + exponent < 0) {
      value = negative ? -0.0 : 0.0;
      return {};
    }
    return fmt::format("{} overflows a double", quote_for_message(s));
  }
  if (r.ec != std::errc() || r.ptr != s.data() + n) return fmt::format("not a number: {}", quote_for_message(s));
  if (!std::isfinite(v)) return fmt::format("{} overflows a double", quote_for_message(s));
  value = v;
  return {};
}

std::string format_fixed6(double value) {
  std::string s = fmt::format("{:.6f}", value);  // fmt never uses the locale without the 'L' flag
  if (s == "-0.000000") s.erase(0, 1);
  return s;
}

}  // namespace airalign::eval
