// The PairUAV index: row order (docs/pairuav.md §5), path fallbacks (§2), errors, the cache, subsampling.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <map>
#include <set>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/data/index_cache.h"
#include "airalign/data/pairuav.h"
#include "pairuav_tree.h"

namespace airalign::data {
namespace {

using test::quiet_index;
using test::Tree;
using ::testing::HasSubstr;

std::vector<std::string> json_paths(const PairIndex& idx) {
  std::vector<std::string> v;
  for (const auto& p : idx.pairs) v.push_back(p.json_path);
  return v;
}

std::string test_json(const std::string& a, const std::string& b, const std::string& extra = "") {
  return "{\"image_a\": \"" + a + "\", \"image_b\": \"" + b + "\"" + extra + "}";
}

std::string error_of(const std::string& root, Split split, IndexOptions opts = quiet_index()) {
  return test::error_of([&] { load_pair_index(root, split, opts); });
}

// ---- order ------------------------------------------------------------------------------------------------------

// Group folders and file stems whose numeric order differs from their string order (docs/pairuav.md §5: the number of
// the first run of digits, then the string; names without digits after all numbers).
TEST(PairIndexOrder, NumericThenStringForGroupsAndFiles) {
  Tree t;
  t.image("test_tour/x.webp");
  for (std::string g : {"10", "2", "a5", "zeta"})
    for (std::string f : {"10", "2", "1", "0003", "01"})
      t.write("test/" + g + "/" + f + ".json", test_json("x.webp", "x.webp"));
  auto idx = load_pair_index(t.root(), Split::Test, quiet_index());
  std::vector<std::string> expect;
  for (std::string g : {"2", "a5", "10", "zeta"})
    for (std::string f : {"01", "1", "2", "0003", "10"}) expect.push_back("test/" + g + "/" + f + ".json");
  EXPECT_EQ(json_paths(idx), expect);
  EXPECT_EQ(idx.scenes, (std::vector<std::string>{"2", "a5", "10", "zeta"}));
  for (size_t i = 0; i < idx.pairs.size(); ++i) EXPECT_EQ(idx.pairs[i].index, static_cast<int64_t>(i));
  EXPECT_EQ(idx.total_pairs, 20);
  EXPECT_EQ(idx.pairs[0].scene, "2");
  EXPECT_FALSE(idx.pairs[0].has_label);
}

TEST(PairIndexOrder, OfficialKey) {
  EXPECT_TRUE(official_key_less("2", "10"));
  EXPECT_FALSE(official_key_less("10", "2"));
  EXPECT_TRUE(official_key_less("x9", "10"));                                       // first run of digits: 9 < 10
  EXPECT_TRUE(official_key_less("01", "1"));                                        // same number: then the string
  EXPECT_TRUE(official_key_less("99999999999999999999", "100000000000000000000"));  // beyond 64 bits
  EXPECT_TRUE(official_key_less("7", "test"));                                      // no digits: after every number
  EXPECT_TRUE(official_key_less("test", "zeta"));                                   // both without digits: the string
  EXPECT_FALSE(official_key_less("5", "5"));
}

TEST(PairIndexOrder, TrainFilesOrderByFirstNumberThenString) {
  Tree t;
  t.image("train_tour/7/image-1.jpeg");
  t.image("train_tour/7/image-2.jpeg");
  t.image("train_tour/7/image-10.jpeg");
  auto write = [&](const std::string& name, int a, int b) {
    std::string s = "{\"image_a\": \"7/image-" + std::to_string(a) + ".jpeg\", \"image_b\": \"7/image-" +
                    std::to_string(b) + ".jpeg\", \"heading_num\": " + Tree::num(test::spec_heading(a, b)) +
                    ", \"range_num\": " + Tree::num(test::spec_range(a, b)) + "}";
    t.write("train/7/" + name, s);
  };
  write("1_2.json", 1, 2);
  write("1_10.json", 1, 10);
  write("2_1.json", 2, 1);
  write("10_1.json", 10, 1);
  auto idx = load_pair_index(t.root(), Split::Train, quiet_index());
  // First numbers 1, 1, 2, 10; the two 1s by string: "1_10" < "1_2" (the starter kit's key).
  EXPECT_EQ(json_paths(idx), (std::vector<std::string>{"train/7/1_10.json", "train/7/1_2.json", "train/7/2_1.json",
                                                       "train/7/10_1.json"}));
  EXPECT_EQ(idx.pairs[0].frame_a, 1);
  EXPECT_EQ(idx.pairs[0].frame_b, 10);
  EXPECT_EQ(idx.pairs[0].offset(), std::optional<int64_t>(44));
}

TEST(PairIndexOrder, GroupIdAndJsonIdOverrideTheNames) {
  Tree t;
  t.image("test_tour/x.webp");
  // Folder "g2" says it is group 9; "g3" has no override: g3 (3) now comes before g2 (9).
  t.write("test/g2/0000.json", test_json("x.webp", "x.webp", ", \"group_id\": \"9\""));
  t.write("test/g2/0001.json", test_json("x.webp", "x.webp", ", \"group_id\": \"9\", \"json_id\": 0"));
  t.write("test/g3/0000.json", test_json("x.webp", "x.webp"));
  t.write("test/g3/0001.json", test_json("x.webp", "x.webp", ", \"json_id\": \"0\""));
  auto idx = load_pair_index(t.root(), Split::Test, quiet_index());
  // g3: 0001 (json_id "0") before 0000 ("0000": same number 0, string "0" < "0000"); g2 as group 9: 0001 (json_id
  // 0) before 0000.
  EXPECT_EQ(json_paths(idx), (std::vector<std::string>{"test/g3/0001.json", "test/g3/0000.json", "test/g2/0001.json",
                                                       "test/g2/0000.json"}));
}

TEST(PairIndexOrder, SameOrderKeyTwiceIsAnError) {
  Tree t;
  t.image("test_tour/x.webp");
  t.write("test/1/0000.json", test_json("x.webp", "x.webp"));
  t.write("test/1/0005.json", test_json("x.webp", "x.webp", ", \"json_id\": \"0000\""));
  auto msg = error_of(t.root(), Split::Test);
  EXPECT_THAT(msg, HasSubstr("test/1/0005.json"));
  EXPECT_THAT(msg, HasSubstr("same row-order key"));
}

TEST(PairIndexOrder, LabelFilesDirectlyInTheSplitFolder) {
  Tree t;
  t.image("test_tour/x.webp");
  t.write("test/0001.json", test_json("x.webp", "x.webp"));
  t.write("test/5/0000.json", test_json("x.webp", "x.webp"));
  auto idx = load_pair_index(t.root(), Split::Test, quiet_index());
  // The starter kit groups such files under the split folder's name ("test": no digits, so last).
  EXPECT_EQ(json_paths(idx), (std::vector<std::string>{"test/5/0000.json", "test/0001.json"}));
  EXPECT_EQ(idx.pairs[1].scene, ".");
}

TEST(PairIndexOrder, ThreadCountDoesNotChangeTheResult) {
  Tree t;
  for (std::string s : {"0839", "1", "0893", "12", "0002"}) t.train_scene(s, 3);
  auto o1 = quiet_index();
  o1.threads = 1;
  auto o4 = quiet_index();
  o4.threads = 4;
  auto a = load_pair_index(t.root(), Split::Train, o1), b = load_pair_index(t.root(), Split::Train, o4);
  EXPECT_EQ(json_paths(a), json_paths(b));
  EXPECT_EQ(a.scenes, (std::vector<std::string>{"1", "0002", "12", "0839", "0893"}));
  EXPECT_EQ(a.pairs.size(), 5u * 9u);  // self-pairs included
}

// ---- labels and paths -------------------------------------------------------------------------------------------

TEST(PairIndexPaths, LabelsAndSelfPairs) {
  Tree t;
  t.train_scene("0839", 3);
  auto idx = load_pair_index(t.root(), Split::Train, quiet_index());
  ASSERT_EQ(idx.pairs.size(), 9u);
  const Pair& p = idx.pairs[0];  // 01_01
  EXPECT_EQ(p.json_path, "train/0839/01_01.json");
  EXPECT_EQ(p.image_a, "train_tour/0839/image-01.jpeg");
  EXPECT_EQ(p.image_b, "train_tour/0839/image-01.jpeg");
  EXPECT_TRUE(p.has_label);
  const Pair& q = idx.pairs[5];  // 02_03
  EXPECT_EQ(q.json_path, "train/0839/02_03.json");
  EXPECT_EQ(q.heading, test::spec_heading(2, 3));
  EXPECT_EQ(q.range, test::spec_range(2, 3));
  EXPECT_EQ(idx.images().size(), 3u);
  EXPECT_EQ(idx.path(q.image_a), t.path("train_tour/0839/image-02.jpeg").string());
}

TEST(PairIndexPaths, TheThreeFallbacks) {
  Tree t;
  t.image("train_tour/0839/image-01.jpeg");  // image_root/<value>
  t.image("train_tour/image-02.jpeg");       // image_root/<basename>
  t.image("train_tour/0839/image-03.jpeg");  // image_root/<parent>/<basename>
  t.write("train/0839/01_02.json",
          "{\"image_a\": \"0839/image-01.jpeg\", \"image_b\": \"elsewhere/image-02.jpeg\", "
          "\"heading_num\": 0, \"range_num\": 0}");
  t.write("train/0839/01_03.json",
          "{\"image_a\": \"./0839/image-01.jpeg\", \"image_b\": \"pairUAV/train_tour/0839/image-03.jpeg\", "
          "\"heading_num\": 0, \"range_num\": 0}");
  auto idx = load_pair_index(t.root(), Split::Train, quiet_index());
  ASSERT_EQ(idx.pairs.size(), 2u);
  EXPECT_EQ(idx.pairs[0].image_a, "train_tour/0839/image-01.jpeg");
  EXPECT_EQ(idx.pairs[0].image_b, "train_tour/image-02.jpeg");
  EXPECT_EQ(idx.pairs[1].image_b, "train_tour/0839/image-03.jpeg");
}

TEST(PairIndexPaths, ValueWinsOverBasename) {
  Tree t;
  t.image("train_tour/0839/image-01.jpeg");
  t.image("train_tour/image-01.jpeg");
  t.write("train/0839/01_01.json", Tree::train_json("0839", 1, 1, 0, 0));
  auto idx = load_pair_index(t.root(), Split::Train, quiet_index());
  EXPECT_EQ(idx.pairs[0].image_a, "train_tour/0839/image-01.jpeg");
}

TEST(PairIndexPaths, TestImagesFallBackToWebp) {
  Tree t;
  t.image("test_tour/k3f9a0c1b2d4.webp");
  t.image("test_tour/p0q8r7s6t5u4.png");
  t.write("test/0/0000.json", test_json("k3f9a0c1b2d4.jpg", "p0q8r7s6t5u4.png"));
  t.write("test/0/0001.json", test_json("k3f9a0c1b2d4", "masked/k3f9a0c1b2d4.jpeg"));
  auto idx = load_pair_index(t.root(), Split::Test, quiet_index());
  ASSERT_EQ(idx.pairs.size(), 2u);
  EXPECT_EQ(idx.pairs[0].image_a, "test_tour/k3f9a0c1b2d4.webp");
  EXPECT_EQ(idx.pairs[0].image_b, "test_tour/p0q8r7s6t5u4.png");  // as written, when it exists
  EXPECT_EQ(idx.pairs[1].image_a, "test_tour/k3f9a0c1b2d4.webp");
  EXPECT_EQ(idx.pairs[1].image_b, "test_tour/k3f9a0c1b2d4.webp");
  EXPECT_EQ(idx.pairs[0].frame_a, 0);  // masked ids carry no frame number
}

TEST(PairIndexPaths, WebpFallbackIsForTestOnly) {
  Tree t;
  t.image("train_tour/0839/image-01.webp");
  t.write("train/0839/01_01.json", Tree::train_json("0839", 1, 1, 0, 0));
  EXPECT_THAT(error_of(t.root(), Split::Train), HasSubstr("not found"));
}

TEST(PairIndexPaths, ToursIsAnAliasOfTrainTour) {
  Tree t;
  t.image("tours/0839/image-01.jpeg");
  t.write("train/0839/01_01.json", Tree::train_json("0839", 1, 1, 0, 0));
  auto idx = load_pair_index(t.root(), Split::Train, quiet_index());
  EXPECT_EQ(idx.image_root, "tours");
  EXPECT_EQ(idx.pairs[0].image_a, "tours/0839/image-01.jpeg");
}

// ---- errors -----------------------------------------------------------------------------------------------------

TEST(PairIndexErrors, MissingImageNamesTheFileTheFieldAndTheCandidates) {
  Tree t;
  t.train_scene("0839", 2);
  std::filesystem::remove(t.path("train_tour/0839/image-02.jpeg"));
  auto msg = error_of(t.root(), Split::Train);
  EXPECT_THAT(msg, HasSubstr("train/0839/01_02.json"));
  EXPECT_THAT(msg, HasSubstr("field \"image_b\""));
  EXPECT_THAT(msg, HasSubstr("\"0839/image-02.jpeg\" not found"));
  EXPECT_THAT(msg, HasSubstr("train_tour/0839/image-02.jpeg"));
  EXPECT_THAT(msg, HasSubstr("train_tour/image-02.jpeg"));
}

TEST(PairIndexErrors, BadLabelFileIsAnErrorByDefaultAndCollectedOnRequest) {
  Tree t;
  t.train_scene("0839", 2);
  t.train_scene("0840", 2);
  t.write("train/0839/01_02.json",
          R"({"image_a": "0839/image-01.jpeg", "image_b": "0839/image-02.jpeg", "heading_num": NaN, "range_num": 1})");
  t.write("train/0840/02_01.json",
          R"({"image_a": "0840/image-02.jpeg", "image_b": "0840/image-01.jpeg", "heading_num": 1, "range_num": 1000})");
  auto msg = error_of(t.root(), Split::Train);
  EXPECT_THAT(msg, HasSubstr("train/0839/01_02.json"));  // the first in folder order
  EXPECT_THAT(msg, HasSubstr("heading_num"));
  auto o = quiet_index();
  o.errors = ErrorPolicy::Collect;
  auto idx = load_pair_index(t.root(), Split::Train, o);
  ASSERT_EQ(idx.error_count(), 2);
  EXPECT_EQ(idx.problems[0].code, "bad_json");
  EXPECT_THAT(idx.problems[0].message, HasSubstr("0839/01_02.json"));
  EXPECT_EQ(idx.problems[1].code, "bad_label");
  EXPECT_THAT(idx.problems[1].message, HasSubstr("0840/02_01.json: field \"range_num\" = 1000 is outside"));
  EXPECT_EQ(idx.pairs.size(), 6u);  // the good ones
}

TEST(PairIndexErrors, MissingLayout) {
  Tree t;
  t.write("README", "x");
  EXPECT_THAT(error_of(t.root(), Split::Train), HasSubstr("train: no such folder"));
  t.train_scene("0839", 1);
  std::filesystem::remove_all(t.path("train_tour"));
  EXPECT_THAT(error_of(t.root(), Split::Train), HasSubstr("no train_tour/ (or tours/) folder"));
  EXPECT_THAT(error_of(t.root() + "/nope", Split::Train), HasSubstr("not a folder"));
}

TEST(PairIndexErrors, HiddenAndForeignFilesAreIgnored) {
  Tree t;
  t.train_scene("0839", 1);
  t.write("train/0839/._01_01.json", "\x00\x05\x16\x07 resource fork");
  t.write("train/0839/notes.txt", "x");
  auto o = quiet_index();
  o.errors = ErrorPolicy::Collect;
  auto idx = load_pair_index(t.root(), Split::Train, o);
  EXPECT_EQ(idx.pairs.size(), 1u);
  EXPECT_EQ(idx.error_count(), 0);
  ASSERT_EQ(idx.problems.size(), 2u);
  EXPECT_EQ(idx.problems[0].code, "ignored_file");
}

TEST(PairIndexErrors, UnreadableLabelFile) {
  if (::geteuid() == 0) GTEST_SKIP() << "root reads files whatever their mode";
  Tree t;
  t.train_scene("0839", 1);
  std::filesystem::permissions(t.path("train/0839/01_01.json"), std::filesystem::perms::none);
  EXPECT_THAT(error_of(t.root(), Split::Train), HasSubstr("01_01.json: cannot open for reading"));
}

// ---- the cache --------------------------------------------------------------------------------------------------

TEST(PairIndexCache, SecondLoadReadsNoLabelFile) {
  Tree t;
  t.train_scene("0839", 3);
  t.train_scene("0840", 3);
  Tree::settle();
  auto a = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(a.stats.json_files_read, 18);
  EXPECT_TRUE(a.stats.cache_written);
  EXPECT_EQ(a.stats.cache_path, t.path(".airalign-index-train.bin").string());
  auto b = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(b.stats.json_files_read, 0);
  EXPECT_EQ(b.stats.scenes_from_cache, 2);
  EXPECT_FALSE(b.stats.cache_written);
  ASSERT_EQ(json_paths(a), json_paths(b));
  for (size_t i = 0; i < a.pairs.size(); ++i) {
    EXPECT_EQ(a.pairs[i].image_a, b.pairs[i].image_a);
    EXPECT_EQ(a.pairs[i].image_b, b.pairs[i].image_b);
    EXPECT_EQ(a.pairs[i].heading, b.pairs[i].heading);
    EXPECT_EQ(a.pairs[i].range, b.pairs[i].range);
    EXPECT_EQ(a.pairs[i].frame_a, b.pairs[i].frame_a);
  }
  // Refresh reads everything again.
  auto c = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Refresh));
  EXPECT_EQ(c.stats.json_files_read, 18);
}

