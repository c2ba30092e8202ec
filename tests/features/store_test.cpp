// Feature store: write/read round trip in official order, resume semantics, and refusal of inconsistent stores.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/version.h>
#include <unistd.h>
#include <array>

#include <filesystem>
#include <fstream>
#include <tuple>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/features/store.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/io/safetensors_file.h"
#include "test_util.h"

namespace airalign::features {
namespace {

// Two scenes, 3 shards: scene A pairs {0,1,2,3} in shards a0 {0,3}, a1 {1,2}; scene B {4,5,6} in shard b.
StoreSpec make_spec(bool labels = true) {
  StoreSpec s;
  s.split = labels ? "train" : "test";
  s.feature_recipe = "test-recipe";
  s.backbone_file = "w.safetensors";
  s.backbone_size = 123;
  s.backbone_sha256 = "abc";
  s.cam_dim = 4;
  s.pts_dim = 6;
  s.labels = labels;
  for (int i = 0; i < 7; ++i)
    s.pairs.push_back({i, i < 4 ? "A" : "B", fmt::format("train/x/{}.json", i), fmt::format("img{}", i % 3),
                       fmt::format("img{}", (i + 1) % 3)});
  s.shards = {{"a0", "A", {3, 0}}, {"a1", "A", {1, 2}}, {"b", "B", {6, 4, 5}}};
  return s;
}

ShardData make_shard(const StoreSpec& s, const std::string& name) {
  ShardData d;
  d.name = name;
  d.device = "cpu";
  for (const auto& p : s.shards)
    if (p.name == name) {
      auto n = static_cast<int64_t>(p.pair_index.size());
      d.pair_index = at::tensor(p.pair_index, at::kLong);
      auto ids = d.pair_index.to(at::kFloat).unsqueeze(1);
      d.f_cam = ids * at::ones({n, s.cam_dim});  // row value = pair index: order checks are easy
      d.f_pts = -ids * at::ones({n, s.pts_dim});
      if (s.labels) {
        d.heading = d.pair_index.to(at::kDouble) * 10.0;
        d.range = d.pair_index.to(at::kDouble) * -0.5;
      }
    }
  return d;
}

TEST(FeatureStore, OneShardReadsInItsOwnOrderAliasingItsFile) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec());
  for (auto n : {"b", "a0", "a1"}) w.write_shard(make_shard(w.spec(), n));
  auto d = read_shard(dir, "b");
  EXPECT_EQ(d.name, "b");
  EXPECT_EQ(d.device, "cpu");
  ASSERT_EQ(d.pair_index.size(0), 3);
  const std::vector<int64_t> planned = {6, 4, 5};  // the shard's write order, not sorted
  auto f = io::SafetensorsFile::open(dir + "/shards/b.safetensors");
  for (int64_t i = 0; i < 3; ++i) {
    EXPECT_EQ(d.pair_index[i].item<int64_t>(), planned[static_cast<size_t>(i)]);
    EXPECT_FLOAT_EQ(d.f_cam[i][0].item<float>(), static_cast<float>(planned[static_cast<size_t>(i)]));
    EXPECT_DOUBLE_EQ(d.range[i].item<double>(), -0.5 * static_cast<double>(planned[static_cast<size_t>(i)]));
  }
  EXPECT_TRUE(at::equal(d.f_pts, io::tensor(*f, "f_pts")));
  // A name outside the plan, and a shard not written yet, are refused naming the store.
  try {
    read_shard(dir, "zz");
    ADD_FAILURE() << "read an unknown shard";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no shard named \"zz\""), std::string::npos) << e.what();
  }
  test::TempDir tmp2;
  auto dir2 = tmp2.str("store");
  StoreWriter w2(dir2, make_spec());
  w2.write_shard(make_shard(w2.spec(), "a0"));
  EXPECT_THROW(read_shard(dir2, "b"), Error);
  EXPECT_NO_THROW(read_shard(dir2, "a0"));
}

