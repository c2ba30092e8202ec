// predictions.csv: strict reader, atomic round-trip writer (eval/predictions_csv.h).
#include "airalign/eval/predictions_csv.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "test_util.h"

namespace airalign::eval {
namespace {

const std::string kCsvHeader = "pair_index,heading,range,heading_spread_deg,range_std\n";

Predictions parse_csv(const std::string& text) {
  return parse_predictions_csv(text, "p.csv");
}

void expect_csv_error(const std::string& text, size_t line, const std::string& what) {
  SCOPED_TRACE(text);
  test::expect_error([&] { parse_csv(text); }, "p.csv:" + std::to_string(line) + ":", {what});
}

TEST(PredictionsCsv, ReadsRows) {
  auto p = parse_csv(kCsvHeader + "0,12.5,-3,0.25,0.1\n2,-180,132,0,0\n1,1e-3,.5,1.5e1,2\n");
  ASSERT_EQ(p.rows.size(), 3u);
  EXPECT_EQ(p.rows[0].pair_index, 0);
  EXPECT_EQ(p.rows[0].heading, 12.5);
  EXPECT_EQ(p.rows[0].range, -3.0);
  EXPECT_EQ(p.rows[0].heading_spread_deg, 0.25);
  EXPECT_EQ(p.rows[0].range_std, 0.1);
  EXPECT_EQ(p.rows[1].pair_index, 2);  // file order is kept; any order is allowed
  EXPECT_EQ(p.rows[1].heading, -180.0);
  EXPECT_EQ(p.rows[2].heading, 0.001);
  EXPECT_EQ(p.rows[2].range, 0.5);
  EXPECT_EQ(p.rows[2].heading_spread_deg, 15.0);
  EXPECT_TRUE(p.extra_columns.empty());
}

TEST(PredictionsCsv, CrlfAndNoFinalNewline) {
  auto p = parse_csv("pair_index,heading,range,heading_spread_deg,range_std\r\n0,1,2,3,4\r\n1,5,6,7,8");
  ASSERT_EQ(p.rows.size(), 2u);
  EXPECT_EQ(p.rows[1].range_std, 8.0);
}

TEST(PredictionsCsv, HeaderOnlyIsZeroRows) {
  EXPECT_TRUE(parse_csv(kCsvHeader).rows.empty());
}

TEST(PredictionsCsv, NamedExtraColumnsAreTolerated) {
  auto p = parse_csv("pair_index,heading,range,heading_spread_deg,range_std,scene,model.count\n0,1,2,3,4,0839,5\n");
  ASSERT_EQ(p.rows.size(), 1u);
  EXPECT_EQ(p.extra_columns, (std::vector<std::string>{"scene", "model.count"}));
  // The extra fields must be there.
  expect_csv_error("pair_index,heading,range,heading_spread_deg,range_std,scene\n0,1,2,3,4\n", 2,
                   "5 fields, the header has 6 columns");
}

TEST(PredictionsCsv, Detection) {
  EXPECT_TRUE(looks_like_predictions_csv(kCsvHeader));
  EXPECT_TRUE(looks_like_predictions_csv("pair_index,foo\r\n"));
  EXPECT_TRUE(looks_like_predictions_csv("pair_index"));
  EXPECT_FALSE(looks_like_predictions_csv("1 2\n"));
  EXPECT_FALSE(looks_like_predictions_csv("pair_indexes,a\n"));
  EXPECT_FALSE(looks_like_predictions_csv(""));
}

TEST(PredictionsCsvReject, EmptyFile) {
  try {
    parse_csv("");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("p.csv: empty file"), std::string::npos) << e.what();
  }
}
TEST(PredictionsCsvReject, WrongHeaderOrder) {
  expect_csv_error("pair_index,range,heading,heading_spread_deg,range_std\n", 1, "header must start with");
}
TEST(PredictionsCsvReject, ShortHeader) {
  expect_csv_error("pair_index,heading,range\n0,1,2\n", 1, "header must start with");
}
TEST(PredictionsCsvReject, BlanksInHeader) {
  expect_csv_error("pair_index, heading,range,heading_spread_deg,range_std\n", 1, "header must start with");
}
TEST(PredictionsCsvReject, UnnamedExtraColumn) {
  expect_csv_error("pair_index,heading,range,heading_spread_deg,range_std,\n0,1,2,3,4,\n", 1,
                   "extra column 6 needs a name");
}
TEST(PredictionsCsvReject, DuplicateColumn) {
  expect_csv_error("pair_index,heading,range,heading_spread_deg,range_std,heading\n", 1, "\"heading\" appears twice");
}
TEST(PredictionsCsvReject, TooManyFields) {
  expect_csv_error(kCsvHeader + "0,1,2,3,4,5\n", 2, "6 fields, the header has 5");
}
TEST(PredictionsCsvReject, TooFewFields) {
  expect_csv_error(kCsvHeader + "0,1,2,3,4\n1,1,2,3\n", 3, "4 fields");
}
TEST(PredictionsCsvReject, EmptyLine) {
  expect_csv_error(kCsvHeader + "0,1,2,3,4\n\n", 3, "empty line");
}
TEST(PredictionsCsvReject, BlankLine) {
  expect_csv_error(kCsvHeader + "  \n", 2, "blank line");
}
TEST(PredictionsCsvReject, NegativeIndex) {
  expect_csv_error(kCsvHeader + "-1,1,2,3,4\n", 2, "not a non-negative integer");
}
TEST(PredictionsCsvReject, FractionalIndex) {
  expect_csv_error(kCsvHeader + "1.0,1,2,3,4\n", 2, "not a non-negative integer");
}
TEST(PredictionsCsvReject, EmptyIndex) {
  expect_csv_error(kCsvHeader + ",1,2,3,4\n", 2, "empty pair_index");
}
TEST(PredictionsCsvReject, HugeIndex) {
  expect_csv_error(kCsvHeader + "99999999999999999999,1,2,3,4\n", 2, "too large");
}
TEST(PredictionsCsvReject, DuplicateIndex) {
  expect_csv_error(kCsvHeader + "0,1,2,3,4\n1,1,2,3,4\n0,1,2,3,4\n", 4, "pair_index 0 repeated (first on line 2)");
}
TEST(PredictionsCsvReject, TrailingCharacters) {
  expect_csv_error(kCsvHeader + "0,12.5x,2,3,4\n", 2, "column heading: trailing characters \"x\"");
}
TEST(PredictionsCsvReject, NaN) {
  expect_csv_error(kCsvHeader + "0,1,nan,3,4\n", 2, "column range: NaN is not allowed");
}
TEST(PredictionsCsvReject, Inf) {
  expect_csv_error(kCsvHeader + "0,1,2,inf,4\n", 2, "column heading_spread_deg: infinity");
}
TEST(PredictionsCsvReject, Overflow) {
  expect_csv_error(kCsvHeader + "0,1,2,3,1e999\n", 2, "column range_std: \"1e999\" overflows");
}
TEST(PredictionsCsvReject, EmptyNumber) {
  expect_csv_error(kCsvHeader + "0,,2,3,4\n", 2, "column heading: empty number");
}
TEST(PredictionsCsvReject, BlankAroundNumber) {
  expect_csv_error(kCsvHeader + "0, 1,2,3,4\n", 2, "column heading: not a number");
}
TEST(PredictionsCsvReject, NegativeSpread) {
  expect_csv_error(kCsvHeader + "0,1,2,-3,4\n", 2, "negative spread");
}
TEST(PredictionsCsvReject, Nul) {
  expect_csv_error(kCsvHeader + std::string("0,1,2\0,3,4\n", 11), 2, "2:6: NUL byte");
}
TEST(PredictionsCsvReject, NonAscii) {
  expect_csv_error(kCsvHeader + "0,1,2,3,4\xC3\xA9\n", 2, "invalid character (byte 0xC3)");
}

TEST(PredictionsCsvWrite, RoundTripIsExact) {
  test::TempDir dir;
  std::string path = dir.str("predictions.csv");
  std::vector<PredictionRow> rows{{0, 0.1, -1e-7, 0, 0},
                                  {1, -2.842170943040401e-14, 132, 1e20, 5e-324},
                                  {2, 139.99999999999997, -0.0, 0.30000000000000004, 2.5},
                                  {7, -180, 1.7976931348623157e308, 3.0, 1.0 / 3}};
  write_predictions_csv(path, rows);
  std::string text = read_file(path);
  EXPECT_EQ(text.rfind(kCsvHeader, 0), 0u);
  auto p = read_predictions_csv(path);
  ASSERT_EQ(p.rows.size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    EXPECT_EQ(p.rows[i].pair_index, rows[i].pair_index);
    // Bitwise equal (so -0.0 stays -0.0).
    EXPECT_EQ(std::memcmp(&p.rows[i].heading, &rows[i].heading, sizeof(double)), 0) << i;
    EXPECT_EQ(std::memcmp(&p.rows[i].range, &rows[i].range, sizeof(double)), 0) << i;
    EXPECT_EQ(p.rows[i].heading_spread_deg, rows[i].heading_spread_deg) << i;
    EXPECT_EQ(p.rows[i].range_std, rows[i].range_std) << i;
  }
  // The plain form of a simple row, as a reader in another language sees it.
  EXPECT_NE(text.find("\n0,0.1,-1e-07,0,0\n"), std::string::npos) << text;
}

TEST(PredictionsCsvWrite, RefusesBadRowsAndLeavesNoFile) {
  test::TempDir dir;
  std::string path = dir.str("predictions.csv");
  EXPECT_THROW(write_predictions_csv(path, {{0, NAN, 1, 0, 0}}), Error);
  EXPECT_THROW(write_predictions_csv(path, {{0, 1, 1, -1, 0}}), Error);
  EXPECT_THROW(write_predictions_csv(path, {{0, 1, 1, 0, INFINITY}}), Error);
  EXPECT_THROW(write_predictions_csv(path, {{-3, 1, 1, 0, 0}}), Error);
  EXPECT_THROW(write_predictions_csv(path, {{4, 1, 1, 0, 0}, {4, 2, 2, 0, 0}}), Error);
  EXPECT_TRUE(std::filesystem::is_empty(dir.path()));
}

}  // namespace
}  // namespace airalign::eval