TEST(PairIndexCache, SameSizeEditIsSeen) {
  Tree t;
  t.train_scene("0839", 3);
  t.train_scene("0840", 3);
  Tree::settle();
  load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  // Same length: 0839/02_03's heading 20 becomes 40 (one digit changed); size and folder unchanged.
  auto p = t.path("train/0839/02_03.json");
  std::string s = read_file(p);
  auto at = s.find("\"heading_num\": 20,");
  ASSERT_NE(at, std::string::npos) << s;
  s[at + 15] = '4';
  t.write("train/0839/02_03.json", s);
  auto b = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(b.stats.json_files_read, 9);  // that scene only
  EXPECT_EQ(b.stats.scenes_from_cache, 1);
  auto it = std::find_if(b.pairs.begin(), b.pairs.end(),
                         [](const Pair& q) { return q.json_path == "train/0839/02_03.json"; });
  ASSERT_NE(it, b.pairs.end());
  EXPECT_EQ(it->heading, 40.0);
}

TEST(PairIndexCache, AddedAndRemovedFilesAreSeen) {
  Tree t;
  t.train_scene("0839", 2);
  Tree::settle();
  auto a = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(a.pairs.size(), 4u);
  // A new label file (with a new image) and a new scene.
  t.image("train_tour/0839/image-03.jpeg");
  t.write("train/0839/03_01.json", Tree::train_json("0839", 3, 1, test::spec_heading(3, 1), test::spec_range(3, 1)));
  t.train_scene("0900", 1);
  auto b = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(b.pairs.size(), 6u);
  EXPECT_EQ(b.stats.scenes_from_cache, 0);
  EXPECT_EQ(b.scenes, (std::vector<std::string>{"0839", "0900"}));
  // A removed label file.
  std::filesystem::remove(t.path("train/0839/01_02.json"));
  auto c = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(c.pairs.size(), 5u);
}

