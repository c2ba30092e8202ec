// `airalign data check` and `airalign data index` through the CLI, on a clean and on a broken tree.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <map>

#include "airalign/data/check.h"
#include "airalign/io/json.h"
#include "pairuav_tree.h"

namespace airalign {
namespace {

using test::Tree;
using ::testing::HasSubstr;
using ::testing::Not;

// 2 train scenes of 4 frames (16 pairs each) and 1 test group of 3 images (9 pairs).
void clean_tree(const Tree& t) {
  t.train_scene("0839", 4);
  t.train_scene("0840", 4);
  t.test_group("0000", {"k3f9a0c1b2d4", "p0q8r7s6t5u4", "a1b2c3d4e5f6"});
}

io::json run_json(const std::string& args, int expect_exit) {
  auto r = test::run_cli(args + " --json");
  EXPECT_EQ(r.exit_code, expect_exit) << r.out << r.err;
  return io::json::parse(r.out);
}

const io::json& split_of(const io::json& j, const std::string& name) {
  for (const auto& s : j.at("splits"))
    if (s.at("split") == name) return s;
  throw std::runtime_error("no split " + name + " in " + j.dump());
}

TEST(DataCheck, CleanTreeExitsZero) {
  Tree t;
  clean_tree(t);
  auto r = test::run_cli("data check " + test::shell_quote(t.root()) + " --frames 4");
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_THAT(r.out, HasSubstr("train: 2 scenes, 8 images, 32 pairs (32 labelled): 0 errors, 0 warnings"));
  EXPECT_THAT(r.out, HasSubstr("test: 1 scenes, 3 images, 9 pairs (0 labelled): 0 errors, 0 warnings"));
  auto j = run_json("data check " + test::shell_quote(t.root()) + " --frames 4", 0);
  EXPECT_EQ(j.at("errors"), 0);
  EXPECT_EQ(j.at("ok"), true);
  EXPECT_EQ(split_of(j, "train").at("pairs"), 32);
  EXPECT_EQ(split_of(j, "test").at("images"), 3);
  // Real PairUAV buildings have 54 frames: with the default, 4-frame scenes are flagged, as a warning only.
  auto w = run_json("data check " + test::shell_quote(t.root()) + " --split train", 0);
  EXPECT_EQ(split_of(w, "train").at("counts").at("image_count"), 2);
}

TEST(DataCheck, ClosedFormToleratesFloatNoiseAndBothHalfTurns) {
  Tree t;
  // 2 -> 11 has D = step(11) - step(2) = 49 - 4 = 45, so |4D| = 180: write +180 one way and -180 the other (both
  // occur in PairUAV), plus the float noise real labels carry.
  t.train_scene("0839", 11);
  t.write("train/0839/02_11.json", Tree::train_json("0839", 2, 11, 180.0, -22.5));
  t.write("train/0839/11_02.json", Tree::train_json("0839", 11, 2, -180.0, 22.5));
  t.write("train/0839/02_03.json", Tree::train_json("0839", 2, 3, 19.999999999999996, -2.5));
  t.write("train/0839/03_03.json", Tree::train_json("0839", 3, 3, -2.842170943040401e-14, 0.0));
  auto j = run_json("data check " + test::shell_quote(t.root()) + " --split train --frames 11", 0);
  EXPECT_EQ(j.at("errors"), 0) << j.dump(1);
}

// A label file of one scene naming another scene's image breaks the scene-disjoint folds (the pair goes to the
// label's scene): a warning naming both scenes; a clean tree has none.
TEST(DataCheck, ALabelNamingAnotherScenesImageIsNamed) {
  Tree t;
  clean_tree(t);
  auto j = run_json("data check " + test::shell_quote(t.root()) + " --split train --frames 4", 0);
  std::map<std::string, int> counts = split_of(j, "train").at("counts");
  EXPECT_EQ(counts.count("other_scene_image"), 0u) << j.dump(1);
  t.write(
      "train/0839/01_02.json",
      R"({"image_a": "0840/image-01.jpeg", "image_b": "0839/image-02.jpeg", "heading_num": 16, "range_num": -2})");
  j = run_json("data check " + test::shell_quote(t.root()) + " --split train --frames 4", 0);
  const auto& tr = split_of(j, "train");
  counts = tr.at("counts").get<std::map<std::string, int>>();
  EXPECT_EQ(counts["other_scene_image"], 1) << tr.dump(1);
  bool named = false;
  for (const auto& p : tr.at("problems"))
    named |=
        p.at("code") == "other_scene_image" && p.at("message").get<std::string>().find(
                                                   "a label file of scene 0839 names train_tour/0840/image-01.jpeg, "
                                                   "an image of scene 0840") != std::string::npos;
  EXPECT_TRUE(named) << tr.dump(1);
}

TEST(DataCheck, BrokenTreeListsEveryProblemAndExitsOne) {
  Tree t;
  clean_tree(t);
  // bad JSON
  t.write("train/0839/01_02.json",
          "{\"image_a\": \"0839/image-01.jpeg\", \"image_b\": \"0839/image-02.jpeg\", "
          "\"heading_num\": 20, \"range_num\": -2.5,}");
  // a label that breaks the closed form (02_03 is +20 deg, -2.5 m)
  t.write("train/0839/02_03.json", Tree::train_json("0839", 2, 3, 40.0, -2.5));
  // a duplicate pair: 09_09.json names the same ordered pair as 01_01.json
  t.write("train/0839/09_09.json", Tree::train_json("0839", 1, 1, 0.0, 0.0));
  // a missing ordered pair and a missing self-pair in 0840
  std::filesystem::remove(t.path("train/0840/03_04.json"));
  std::filesystem::remove(t.path("train/0840/02_02.json"));
  // a missing image, and an empty one
  std::filesystem::remove(t.path("test_tour/p0q8r7s6t5u4.webp"));
  t.write("test_tour/a1b2c3d4e5f6.webp", "");
  auto j = run_json("data check " + test::shell_quote(t.root()) + " --frames 4", 1);
  EXPECT_EQ(j.at("ok"), false);
  const auto& tr = split_of(j, "train");
  std::map<std::string, int> counts = tr.at("counts");
  EXPECT_EQ(counts["bad_json"], 1);
  EXPECT_EQ(counts["closed_form"], 1);
  EXPECT_EQ(counts["duplicate_pair"], 1);
  EXPECT_EQ(counts["missing_pairs"], 2);  // 0840's 3 -> 4, and 0839's 1 -> 2 whose label file is bad
  EXPECT_EQ(counts["missing_self_pairs"], 1);
  EXPECT_EQ(counts["name_mismatch"], 1);  // 09_09.json names frames 1 -> 1
  EXPECT_EQ(tr.at("errors"), 3);
  auto has = [](const io::json& s, const std::string& code, const std::string& text) {
    for (const auto& p : s.at("problems"))
      if (p.at("code") == code && p.at("message").get<std::string>().find(text) != std::string::npos) return true;
    return false;
  };
  EXPECT_TRUE(has(tr, "bad_json", "train/0839/01_02.json: invalid JSON")) << tr.dump(1);
  EXPECT_TRUE(has(tr, "closed_form", "train/0839/02_03.json: label (heading_num 40, range_num -2.5)")) << tr.dump(1);
  EXPECT_TRUE(has(tr, "closed_form", "expected heading wrap180(4D) = 20")) << tr.dump(1);
  EXPECT_TRUE(has(tr, "duplicate_pair", "train/0839/09_09.json: the same ordered pair")) << tr.dump(1);
  EXPECT_TRUE(has(tr, "missing_pairs", "train/0840: 1 of 12 ordered pairs")) << tr.dump(1);
  EXPECT_TRUE(has(tr, "missing_self_pairs", "image-02.jpeg -> train_tour/0840/image-02.jpeg")) << tr.dump(1);
  const auto& te = split_of(j, "test");
  EXPECT_TRUE(has(te, "missing_image", "test/0000/0001.json: field \"image_b\": image \"p0q8r7s6t5u4.webp\" not found"))
      << te.dump(1);
  EXPECT_TRUE(has(te, "missing_image", "and 4 more label files")) << te.dump(1);
  EXPECT_TRUE(has(te, "empty_image", "test_tour/a1b2c3d4e5f6.webp: empty file")) << te.dump(1);
  EXPECT_EQ(j.at("errors"), 5);

  auto r = test::run_cli("data check " + test::shell_quote(t.root()) + " --frames 4");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.out, HasSubstr("error: "));
  EXPECT_THAT(r.err, HasSubstr("data check: 5 error(s)"));
}

TEST(DataCheck, MissingSplitFolder) {
  Tree t;
  t.train_scene("0839", 2);
  // --split both (the default) checks the splits that are present.
  auto both = test::run_cli("data check " + test::shell_quote(t.root()) + " --frames 2");
  EXPECT_EQ(both.exit_code, 0) << both.out << both.err;
  EXPECT_THAT(both.out, HasSubstr("train: 1 scenes, 2 images, 4 pairs (4 labelled): 0 errors, 0 warnings"));
  EXPECT_THAT(both.out, Not(HasSubstr("test:")));
  auto r = test::run_cli("data check " + test::shell_quote(t.root()) + " --split test --json");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_THAT(r.out, HasSubstr("test: no such folder"));
  auto bad = test::run_cli("data check " + test::shell_quote(t.root()) + " --split sideways");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_THAT(bad.err, HasSubstr("--split must be train, test or both, got \"sideways\""));
}

TEST(DataCheck, JsonOutputSurvivesNonUtf8FileNames) {
  Tree t;
  t.image("test_tour/x.webp");
  t.write("test/g/00\xff.json", "{\"image_a\": \"x.webp\", \"image_b\": ");
  // a group folder whose name is not UTF-8 is an error of its own (its name would go into the store's JSON)
  t.write("test/h\xff/0000.json", "{\"image_a\": \"x.webp\", \"image_b\": \"x.webp\"}");
  auto j = run_json("data check " + test::shell_quote(t.root()) + " --split test", 1);
  EXPECT_EQ(split_of(j, "test").at("counts").at("bad_json"), 1);
  EXPECT_EQ(split_of(j, "test").at("counts").at("scene_name"), 1);
}

TEST(DataCheck, FrameZeroBreaksTheClosedForm) {
  Tree t;
  t.image("train_tour/0839/image-00.jpeg");
  t.image("train_tour/0839/image-01.jpeg");
  t.write("train/0839/00_01.json",
          R"({"image_a": "0839/image-00.jpeg", "image_b": "0839/image-01.jpeg", "heading_num": 0, "range_num": 0})");
  data::CheckOptions o;
  o.index = test::quiet_index();
  auto rep = data::check_split(t.root(), data::Split::Train, o);
  ASSERT_EQ(rep.counts()["closed_form"], 1);
  EXPECT_THAT(rep.problems[0].message, HasSubstr("frame numbers 0 -> 1 outside 1..54"));
}

TEST(DataIndex, BuildsTheCacheAndReusesIt) {
  Tree t;
  clean_tree(t);
  Tree::settle();
  auto a = run_json("data index " + test::shell_quote(t.root()), 0);
  EXPECT_EQ(split_of(a, "train").at("json_files_read"), 32);
  EXPECT_EQ(split_of(a, "test").at("pairs"), 9);
  auto b = run_json("data index " + test::shell_quote(t.root()), 0);
  EXPECT_EQ(split_of(b, "train").at("json_files_read"), 0);
  EXPECT_EQ(split_of(b, "test").at("scenes_from_cache"), 1);
  // A subsampled pair list as TSV.
  std::string tsv = t.path("pairs.tsv").string();
  auto r = test::run_cli("data index " + test::shell_quote(t.root()) +
                         " --split train --scenes 0840 --pairs-per-scene 3 --pairs-tsv " + test::shell_quote(tsv));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(tsv);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "index\tscene\tjson_path\timage_a\timage_b\theading_num\trange_num");
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    EXPECT_THAT(line, HasSubstr("\t0840\ttrain/0840/"));
    EXPECT_GE(std::stoi(line), 16);  // rows 16..31 are 0840's in the full order
  }
  EXPECT_EQ(n, 3);
}

}  // namespace
}  // namespace airalign
