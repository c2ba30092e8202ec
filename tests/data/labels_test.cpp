// The closed form of the labels (docs/pairuav.md §3.2) and strict label-file parsing (docs/pairuav.md §3.1).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>

#include "airalign/common/error.h"
#include "airalign/data/labels.h"
#include "test_util.h"

namespace airalign::data {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

// ---- closed form ----------------------------------------------------------------------------------------------

TEST(ClosedForm, StepsFromTheSpec) {
  EXPECT_EQ(trajectory_step(1), 0);
  EXPECT_EQ(trajectory_step(2), 4);
  EXPECT_EQ(trajectory_step(3), 9);
  EXPECT_EQ(trajectory_step(54), 264);  // docs/pairuav.md §3.2: {0, 4, 9, 14, ..., 264}
  EXPECT_THROW(trajectory_step(0), Error);
}

// The four pairs docs/pairuav.md §3.2 checked by hand against real labels.
TEST(ClosedForm, SpecExamples) {
  struct Case {
    int a, b;
    double heading, range;
  } cases[] = {{20, 14, -120, 15}, {1, 30, -144, -72}, {13, 1, 124, 29.5}, {2, 1, -16, 2}};
  for (const auto& c : cases) {
    int64_t d = frame_offset(c.a, c.b);
    EXPECT_NEAR(closed_form_heading(d), c.heading, 1e-12) << c.a << "_" << c.b;
    EXPECT_NEAR(closed_form_range(d), c.range, 1e-12) << c.a << "_" << c.b;
  }
  EXPECT_EQ(frame_offset(20, 14), -30);
}

TEST(ClosedForm, HalfTurnIsMinus180AndComparesCircularly) {
  // |4D| = 180: the closed form gives +180 (headings in (-180, 180]); real labels also carry -180, the same heading.
  EXPECT_EQ(closed_form_heading(45), 180.0);
  EXPECT_EQ(closed_form_heading(-45), 180.0);
  EXPECT_EQ(closed_form_heading(-44), -176.0);
  EXPECT_FALSE(std::signbit(closed_form_range(0)));
  EXPECT_NEAR(heading_distance(180.0, closed_form_heading(45)), 0.0, 1e-12);
  EXPECT_NEAR(heading_distance(139.99999999999997, 140.0), 0.0, 1e-9);
  EXPECT_NEAR(heading_distance(-2.842170943040401e-14, 0.0), 0.0, 1e-9);
  EXPECT_NEAR(heading_distance(179.0, -179.0), 2.0, 1e-12);
  EXPECT_NEAR(heading_distance(10.0, 350.0), 20.0, 1e-12);
}

TEST(ClosedForm, LegalOffsets) {
  auto d = legal_offsets(54);
  EXPECT_EQ(d.size(), 211u);  // docs/pairuav.md §3.2
  EXPECT_TRUE(std::is_sorted(d.begin(), d.end()));
  EXPECT_EQ(d.front(), -264);
  EXPECT_EQ(d.back(), 264);
  EXPECT_TRUE(std::binary_search(d.begin(), d.end(), 0));
  EXPECT_EQ(legal_offsets(2), (std::vector<int64_t>{-4, 0, 4}));
}

TEST(ClosedForm, FrameNumbers) {
  EXPECT_EQ(frame_number("image-07.jpeg"), 7);
  EXPECT_EQ(frame_number("train_tour/0839/image-54.jpeg"), 54);
  EXPECT_EQ(frame_number("IMAGE-3.JPG"), 3);
  EXPECT_EQ(frame_number("image-12"), 12);
  EXPECT_EQ(frame_number("k3f9a0c1b2d4.webp"), std::nullopt);
  EXPECT_EQ(frame_number("image-.jpeg"), std::nullopt);
  EXPECT_EQ(frame_number("image-7a.jpeg"), std::nullopt);
  EXPECT_EQ(frame_number("myimage-07.jpeg"), std::nullopt);
  EXPECT_EQ(frame_number("image-07.jpeg/x.png"), std::nullopt);
}

// ---- label files ---------------------------------------------------------------------------------------------

const std::string kFile = "ROOT/train/0839/01_30.json";

std::string error_of(const std::string& text, bool train = true) {
  return test::error_of([&] { parse_label_file(text, kFile, train); });
}

TEST(LabelFile, RealisticTrainExample) {
  auto f = parse_label_file(
      R"({"image_a": "0839/image-01.jpeg", "image_b": "0839/image-30.jpeg", "heading_num": -143.99999999999997, "range_num": -72.0})",
      kFile, true);
  EXPECT_EQ(f.image_a, "0839/image-01.jpeg");
  EXPECT_EQ(f.image_b, "0839/image-30.jpeg");
  ASSERT_TRUE(f.has_label);
  EXPECT_EQ(f.heading, -143.99999999999997);  // read as double, digit for digit
  EXPECT_EQ(f.range, -72.0);
  EXPECT_FALSE(f.group_id);
  EXPECT_FALSE(f.json_id);
}

TEST(LabelFile, TestFilesMayOmitLabelsAndCarryIds) {
  auto f = parse_label_file(R"({"image_a": "k3f9a0c1b2d4.webp", "image_b": "p0q8r7s6t5u4.webp"})", kFile, false);
  EXPECT_FALSE(f.has_label);
  auto g = parse_label_file(
      R"({"image_a": "a.webp", "image_b": "b.webp", "heading_num": 20, "range_num": -2.5, "group_id": 7, "json_id": "0017"})",
      kFile, false);
  EXPECT_TRUE(g.has_label);
  EXPECT_EQ(g.heading, 20.0);
  EXPECT_EQ(g.group_id, std::optional<std::string>("7"));
  EXPECT_EQ(g.json_id, std::optional<std::string>("0017"));
  // Range bounds are inclusive.
  EXPECT_NO_THROW(
      parse_label_file(R"({"image_a": "a", "image_b": "b", "heading_num": 0, "range_num": 132})", kFile, true));
  EXPECT_NO_THROW(
      parse_label_file(R"({"image_a": "a", "image_b": "b", "heading_num": 0, "range_num": -132})", kFile, true));
}

TEST(LabelFile, EveryBadCaseNamesTheFileAndTheProblem) {
  const std::string ok_b = R"("image_b": "0839/image-30.jpeg")";
  const std::string lab = R"("heading_num": 1.0, "range_num": 2.0)";
  struct Case {
    std::string text;
    std::vector<std::string> expect;  // substrings of the message
    bool train = true;
  } cases[] = {
      {"{" + ok_b + ", " + lab + "}", {"missing field \"image_a\""}},
      {R"({"image_a": 5, )" + ok_b + ", " + lab + "}", {"field \"image_a\" must be a string"}},
      {R"({"image_a": "a.jpeg", "image_b": null, )" + lab + "}", {"field \"image_b\" must be a string"}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "range_num": 2.0})", {"missing field \"heading_num\""}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 2.0})", {"missing field \"range_num\""}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": "12.5", "range_num": 2.0})",
       {"field \"heading_num\" must be a number"}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1, "range_num": true})",
       {"field \"range_num\" must be a number"}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": NaN, "range_num": 2.0})",
       {"invalid JSON", "field \"heading_num\""}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1, "range_num": Infinity})",
       {"invalid JSON", "field \"range_num\""}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": -Infinity, "range_num": 1})",
       {"invalid JSON", "field \"heading_num\""}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1e999, "range_num": 1})",
       {"invalid JSON", "field \"heading_num\""}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1, "heading_num": 2, "range_num": 1})",
       {"duplicate key \"heading_num\""}},  // and no "(after the top-level object)": it is inside
      {"{\"image_a\": \"a.jpeg\", " + ok_b + ", " + lab + "} x", {"invalid JSON", "after the top-level object"}},
      // the JSON library's lexer took a NUL for the end of the input
      {"{\"image_a\": \"a.jpeg\", " + ok_b + ", " + lab + "}" + std::string(1, '\0') + "{garbage",
       {"invalid JSON", "a NUL byte at offset"}},
      {"{\"image_a\": \"a\xff.jpeg\", " + ok_b + ", " + lab + "}", {"invalid JSON", "field \"image_a\""}},
      {"{\"image_a\": \"a.jpeg\", " + ok_b + ", " + lab + ", \"x\": " + std::string(40, '[') + std::string(40, ']') +
           "}",
       {"nesting deeper than"}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1, "range_num": 132.5})",
       {"field \"range_num\" = 132.5 is outside [-132, 132]"}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1, "range_num": -1000})",
       {"field \"range_num\"", "outside"}},
      {R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1e300, "range_num": 1})",
       {"field \"heading_num\"", "outside [-360, 360]"}},
      {R"({"image_a": "../0839/image-01.jpeg", )" + ok_b + ", " + lab + "}", {"field \"image_a\"", "\"..\" component"}},
      {R"({"image_a": "0839/../../etc/passwd", )" + ok_b + ", " + lab + "}", {"field \"image_a\"", "\"..\" component"}},
      {R"({"image_a": "/etc/passwd", )" + ok_b + ", " + lab + "}", {"field \"image_a\"", "absolute path"}},
      {R"({"image_a": "0839\\..\\..\\x", )" + ok_b + ", " + lab + "}", {"field \"image_a\"", "backslash"}},
      {R"({"image_a": "C:/data/x.jpeg", )" + ok_b + ", " + lab + "}", {"field \"image_a\"", "drive path"}},
      {R"({"image_a": "", )" + ok_b + ", " + lab + "}", {"field \"image_a\" is empty"}},
      {R"({"image_a": "./", )" + ok_b + ", " + lab + "}", {"field \"image_a\"", "names no file"}},
      {R"({"image_a": "a\u0000b", )" + ok_b + ", " + lab + "}", {"field \"image_a\" contains a control character"}},
      {R"(["image_a", "image_b"])", {"must hold one JSON object, got array"}},
      {"", {"invalid JSON"}},
      {R"({"image_a": "a.webp", "image_b": "b.webp", "heading_num": 10})", {"missing field \"range_num\""}, false},
      {R"({"image_a": "a.webp", "image_b": "b.webp", "group_id": 1.5})",
       {"field \"group_id\" must be a string or an integer"},
       false},
      {R"({"image_a": "a.webp", "image_b": "b.webp", "json_id": [1]})",
       {"field \"json_id\" must be a string or an integer"},
       false},
  };
  for (const auto& c : cases) {
    std::string msg = error_of(c.text, c.train);
    EXPECT_THAT(msg, HasSubstr(kFile)) << c.text;
    for (const auto& e : c.expect) EXPECT_THAT(msg, HasSubstr(e)) << c.text;
  }
  // a duplicate key is inside the object: no location that says otherwise
  const auto dup =
      error_of(R"({"image_a": "a.jpeg", )" + ok_b + R"(, "heading_num": 1, "heading_num": 2, "range_num": 1})", true);
  EXPECT_THAT(dup, ::testing::Not(HasSubstr("after the top-level object"))) << dup;
}

