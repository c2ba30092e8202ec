// result.txt grammar (eval/result_txt.h): one test per accepted form and per rejection, each rejection
// with its own message naming the file and the 1-based line.
#include "airalign/eval/result_txt.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <regex>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "test_util.h"

namespace airalign::eval {
namespace {

ResultRows parse_result(const std::string& text) {
  return parse_result_txt(text, "r.txt");
}

void expect_result_rows(const std::string& text, std::vector<double> heading, std::vector<double> range) {
  SCOPED_TRACE(text);
  ResultRows r = parse_result(text);
  ASSERT_EQ(r.size(), heading.size());
  for (size_t i = 0; i < heading.size(); ++i) {
    EXPECT_EQ(r.heading[i], heading[i]) << "row " << i;
    EXPECT_EQ(r.range[i], range[i]) << "row " << i;
  }
}

// The error message must start with "r.txt:<line>:" and contain `what`.
void expect_result_error(const std::string& text, size_t line, const std::string& what) {
  SCOPED_TRACE(test::shell_quote(text));
  test::expect_error([&] { parse_result(text); }, "r.txt:" + std::to_string(line) + ":", {what});
}

// ---- accepted forms ----------------------------------------------------------------------------------------------

TEST(ResultTxtAccept, SpaceSeparated) {
  expect_result_rows("1 2\n", {1}, {2});
}
TEST(ResultTxtAccept, TabSeparated) {
  expect_result_rows("1\t2\n", {1}, {2});
}
TEST(ResultTxtAccept, SeveralBlanks) {
  expect_result_rows("1  \t 2\n", {1}, {2});
}
TEST(ResultTxtAccept, Comma) {
  expect_result_rows("1,2\n", {1}, {2});
}
TEST(ResultTxtAccept, CommaThenBlank) {
  expect_result_rows("120.0, 35.5\n", {120}, {35.5});
}  // docs/pairuav.md §7
TEST(ResultTxtAccept, BlankThenComma) {
  expect_result_rows("1 ,2\n", {1}, {2});
}
TEST(ResultTxtAccept, BlanksAroundComma) {
  expect_result_rows("1 \t, \t2\n", {1}, {2});
}
TEST(ResultTxtAccept, NoFinalNewline) {
  expect_result_rows("1 2\n3 4", {1, 3}, {2, 4});
}
TEST(ResultTxtAccept, Crlf) {
  expect_result_rows("1 2\r\n3 4\r\n", {1, 3}, {2, 4});
}
TEST(ResultTxtAccept, CrlfWithoutFinalNewline) {
  expect_result_rows("1 2\r\n3 4", {1, 3}, {2, 4});
}
TEST(ResultTxtAccept, MixedLineEnds) {
  expect_result_rows("1 2\r\n3 4\n5 6\r\n", {1, 3, 5}, {2, 4, 6});
}
TEST(ResultTxtAccept, Signs) {
  expect_result_rows("-1.5 -2\n+1.5 +2\n", {-1.5, 1.5}, {-2, 2});
}
TEST(ResultTxtAccept, LeadingAndTrailingDot) {
  expect_result_rows(".5 5.\n-.25 -3.\n", {0.5, -0.25}, {5, -3});
}
TEST(ResultTxtAccept, Exponents) {
  expect_result_rows("1e3 -2.5E-2\n1E+2 .5e1\n", {1000, 100}, {-0.025, 5});
}
TEST(ResultTxtAccept, LeadingZeros) {
  expect_result_rows("007.50 -000\n", {7.5}, {0});
}
TEST(ResultTxtAccept, SixDecimals) {
  expect_result_rows("-143.999999 -72.000000\n0.000000 0.000000\n", {-143.999999, 0}, {-72, 0});
}
TEST(ResultTxtAccept, CorrectlyRounded) {
  // The decimal expansion of the double 0.1 and a long tail both read back as exactly 0.1.
  expect_result_rows("0.1000000000000000055511151231257827 0.10000000000000000000001\n", {0.1}, {0.1});
  expect_result_rows("-2.842170943040401e-14 139.99999999999997\n", {-2.842170943040401e-14}, {139.99999999999997});
}
TEST(ResultTxtAccept, LargestDouble) {
  expect_result_rows("1.7976931348623157e308 -1e308\n", {1.7976931348623157e308}, {-1e308});
}
TEST(ResultTxtAccept, SubnormalAndUnderflow) {
  ResultRows r = parse_result("4e-320 1e-400\n-1e-400 0.0001e-330\n");
  EXPECT_EQ(r.heading[0], 4e-320);  // subnormal, kept
  EXPECT_EQ(r.range[0], 0.0);       // below the smallest subnormal: 0, like Python's float()
  EXPECT_EQ(r.heading[1], 0.0);
  EXPECT_TRUE(std::signbit(r.heading[1]));
  EXPECT_EQ(r.range[1], 0.0);
}
TEST(ResultTxtAccept, EmptyFileIsZeroRows) {
  EXPECT_EQ(parse_result("").size(), 0u);
}

// ---- rejections --------------------------------------------------------------------------------------------------

TEST(ResultTxtReject, EmptyLineInside) {
  expect_result_error("1 2\n\n3 4\n", 2, "empty line");
}
TEST(ResultTxtReject, EmptyLineAtEnd) {
  expect_result_error("1 2\n\n", 2, "empty line");
}
TEST(ResultTxtReject, EmptyCrlfLine) {
  expect_result_error("1 2\r\n\r\n", 2, "empty line");
}
TEST(ResultTxtReject, OnlyANewline) {
  expect_result_error("\n", 1, "empty line");
}
TEST(ResultTxtReject, BlankLine) {
  expect_result_error("1 2\n \t \n", 2, "blank line");
}
TEST(ResultTxtReject, LeadingBlank) {
  expect_result_error(" 1 2\n", 1, "blank before the first number");
}
TEST(ResultTxtReject, TrailingBlank) {
  expect_result_error("1 2\n3 4 \n", 2, "blank after the second number");
}
TEST(ResultTxtReject, MissingSecondField) {
  expect_result_error("1 2\n3\n", 2, "missing second field");
}
TEST(ResultTxtReject, TruncatedLastLine) {
  expect_result_error("1 2\n3", 2, "missing second field");
}
TEST(ResultTxtReject, MissingFirstField) {
  expect_result_error(",2\n", 1, "missing first field");
}
TEST(ResultTxtReject, EmptyFieldAfterComma) {
  expect_result_error("1,\n", 1, "empty second field after the comma");
}
TEST(ResultTxtReject, EmptyFieldAfterCommaAndBlank) {
  expect_result_error("1, \n", 1, "empty second field after the comma");
}
TEST(ResultTxtReject, TwoCommas) {
  expect_result_error("1,,2\n", 1, "more than one comma");
}
TEST(ResultTxtReject, TwoCommasWithBlanks) {
  expect_result_error("1 , , 2\n", 1, "more than one comma");
}
TEST(ResultTxtReject, ThirdFieldBlank) {
  expect_result_error("1 2 3\n", 1, "a third field \"3\"");
}
TEST(ResultTxtReject, ThirdFieldComma) {
  expect_result_error("1,2,3\n", 1, "a third field \",3\"");
}
TEST(ResultTxtReject, TrailingCharacters) {
  expect_result_error("12.5x 3\n", 1, "field 1: trailing characters \"x\" after the number \"12.5\"");
}
TEST(ResultTxtReject, TrailingCharactersSecondField) {
  expect_result_error("1 2\n3 12.5x\n", 2, "field 2: trailing characters \"x\" after the number \"12.5\"");
}
TEST(ResultTxtReject, SecondDot) {
  expect_result_error("1.2.3 4\n", 1, "trailing characters \".3\" after the number \"1.2\"");
}
TEST(ResultTxtReject, Hex) {
  expect_result_error("0x10 4\n", 1, "trailing characters \"x10\" after the number \"0\"");
}
TEST(ResultTxtReject, DigitSeparator) {
  expect_result_error("1_000 4\n", 1, "trailing characters \"_000\"");
}
TEST(ResultTxtReject, NotANumber) {
  expect_result_error("abc 4\n", 1, "field 1: not a number: \"abc\"");
}
TEST(ResultTxtReject, SignOnly) {
  expect_result_error("1 -\n", 1, "field 2: not a number: \"-\"");
}
TEST(ResultTxtReject, DoubleSign) {
  expect_result_error("+-1 4\n", 1, "not a number: \"+-1\"");
}
TEST(ResultTxtReject, DotOnly) {
  expect_result_error(". 4\n", 1, "not a number: \".\"");
}
TEST(ResultTxtReject, IncompleteExponent) {
  expect_result_error("1e 4\n", 1, "incomplete exponent in \"1e\"");
}
TEST(ResultTxtReject, IncompleteSignedExponent) {
  expect_result_error("1 1e+\n", 1, "incomplete exponent in \"1e+\"");
}
TEST(ResultTxtReject, NaN) {
  expect_result_error("nan 4\n", 1, "NaN is not allowed");
}
TEST(ResultTxtReject, NaNUpperSigned) {
  expect_result_error("1 2\n4 -NaN\n", 2, "NaN is not allowed");
}
TEST(ResultTxtReject, Inf) {
  expect_result_error("inf 4\n", 1, "infinity is not allowed");
}
TEST(ResultTxtReject, Infinity) {
  expect_result_error("1 -Infinity\n", 1, "infinity is not allowed");
}
TEST(ResultTxtReject, Overflow) {
  expect_result_error("1e309 4\n", 1, "\"1e309\" overflows a double");
}
TEST(ResultTxtReject, NegativeOverflow) {
  expect_result_error("1 -2e400\n", 1, "\"-2e400\" overflows a double");
}
TEST(ResultTxtReject, OverflowLongMantissa) {
  expect_result_error("1 " + std::string(400, '9') + "\n", 1, "overflows a double");
}
TEST(ResultTxtReject, NulByte) {
  expect_result_error(std::string("1 2\n3\0 4\n", 9), 2, "2:2: NUL byte");
}
TEST(ResultTxtReject, NulByteAfterRows) {
  expect_result_error(std::string("1 2\n3 4\n\0", 9), 3, "3:1: NUL byte");
}
TEST(ResultTxtReject, ControlCharacter) {
  expect_result_error("1 2\x01\n", 1, "1:4: invalid character (byte 0x01)");
}
TEST(ResultTxtReject, NonAscii) {
  expect_result_error("1 2\n3 4\xC2\xB5\n", 2, "2:4: invalid character (byte 0xC2)");
}
TEST(ResultTxtReject, ByteOrderMark) {
  expect_result_error(
      "\xEF\xBB\xBF"
      "1 2\n",
      1, "byte-order mark");
}
TEST(ResultTxtReject, LoneCarriageReturn) {
  expect_result_error("1\r2\n", 1, "1:2: carriage return");
}
TEST(ResultTxtReject, CarriageReturnAtEndWithoutNewline) {
  expect_result_error("1 2\r", 1, "1:4: carriage return");
}
TEST(ResultTxtReject, VerticalTab) {
  expect_result_error("1\v2\n", 1, "invalid character (byte 0x0B)");
}

TEST(ResultTxtReject, FileErrorsNameThePath) {
  test::TempDir dir;
  std::string path = dir.str("pred.txt");
  write_file_atomic(path, "1 2\n3 4\n5 12.5x\n");
  try {
    read_result_txt(path);
    FAIL() << "accepted";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(path + ":3: field 2: trailing characters", 0), 0u) << e.what();
  }
  EXPECT_THROW(read_result_txt(dir.str("missing.txt")), Error);
}

TEST(ResultTxtGrammar, RandomLinesAgreeWithARegexAndStrtod) {
  // An independent statement of the grammar (a regex) and of the values (glibc's strtod in the C locale, which
  // the tests never change): for random short lines over the characters that matter, the reader must accept
  // exactly the lines the regex matches (minus overflows) and give strtod's values.
  const std::string num = R"([+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?)";
  const std::regex line_re("(" + num + ")(?:[ \t]+|[ \t]*,[ \t]*)(" + num + ")");
  const std::string alphabet = "0123456789012345+-..eE  ,\tx9";
  std::mt19937 rng(42);
  size_t accepted = 0;
  for (int iter = 0; iter < 100000; ++iter) {
    std::string line;
    size_t len = 1 + rng() % 12;
    for (size_t k = 0; k < len; ++k) line += alphabet[rng() % alphabet.size()];
    if (rng() % 20 == 0) line += "e999";
    std::smatch m;
    bool matches = std::regex_match(line, m, line_re);
    double a = 0, b = 0;
    bool overflow = false;
    if (matches) {
      a = std::strtod(m[1].str().c_str(), nullptr);
      b = std::strtod(m[5].str().c_str(), nullptr);
      overflow = std::isinf(a) || std::isinf(b);
    }
    try {
      ResultRows r = parse_result(line + "\n");
      ASSERT_TRUE(matches && !overflow) << "accepted " << test::shell_quote(line);
      ASSERT_EQ(r.size(), 1u);
      ASSERT_EQ(r.heading[0], a) << line;
      ASSERT_EQ(r.range[0], b) << line;
      ++accepted;
    } catch (const Error& e) {
      ASSERT_FALSE(matches && !overflow) << "rejected " << test::shell_quote(line) << ": " << e.what();
      ASSERT_EQ(std::string(e.what()).rfind("r.txt:1:", 0), 0u) << e.what();
    }
  }
  EXPECT_GT(accepted, 1000u);  // the generator does reach the accepted side
}

// ---- writer ------------------------------------------------------------------------------------------------------

TEST(ResultTxtWrite, FormatByHand) {
  EXPECT_EQ(format_result_line(0, 0), "0.000000 0.000000\n");
  EXPECT_EQ(format_result_line(123.25, -45.5), "123.250000 -45.500000\n");
  EXPECT_EQ(format_result_line(-179.9999996, 1e-7), "-180.000000 0.000000\n");
  // A value that prints as -0.000000 is written as 0.000000 (negative zero and tiny negatives alike).
  EXPECT_EQ(format_result_line(-0.0, -1e-7), "0.000000 0.000000\n");
  EXPECT_EQ(format_result_line(-2.842170943040401e-14, -0.0000004), "0.000000 0.000000\n");
  // The double nearest -5e-7 is -4.99999999999999977e-07: it rounds to zero too. -6e-7 does not.
  EXPECT_EQ(format_result_line(-0.0000005, 0), "0.000000 0.000000\n");
  EXPECT_EQ(format_result_line(-0.0000006, 0), "-0.000001 0.000000\n");
  EXPECT_THROW(format_result_line(NAN, 0), Error);
  EXPECT_THROW(format_result_line(0, INFINITY), Error);
}

TEST(ResultTxtWrite, AgreesWithPrintfInTheCLocale) {
  // %.6f rounds the exact binary value; fmt must agree with glibc's printf (an independent implementation),
  // including exact ties such as 1/128 = 0.0078125 (half-even: 0.007812).
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-400, 400);
  std::vector<double> values{1.0 / 128, -1.0 / 128, 0.5, 2.5e-7, 1e15 + 0.5, 359.9999995, -132.0000005};
  for (int i = 0; i < 200000; ++i) values.push_back(u(rng));
  for (int i = 0; i < 20000; ++i) values.push_back(std::round(u(rng) * 128) / 128);  // many exact ties
  for (double v : values) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.6f 1.000000\n", v);
    std::string expected = buf;
    if (expected.rfind("-0.000000 ", 0) == 0) expected.erase(0, 1);
    ASSERT_EQ(format_result_line(v, 1), expected) << v;
  }
}