TEST(PairIndexCache, ImageChangesAreSeen) {
  Tree t;
  t.image("train_tour/image-01.jpeg");  // resolved through the basename fallback at first
  t.write("train/0839/01_01.json", Tree::train_json("0839", 1, 1, 0, 0));
  t.train_scene("0840", 1);
  Tree::settle();
  auto a = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(a.pairs[0].image_a, "train_tour/image-01.jpeg");
  // The first-choice path appears (in a folder that did not exist): the cached resolution is stale.
  t.image("train_tour/0839/image-01.jpeg");
  auto b = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(b.pairs[0].image_a, "train_tour/0839/image-01.jpeg");
  // 0840's image disappears: it now resolves through the basename fallback, not to the cached path.
  std::filesystem::remove(t.path("train_tour/0840/image-01.jpeg"));
  auto c = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  EXPECT_EQ(c.pairs[1].image_a, "train_tour/image-01.jpeg");
  // And when that one goes too: an error, not a stale cache hit.
  std::filesystem::remove(t.path("train_tour/image-01.jpeg"));
  EXPECT_THAT(error_of(t.root(), Split::Train, quiet_index(CacheMode::Auto)),
              HasSubstr("train/0840/01_01.json: field"));
}

TEST(PairIndexCache, DamagedCacheIsRebuilt) {
  Tree t;
  t.train_scene("0839", 2);
  Tree::settle();
  auto a = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  auto cache = t.path(".airalign-index-train.bin");
  std::string bytes = read_file(cache);
  for (size_t cut : {bytes.size() / 2, size_t{10}}) {
    std::string damaged = bytes;
    damaged[cut] = static_cast<char>(damaged[cut] ^ 0x40);
    write_file_atomic(cache, damaged);
    auto b = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
    EXPECT_EQ(b.stats.json_files_read, 4);
    EXPECT_EQ(json_paths(a), json_paths(b));
  }
  write_file_atomic(cache, bytes.substr(0, bytes.size() - 3));
  EXPECT_EQ(load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto)).stats.json_files_read, 4);
  EXPECT_EQ(load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto)).stats.json_files_read, 0);
}