TEST(LabelFile, ImageValuesAreNormalised) {
  EXPECT_EQ(check_image_value("./0839//image-01.jpeg", kFile, "image_a"), "0839/image-01.jpeg");
  EXPECT_EQ(check_image_value("..hidden/x.jpeg", kFile, "image_a"), "..hidden/x.jpeg");  // not a ".." component
  EXPECT_EQ(check_image_value("0839/image-01.jpeg/", kFile, "image_a"), "0839/image-01.jpeg");
}

// Fuzz finding (fuzz_labels' invariant: a normalised value passes check_image_value unchanged): "./C:x" normalised
// to the drive path "C:x". The exact input is tests/fuzz/labels/regress_dot_slash_drive.json.
TEST(LabelFile, NormalisingCannotExposeADrivePath) {
  const std::string text = R"({"image_a": "./C:x", "image_b": "b", "heading_num": 0, "range_num": 0})";
  std::string msg = error_of(text);
  EXPECT_THAT(msg, AllOf(HasSubstr(kFile), HasSubstr("field \"image_a\" = \"./C:x\" is a drive path once normalised")));
  for (const char* v : {".//z:/x", "././D:"}) EXPECT_THROW(check_image_value(v, kFile, "image_b"), Error) << v;
  // A colon elsewhere is an ordinary file name character.
  EXPECT_EQ(check_image_value("./ab:c", kFile, "image_a"), "ab:c");
  EXPECT_EQ(check_image_value("x/./C:/y", kFile, "image_a"), "x/C:/y");
}

}  // namespace
}  // namespace airalign::data