TEST(FeatureStore, RoundTripSortsRowsByPairIndex) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  auto spec = make_spec();
  StoreWriter w(dir, spec);
  for (auto n : {"b", "a0", "a1"}) {
    EXPECT_FALSE(w.shard_complete(n));
    w.write_shard(make_shard(w.spec(), n));
    EXPECT_TRUE(w.shard_complete(n));
  }
  auto t = load_store(dir);
  ASSERT_EQ(t.size(), 7);
  for (int64_t i = 0; i < 7; ++i) {
    EXPECT_EQ(t.pair_index[i].item<int64_t>(), i);
    EXPECT_EQ(t.rows[i].pair_index, i);
    EXPECT_FLOAT_EQ(t.f_cam[i][2].item<float>(), static_cast<float>(i));
    EXPECT_FLOAT_EQ(t.f_pts[i][5].item<float>(), -static_cast<float>(i));
    EXPECT_DOUBLE_EQ(t.heading[i].item<double>(), 10.0 * i);
  }
  EXPECT_EQ(t.f_cam.scalar_type(), at::kHalf);
  EXPECT_EQ(t.rows[4].scene, "B");
  auto c = check_store(dir);
  EXPECT_TRUE(c.problems.empty()) << c.problems[0];
  EXPECT_EQ(c.pairs_present, 7);
}

TEST(FeatureStore, ShardsRecordTheDeviceDtypeAndLibtorchThatMadeThem) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  auto spec = make_spec();
  spec.compute_dtype = "bf16";
  StoreWriter w(dir, spec);
  auto d = make_shard(w.spec(), "a0");
  d.device = "cuda:1";
  w.write_shard(d);
  auto f = io::SafetensorsFile::open(shard_path(dir, "a0"));
  EXPECT_EQ(f->metadata().at("device"), "cuda:1");
  EXPECT_EQ(f->metadata().at("compute_dtype"), "bf16");
  EXPECT_EQ(f->metadata().at("libtorch"), TORCH_VERSION);
  // a shard whose device is not given is refused, not recorded as a guess
  auto no_device = make_shard(w.spec(), "a1");
  no_device.device.clear();
  EXPECT_THROW(w.write_shard(no_device), Error);
  EXPECT_FALSE(w.shard_complete("a1"));
}

TEST(FeatureStore, ReopeningWithSameSettingsKeepsCompleteShardsUntouched) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  {
    StoreWriter w(dir, make_spec());
    w.write_shard(make_shard(w.spec(), "a0"));
  }
  auto path = shard_path(dir, "a0");
  auto before = std::filesystem::last_write_time(path);
  auto bytes = read_file(path);
  StoreWriter again(dir, make_spec());
  EXPECT_TRUE(again.shard_complete("a0"));
  EXPECT_FALSE(again.shard_complete("a1"));
  EXPECT_EQ(std::filesystem::last_write_time(path), before);
  EXPECT_EQ(read_file(path), bytes);
}

// What a run killed while writing pairs.tsv / manifest.json leaves (a temp file) is removed by the next run, on a
// fresh store and on a resumed one; nothing else is touched.
TEST(FeatureStore, TempFilesOfAKilledManifestWriteAreRemoved) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  fs::create_directories(dir + "/shards");
  auto spec = make_spec();
  write_file_atomic(dir + "/.pairs.tsv.tmp.4242.0.1", "half a pairs");
  write_file_atomic(dir + "/shards/.b.safetensors.tmp.4242.1.1", "half a shard");  // removed when b is redone
  { StoreWriter w(dir, spec); }
  EXPECT_FALSE(fs::exists(dir + "/.pairs.tsv.tmp.4242.0.1"));
  EXPECT_TRUE(fs::exists(dir + "/shards/.b.safetensors.tmp.4242.1.1"));
  const auto manifest = read_file(dir + "/manifest.json");
  write_file_atomic(dir + "/.manifest.json.tmp.4243.0.1", "{\"form");
  write_file_atomic(dir + "/notes.txt", "mine\n");
  { StoreWriter w(dir, spec); }
  EXPECT_FALSE(fs::exists(dir + "/.manifest.json.tmp.4243.0.1"));
  EXPECT_EQ(read_file(dir + "/manifest.json"), manifest);
  EXPECT_TRUE(fs::exists(dir + "/notes.txt"));
}