TEST(ResultTxtWrite, WritesAtomicallyAndReadsBack) {
  test::TempDir dir;
  std::string path = dir.str("result.txt");
  std::vector<double> h{0, -143.9999999999, 180, -180, 12.3456789}, r{0, -72, 132, -132, -0.5};
  write_result_txt(path, h, r);
  EXPECT_EQ(read_file(path),
            "0.000000 0.000000\n-144.000000 -72.000000\n180.000000 132.000000\n-180.000000 -132.000000\n"
            "12.345679 -0.500000\n");
  ResultRows back = read_result_txt(path);
  ASSERT_EQ(back.size(), h.size());
  for (size_t i = 0; i < h.size(); ++i) {
    EXPECT_NEAR(back.heading[i], h[i], 5e-7);
    EXPECT_NEAR(back.range[i], r[i], 5e-7);
  }
  // Only the file itself: no temp file left behind.
  EXPECT_EQ(test::count_files(dir.path()), 1u);
}

TEST(ResultTxtWrite, RefusesNonFiniteAndLeavesNoFile) {
  test::TempDir dir;
  std::string path = dir.str("result.txt");
  try {
    write_result_txt(path, {1, 2, NAN}, {1, 2, 3});
    FAIL() << "wrote NaN";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("pair index 2"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_THROW(write_result_txt(path, {1}, {INFINITY}), Error);
  EXPECT_THROW(write_result_txt(path, {1, 2}, {1}), Error);
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
  // An existing file is untouched by a failed write.
  write_result_txt(path, {1}, {2});
  EXPECT_THROW(write_result_txt(path, {5, NAN}, {6, 7}), Error);
  EXPECT_EQ(read_file(path), "1.000000 2.000000\n");
}

}  // namespace
}  // namespace airalign::eval