// A cache whose checksum holds but which names a label file the folder listing never gives ("a": the index took the
// name minus ".json" and read before the string; a path; a hidden file) is damaged, and the scene is read again.
TEST(PairIndexCache, ACacheNamingAnythingButALabelFileIsRebuilt) {
  Tree t;
  t.train_scene("0839", 2);
  Tree::settle();
  auto a = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  auto cache = t.path(".airalign-index-train.bin");
  const std::string bytes = read_file(cache);
  detail::CacheHeader h;
  h.split = Split::Train;
  h.image_root = "train_tour";
  std::string why;
  auto scenes = detail::decode_cache(bytes, h, &why);
  ASSERT_TRUE(scenes) << why;
  for (const char* name : {"a", "json", "../x.json", ".hidden.json", "x.jsonx"}) {
    auto edited = *scenes;
    edited[0].pairs[0].file = name;
    std::vector<const detail::SceneData*> ptrs;
    for (const auto& s : edited) ptrs.push_back(&s);
    const std::string crafted = detail::encode_cache(h, ptrs);
    EXPECT_FALSE(detail::decode_cache(crafted, h, &why)) << name;
    write_file_atomic(cache, crafted);
    auto b = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
    EXPECT_EQ(b.stats.json_files_read, 4) << name;
    EXPECT_EQ(json_paths(a), json_paths(b)) << name;
  }
  write_file_atomic(cache, bytes);  // the real cache still reads
  EXPECT_EQ(load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto)).stats.json_files_read, 0);
}