// A killed writer's temp of a shard whose name is over 120 bytes (a long scene folder name) is removed like any
// other: the temp name carries a hash of such a name (temp_stem), so the cleanup, which read the shard's name back
// out of the temp's, never matched it and `features check` failed at every rerun.
TEST(FeatureStore, AKilledWritersTempOfALongShardNameIsRemoved) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  auto spec = make_spec();
  const std::string long_name = std::string(130, 'b');
  for (auto& p : spec.shards)
    if (p.name == "b") p.name = long_name;
  {
    StoreWriter w(dir, spec);
    for (const auto& p : w.spec().shards) w.write_shard(make_shard(w.spec(), p.name));
  }
  const std::string target = long_name + ".safetensors";
  ASSERT_NE(temp_stem(target), target);
  const std::string host = temp_host_tag();
  const auto shards = fs::path(dir) / "shards";
  const auto dead = shards / ("." + temp_stem(target) + ".tmp.4194303.0.77." + host);  // no such pid on Linux
  const auto live = shards / ("." + temp_stem(target) + ".tmp." + std::to_string(::getpid()) + ".0.78." + host);
  for (const auto& p : {dead, live}) write_file_atomic(p.string(), "partial");
  { StoreWriter w(dir, spec); }
  EXPECT_FALSE(fs::exists(dead));
  EXPECT_TRUE(fs::exists(live)) << "a live writer's temp was removed";
  fs::remove(live);
  EXPECT_TRUE(check_store(dir).problems.empty());
}

TEST(FeatureStore, RefusesOtherSettings) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec());
  auto other = make_spec();
  other.backbone_sha256 = "def";
  try {
    StoreWriter x(dir, other);
    ADD_FAILURE() << "mixed stores";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("backbone"), std::string::npos) << e.what();
  }
  auto sel = make_spec();
  sel.pairs.pop_back();
  sel.shards[2].pair_index.pop_back();
  EXPECT_THROW(StoreWriter(dir, sel), Error);
}

TEST(FeatureStore, MissingShardIsAClearError) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec());
  w.write_shard(make_shard(w.spec(), "a0"));
  w.write_shard(make_shard(w.spec(), "b"));
  try {
    load_store(dir);
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("shard a1 is missing"), std::string::npos) << e.what();
  }
  auto c = check_store(dir);
  ASSERT_EQ(c.problems.size(), 1u);
  EXPECT_EQ(c.shards_complete, 2);
}

// Two shards of as many pairs with their files swapped: each is named as holding another shard's pairs (the
// message said "holds 2 pairs but the plan has 2").
TEST(FeatureStore, SwappedShardFilesAreNamedAsSuch) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec());
  for (const char* n : {"a0", "a1", "b"}) w.write_shard(make_shard(w.spec(), n));
  const fs::path sh = fs::path(dir) / "shards";
  fs::rename(sh / "a0.safetensors", sh / "x");
  fs::rename(sh / "a1.safetensors", sh / "a0.safetensors");
  fs::rename(sh / "x", sh / "a1.safetensors");
  auto c = check_store(dir);
  ASSERT_EQ(c.problems.size(), 2u);
  for (const auto& p : c.problems)
    EXPECT_NE(p.find("which the plan puts in another shard (2 of its 2 pairs are not this shard's)"), std::string::npos)
        << p;
}

// A shard that is a looping link is a problem of that shard, listed with the others (it ended the check with the
// file system's raw error).
TEST(FeatureStore, ALoopingShardLinkIsListedAsAProblem) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec());
  for (const char* n : {"a0", "b"}) w.write_shard(make_shard(w.spec(), n));
  const fs::path sh = fs::path(dir) / "shards";
  fs::create_symlink("a1.safetensors", sh / ".loop");
  fs::create_symlink(".loop", sh / "a1.safetensors");
  const auto c = check_store(dir);
  bool named = false;
  for (const auto& p : c.problems) named = named || p.find("a1.safetensors: cannot be read") != std::string::npos;
  EXPECT_TRUE(named) << (c.problems.empty() ? "(no problem)" : c.problems[0]);
  EXPECT_EQ(c.shards_complete, 2);
}

TEST(FeatureStore, MismatchedDimsAndNanFeaturesAreRefused) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec());
  for (auto n : {"a0", "a1", "b"}) w.write_shard(make_shard(w.spec(), n));
  auto bad = make_shard(w.spec(), "b");
  bad.f_cam = at::ones({3, 5});
  EXPECT_THROW(w.write_shard(bad), Error);  // the writer refuses too
  // a shard file with the right fingerprint but wrong dims, written behind the writer's back
  auto f = io::SafetensorsFile::open(shard_path(dir, "b"));
  io::NamedTensors ts;
  for (const auto& e : f->tensors()) ts.emplace_back(e.name, io::tensor(*f, e.name).clone());
  for (auto& [k, v] : ts)
    if (k == "f_pts") v = at::zeros({3, 7}, at::kHalf);
  auto meta = f->metadata();
  f.reset();
  io::write_safetensors(shard_path(dir, "b"), ts, meta);
  try {
    load_store(dir);
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("mismatched dims"), std::string::npos) << e.what();
  }
  for (auto& [k, v] : ts)
    if (k == "f_pts") v = at::full({3, 6}, NAN, at::kHalf);
  io::write_safetensors(shard_path(dir, "b"), ts, meta);
  try {
    load_store(dir);
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("NaN"), std::string::npos) << e.what();
  }
}

// A shard whose skipped_pair_index is not I64 [m] (a 0-d tensor, floats): found by reading the code after a static
// analysis. `features check` crashed on the 0-d one (its count read shape[0] of an empty shape) and stopped at the
// first float one with libtorch's error instead of listing it as that shard's problem.
TEST(FeatureStore, ASkippedPairIndexOfAnotherShapeOrDtypeIsListed) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  {
    StoreWriter w(dir, make_spec());
    for (auto n : {"a0", "a1", "b"}) w.write_shard(make_shard(w.spec(), n));
  }
  auto f = io::SafetensorsFile::open(shard_path(dir, "b"));
  io::NamedTensors good;
  for (const auto& e : f->tensors()) good.emplace_back(e.name, io::tensor(*f, e.name).clone());
  auto meta = f->metadata();
  f.reset();
  for (const auto& skipped : {at::scalar_tensor(8, at::kLong), at::zeros({0}, at::kFloat)}) {
    auto ts = good;
    for (auto& [k, v] : ts)
      if (k == "skipped_pair_index") v = skipped;
    io::write_safetensors(shard_path(dir, "b"), ts, meta);
    StoreCheck c = check_store(dir);
    EXPECT_EQ(c.shards_complete, 2);
    ASSERT_EQ(c.problems.size(), 1u);
    EXPECT_NE(c.problems[0].find("skipped_pair_index must be I64 [m]"), std::string::npos) << c.problems[0];
    test::expect_error([&] { load_store(dir); }, dir, {shard_path(dir, "b"), "skipped_pair_index must be I64 [m]"});
  }
}

TEST(FeatureStore, EditedPairsTsvIsDetected) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec(false));
  auto p = (std::filesystem::path(dir) / "pairs.tsv").string();
  auto s = read_file(p);
  s.replace(s.find("img1"), 4, "imgX");
  write_file_atomic(p, s);
  EXPECT_THROW(read_manifest(dir), Error);
}

// The counts a manifest states are those its pairs.tsv and shard list hold: an edited one is named (features check
// called such a store complete and consistent).
TEST(FeatureStore, EditedManifestCountsAreDetected) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec(false));
  const auto mp = (std::filesystem::path(dir) / "manifest.json").string();
  const auto good = io::read_json_file(mp);
  ASSERT_NO_THROW(read_manifest(dir));
  for (const auto& [ptr, value, says] : std::vector<std::tuple<std::string, int, std::string>>{
           {"/counts/pairs", 700, "counts.pairs says 700, but pairs.tsv lists"},
           {"/counts/shards", 9, "counts.shards says 9, but its shard list has"},
           {"/counts/scenes", 0, "counts.scenes says 0, but its shards cover"},
           {"/shards/0/pairs", 100, "says 100 pairs, but pairs.tsv puts"}}) {
    auto j = good;
    j[nlohmann::json::json_pointer(ptr)] = value;
    write_file_atomic(mp, j.dump(1));
    test::expect_error([&] { read_manifest(dir); }, mp, {says, "(an edited or damaged manifest)"});
  }
}

// The manifest.json of the fuzz seed corpus (tests/fuzz/manifest/manifest.json, compact), with one field replaced.
std::string seed_manifest(const std::string& field, const std::string& value) {
  nlohmann::json j = nlohmann::json::parse(
      R"({"backbone":{"config":{"dim":64},"config_source":"published pi3 layout","file":"pi3.safetensors",
    "sha256":"abababababababababababababababababababababababababababababababab","size":1234},"compute_dtype":"f32",
    "counts":{"pairs":2,"scenes":1,"shards":1},"dims":{"f_cam":8,"f_pts":4},"feature_recipe":"pi3-cam-pts-v1",
    "fingerprint":"00","format":"airalign-feature-store","format_version":2,"image_size":[448,448],"labels":true,
    "recipe":{"pool":"mean"},"resize_method":"area","selection":{"scenes":null,"pairs_per_scene":0,"seed":0},
    "shards":[{"name":"0839","pairs":2,"scene":"0839"}],"split":"train","store_dtype":"f16","tool_version":"0.1.0"})");
  j[nlohmann::json::json_pointer(field)] = nlohmann::json::parse(value);
  return j.dump();
}