TEST(PairIndexCache, OffWritesNothingAndCacheDirIsHonoured) {
  Tree t;
  t.train_scene("0839", 1);
  Tree::settle();
  load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Off));
  EXPECT_FALSE(std::filesystem::exists(t.path(".airalign-index-train.bin")));
  test::TempDir cd;
  auto o = quiet_index(CacheMode::Auto);
  o.cache_dir = cd.str("c");
  auto a = load_pair_index(t.root(), Split::Train, o);
  EXPECT_THAT(a.stats.cache_path, HasSubstr(cd.str("c")));
  EXPECT_FALSE(std::filesystem::exists(t.path(".airalign-index-train.bin")));
  EXPECT_EQ(load_pair_index(t.root(), Split::Train, o).stats.json_files_read, 0);
}

TEST(PairIndexCache, UnwritableRootFallsBackToXdgCacheHome) {
  Tree t;
  t.train_scene("0839", 1);
  Tree::settle();
  // A folder where the cache file would go makes the write in ROOT fail (also when the tests run as root).
  std::filesystem::create_directories(t.path(".airalign-index-train.bin"));
  test::TempDir xdg;
  const char* old = std::getenv("XDG_CACHE_HOME");
  std::string saved = old ? old : "";
  ::setenv("XDG_CACHE_HOME", xdg.str().c_str(), 1);
  auto a = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  auto b = load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  if (old)
    ::setenv("XDG_CACHE_HOME", saved.c_str(), 1);
  else
    ::unsetenv("XDG_CACHE_HOME");
  EXPECT_TRUE(a.stats.cache_written);
  EXPECT_THAT(a.stats.cache_path, HasSubstr(xdg.str("airalign/")));
  EXPECT_EQ(b.stats.json_files_read, 0);
  EXPECT_EQ(b.stats.cache_path, a.stats.cache_path);
}