std::string manifest_error(const std::string& text) {
  try {
    StoreSpec::from_manifest(io::parse_json_strict(text, "STORE/manifest.json"), "STORE/manifest.json");
  } catch (const Error& e) {
    return e.what();
  }
  return "(accepted)";
}

// Found with fuzz_manifest's round-trip invariant (a manifest that reads must read again once rewritten): a negative
// backbone size was cast to a huge uint64 (-5 -> 18446744073709551611), which to_manifest wrote and from_manifest
// then refused; a negative or zero image size was accepted as is. Inputs: tests/fuzz/manifest/regress_*.json.
TEST(FeatureStore, ManifestRefusesNegativeSizes) {
  EXPECT_EQ(manifest_error(seed_manifest("/backbone/size", "1234")), "(accepted)");
  auto msg = manifest_error(seed_manifest("/backbone/size", "-5"));
  EXPECT_NE(msg.find("STORE/manifest.json backbone: field \"size\" must be a byte count >= 0, got -5"),
            std::string::npos)
      << msg;
  for (const char* size : {"[-448, 448]", "[448, 0]", "[448.5, 448]", "[448, 9223372036854775808]", "[1000001, 1]"}) {
    msg = manifest_error(seed_manifest("/image_size", size));
    EXPECT_NE(msg.find("STORE/manifest.json: image_size must be [height, width]"), std::string::npos)
        << size << ": " << msg;
  }
  // What is accepted reads back from its own rewrite (to_manifest writes the image size as signed integers).
  auto s = StoreSpec::from_manifest(io::parse_json_strict(seed_manifest("/backbone/size", "0"), "m"), "m");
  EXPECT_EQ(s.image_height, 448);
  s.fingerprint_value = s.fingerprint();
  EXPECT_EQ(StoreSpec::from_manifest(s.to_manifest(), "m (rewritten)").settings(), s.settings());
}

// The typed fields hold one of the canonical text forms the writer spells; the public reader (read_store_info) turns
// them into enums, so anything else is refused here, naming the manifest and the field.
TEST(FeatureStore, ManifestRefusesUnknownChoices) {
  for (const auto& [field, good, bad] :
       std::vector<std::array<std::string, 3>>{{"/split", "\"test\"", "\"val\""},
                                               {"/resize_method", "\"bicubic-aa\"", "\"bicubic\""},
                                               {"/compute_dtype", "\"bf16\"", "\"auto\""},
                                               {"/compute_dtype", "\"f16\"", "\"float32\""}}) {
    EXPECT_EQ(manifest_error(seed_manifest(field, good)), "(accepted)") << field << " " << good;
    const auto msg = manifest_error(seed_manifest(field, bad));
    const std::string want = fmt::format(
        "STORE/manifest.json: field \"{}\" holds {}, which this airalign does not know", field.substr(1), bad);
    EXPECT_NE(msg.find(want), std::string::npos) << msg;
  }
}

TEST(FeatureStore, PairsTsvFromBytesMatchesTheFileReader) {
  test::TempDir tmp;
  auto dir = tmp.str("store");
  StoreWriter w(dir, make_spec(false));
  auto p = (std::filesystem::path(dir) / "pairs.tsv").string();
  auto from_file = read_pairs_tsv(p);
  auto from_bytes = parse_pairs_tsv(read_file(p), p);
  ASSERT_EQ(from_file.size(), from_bytes.size());
  ASSERT_FALSE(from_file.empty());
  for (size_t i = 0; i < from_file.size(); ++i) {
    EXPECT_EQ(from_file[i].pair_index, from_bytes[i].pair_index);
    EXPECT_EQ(from_file[i].image_b, from_bytes[i].image_b);
  }
  EXPECT_THROW(parse_pairs_tsv("pair_index\tscene\n", "x.tsv"), Error);
}

}  // namespace
}  // namespace airalign::features