TEST(PairIndexCache, CacheIsPerSplit) {
  Tree t;
  t.train_scene("0839", 2);
  t.test_group("0", {"aaaaaaaaaaaa", "bbbbbbbbbbbb"});
  Tree::settle();
  load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto));
  auto te = load_pair_index(t.root(), Split::Test, quiet_index(CacheMode::Auto));
  EXPECT_EQ(te.stats.json_files_read, 4);
  EXPECT_EQ(load_pair_index(t.root(), Split::Test, quiet_index(CacheMode::Auto)).stats.json_files_read, 0);
  EXPECT_EQ(load_pair_index(t.root(), Split::Train, quiet_index(CacheMode::Auto)).stats.json_files_read, 0);
}

// ---- selection and subsampling ------------------------------------------------------------------------------------

TEST(PairIndexSelect, ScenesKeepTheirRowNumbers) {
  Tree t;
  for (std::string s : {"0001", "0002", "0003"}) t.train_scene(s, 2);
  auto full = load_pair_index(t.root(), Split::Train, quiet_index());
  auto o = quiet_index();
  o.scenes = {"0003", "0001"};
  auto sel = load_pair_index(t.root(), Split::Train, o);
  EXPECT_EQ(sel.scenes, (std::vector<std::string>{"0001", "0003"}));
  ASSERT_EQ(sel.pairs.size(), 8u);
  EXPECT_EQ(sel.total_pairs, 12);
  for (const auto& p : sel.pairs) EXPECT_EQ(full.pairs[static_cast<size_t>(p.index)].json_path, p.json_path);
  EXPECT_EQ(sel.pairs[4].index, 8);
  o.scenes = {"0004"};
  EXPECT_THAT(error_of(t.root(), Split::Train, o), HasSubstr("scene \"0004\" not found"));
}

// An in-memory index of `scenes` full 54-frame scenes (2916 ordered pairs each), with frames and no files.
PairIndex synthetic(int scenes, int frames = 54) {
  PairIndex idx;
  int64_t row = 0;
  for (int s = 0; s < scenes; ++s) {
    std::string name = "s" + std::to_string(s);
    idx.scenes.push_back(name);
    for (int a = 1; a <= frames; ++a)
      for (int b = 1; b <= frames; ++b) {
        Pair p;
        p.index = row++;
        p.scene = name;
        p.json_path = "train/" + name + "/" + Tree::pair_name(a, b);
        p.frame_a = a;
        p.frame_b = b;
        idx.pairs.push_back(p);
      }
  }
  idx.total_pairs = row;
  return idx;
}

std::vector<int64_t> rows(const PairIndex& idx) {
  std::vector<int64_t> v;
  for (const auto& p : idx.pairs) v.push_back(p.index);
  return v;
}

TEST(Subsample, UniformIsSeededPerSceneAndKeepsRows) {
  auto a = synthetic(3), b = synthetic(3), c = synthetic(3);
  subsample_pairs(a, 50, SubsampleMode::Uniform, 7);
  subsample_pairs(b, 50, SubsampleMode::Uniform, 7);
  subsample_pairs(c, 50, SubsampleMode::Uniform, 8);
  EXPECT_EQ(rows(a), rows(b));
  EXPECT_NE(rows(a), rows(c));
  ASSERT_EQ(a.pairs.size(), 150u);
  std::map<std::string, int> per;
  for (const auto& p : a.pairs) ++per[p.scene];
  for (const auto& [s, n] : per) EXPECT_EQ(n, 50) << s;
  auto v = rows(a);
  EXPECT_TRUE(std::is_sorted(v.begin(), v.end()));
  EXPECT_TRUE(std::adjacent_find(v.begin(), v.end()) == v.end());
  // A scene draws the same pairs whichever other scenes are present.
  auto only = synthetic(3);
  select_scenes(only, {"s1"});
  subsample_pairs(only, 50, SubsampleMode::Uniform, 7);
  std::vector<int64_t> s1;
  for (const auto& p : a.pairs)
    if (p.scene == "s1") s1.push_back(p.index);
  EXPECT_EQ(rows(only), s1);
  // K above the scene size keeps everything.
  auto all = synthetic(1, 3);
  subsample_pairs(all, 100, SubsampleMode::Uniform, 1);
  EXPECT_EQ(all.pairs.size(), 9u);
}

std::map<int64_t, int> per_offset(const PairIndex& idx, const std::string& scene) {
  std::map<int64_t, int> m;
  for (const auto& p : idx.pairs)
    if (p.scene == scene) ++m[*p.offset()];
  return m;
}

TEST(Subsample, BalancedGivesEveryOffsetItsShare) {
  // 211 offsets for 54 frames: K = 211 takes each D exactly once (self-pairs are the D = 0 bin).
  auto a = synthetic(2);
  subsample_pairs(a, 211, SubsampleMode::Balanced, 3);
  for (std::string s : {"s0", "s1"}) {
    auto m = per_offset(a, s);
    EXPECT_EQ(m.size(), 211u);
    for (const auto& [d, n] : m) EXPECT_EQ(n, 1) << s << " D=" << d;
  }
  // K = 1000: bins with fewer pairs than their share are taken whole, the others differ by at most one.
  std::map<int64_t, int> size;
  for (int x = 1; x <= 54; ++x)
    for (int y = 1; y <= 54; ++y) ++size[test::spec_step(y) - test::spec_step(x)];
  auto b = synthetic(1);
  subsample_pairs(b, 1000, SubsampleMode::Balanced, 3);
  ASSERT_EQ(b.pairs.size(), 1000u);
  auto m = per_offset(b, "s0");
  int top = 0;
  for (const auto& [d, n] : m) top = std::max(top, n);
  for (const auto& [d, n] : size) {
    int got = m.count(d) ? m[d] : 0;
    EXPECT_LE(got, n);
    if (got < top - 1) {
      EXPECT_EQ(got, n) << "D=" << d << " is short of its share";
    }
  }
  // K < 211: each offset at most once; which offsets differs between scenes; deterministic per seed.
  auto c = synthetic(2), c2 = synthetic(2);
  subsample_pairs(c, 100, SubsampleMode::Balanced, 5);
  subsample_pairs(c2, 100, SubsampleMode::Balanced, 5);
  EXPECT_EQ(rows(c), rows(c2));
  auto m0 = per_offset(c, "s0"), m1 = per_offset(c, "s1");
  EXPECT_EQ(m0.size(), 100u);
  for (const auto& [d, n] : m0) EXPECT_EQ(n, 1);
  std::set<int64_t> k0, k1;
  for (const auto& [d, n] : m0) k0.insert(d);
  for (const auto& [d, n] : m1) k1.insert(d);
  EXPECT_NE(k0, k1);
}

TEST(Subsample, BalancedUsesTheRangeWhenNamesHaveNoFrames) {
  PairIndex idx;
  idx.scenes = {"g"};
  for (int i = 0; i < 6; ++i) {
    Pair p;
    p.index = i;
    p.scene = "g";
    p.json_path = "test/g/" + std::to_string(i) + ".json";
    p.has_label = true;
    p.range = i < 4 ? 0.0 : -2.5;  // D = 0 four times, D = 5 twice
    idx.pairs.push_back(p);
  }
  subsample_pairs(idx, 2, SubsampleMode::Balanced, 1);
  ASSERT_EQ(idx.pairs.size(), 2u);
  EXPECT_NE(idx.pairs[0].range, idx.pairs[1].range);
  PairIndex none;
  none.scenes = {"g"};
  Pair p;
  p.scene = "g";
  p.json_path = "test/g/0.json";
  none.pairs.push_back(p);
  try {
    subsample_pairs(none, 1, SubsampleMode::Balanced, 1);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_THAT(e.what(), HasSubstr("test/g/0.json: balanced subsampling needs the frame offset D"));
  }
}

TEST(Subsample, ThroughTheLoaderOptions) {
  Tree t;
  t.train_scene("0839", 4);
  t.train_scene("0840", 4);
  auto o = quiet_index();
  o.pairs_per_scene = 5;
  o.subsample = SubsampleMode::Balanced;
  auto idx = load_pair_index(t.root(), Split::Train, o);
  EXPECT_EQ(idx.pairs.size(), 10u);
  EXPECT_EQ(idx.total_pairs, 32);
  auto full = load_pair_index(t.root(), Split::Train, quiet_index());
  for (const auto& p : idx.pairs) EXPECT_EQ(full.pairs[static_cast<size_t>(p.index)].json_path, p.json_path);
}

}  // namespace
}  // namespace airalign::data
