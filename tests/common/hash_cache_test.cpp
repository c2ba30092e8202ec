// The checkpoint-hash cache (common/hash_cache.h): a second start takes the remembered hash; a file that changed in
// size, times, inode or device is hashed again; verify always reads the file; a damaged or unwritable cache only
// costs time, never a wrong hash.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>

#include "airalign/common/fs.h"
#include "airalign/common/hash_cache.h"
#include "test_util.h"

namespace airalign {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

// Lets a just-written file's times age past kHashCacheSettleSeconds, so that its hash is remembered.
void settle() {
  std::this_thread::sleep_for(std::chrono::duration<double>(kHashCacheSettleSeconds + 0.1));
}

// Points the cache at a file of this test's folder for the test's lifetime.
class HashCache : public ::testing::Test {
 protected:
  void SetUp() override {
    const char* old = std::getenv("AIRALIGN_HASH_CACHE");
    had_ = old != nullptr;
    if (had_) old_ = old;
    cache_ = tmp_.path() / "cache" / "hashes.json";
    ::setenv("AIRALIGN_HASH_CACHE", cache_.c_str(), 1);
    file_ = tmp_.path() / "model.safetensors";
    test::write_file(file_, std::string(1 << 20, 'a') + "tail");
    settle();
  }
  void TearDown() override {
    if (had_)
      ::setenv("AIRALIGN_HASH_CACHE", old_.c_str(), 1);
    else
      ::unsetenv("AIRALIGN_HASH_CACHE");
  }
  TempDir tmp_;
  fs::path cache_, file_;
  bool had_ = false;
  std::string old_;
};

// What is hashed must be a regular file: /dev/zero would be read for ever and a FIFO's open blocks until a writer
// comes (a model run's fold weights replaced by either hung align and follow).
TEST(Sha256File, DevicesPipesAndFoldersAreRefusedAtOnce) {
  TempDir tmp;
  const auto fifo = tmp.path() / "weights.safetensors";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  for (const fs::path& p : {fs::path("/dev/zero"), fifo, tmp.path()}) {
    const auto e = test::error_of([&] { (void)sha256_file(p); });
    EXPECT_NE(e.find(p.string() + ": not a regular file"), std::string::npos) << e;
  }
  const auto e = test::error_of([&] { (void)sha256_file(tmp.path() / "none"); });
  EXPECT_NE(e.find("none: no such file"), std::string::npos) << e;
}

TEST_F(HashCache, SecondLookupTakesTheRememberedHash) {
  EXPECT_EQ(hash_cache_path(), cache_);
  const auto first = checkpoint_sha256(file_);
  EXPECT_FALSE(first.from_cache);
  EXPECT_EQ(first.sha256, sha256_file(file_));
  ASSERT_TRUE(fs::exists(cache_)) << "the hash was not remembered";
  const auto second = checkpoint_sha256(file_);
  EXPECT_TRUE(second.from_cache);
  EXPECT_EQ(second.sha256, first.sha256);
  // The same file by another spelling of its path is the same entry.
  const auto other = checkpoint_sha256(tmp_.path() / "." / "model.safetensors");
  EXPECT_TRUE(other.from_cache);
}

TEST_F(HashCache, VerifyReadsTheWholeFile) {
  checkpoint_sha256(file_);
  const auto v = checkpoint_sha256(file_, /*verify=*/true);
  EXPECT_FALSE(v.from_cache);
  EXPECT_EQ(v.sha256, sha256_file(file_));
}

TEST_F(HashCache, AChangedFileIsHashedAgain) {
  const auto before = checkpoint_sha256(file_).sha256;
  // Same size, other content: the modification time moves.
  test::write_file(file_, std::string(1 << 20, 'b') + "tail");
  auto r = checkpoint_sha256(file_);
  EXPECT_FALSE(r.from_cache);
  EXPECT_NE(r.sha256, before);
  EXPECT_EQ(r.sha256, sha256_file(file_));

  // Content changed and the modification time put back: the status-change time still tells.
  settle();
  const FileIdentity id = file_identity(file_);
  ASSERT_FALSE(checkpoint_sha256(file_).from_cache);
  ASSERT_TRUE(checkpoint_sha256(file_).from_cache);
  test::write_file(file_, std::string(1 << 20, 'c') + "tail");
  const struct timespec times[2] = {{id.mtime_ns / 1000000000, id.mtime_ns % 1000000000},
                                    {id.mtime_ns / 1000000000, id.mtime_ns % 1000000000}};
  ASSERT_EQ(::utimensat(AT_FDCWD, file_.c_str(), times, 0), 0);
  ASSERT_EQ(file_identity(file_).mtime_ns, id.mtime_ns);
  r = checkpoint_sha256(file_);
  EXPECT_FALSE(r.from_cache);
  EXPECT_EQ(r.sha256, sha256_file(file_));

  // Replaced by another file (a new inode) of the same content: hashed again, same hash.
  settle();
  const auto same = checkpoint_sha256(file_).sha256;
  ASSERT_TRUE(checkpoint_sha256(file_).from_cache);
  const auto copy = tmp_.path() / "copy";
  fs::copy_file(file_, copy);
  fs::rename(copy, file_);
  r = checkpoint_sha256(file_);
  EXPECT_FALSE(r.from_cache);
  EXPECT_EQ(r.sha256, same);
}

TEST_F(HashCache, ADamagedCacheCostsOnlyTime) {
  // A file that is not this cache's (damaged past recognition, or someone's file that AIRALIGN_HASH_CACHE names by
  // mistake) is ignored and never overwritten: every start hashes in full.
  for (const std::string foreign : {"{not json", "[1,2]", "\x89PNG\r\n", R"({"notes": "mine"})"}) {
    test::write_file(cache_, foreign);
    for (int i = 0; i < 2; ++i) {
      const auto r = checkpoint_sha256(file_);
      EXPECT_FALSE(r.from_cache) << foreign;
      EXPECT_EQ(r.sha256, sha256_file(file_)) << foreign;
    }
    EXPECT_EQ(test::slurp(cache_), foreign) << "a file that is not a hash cache was overwritten";
  }
  // This cache's own file with a damaged entry, or of another version: rewritten.
  for (const std::string bad : {R"({"format":"airalign-checkpoint-hashes","version":1,
      "files":{"x":{"size":"big"}}})",
                                R"({"format":"airalign-checkpoint-hashes","version":999,"files":{}})"}) {
    test::write_file(cache_, bad);
    const auto r = checkpoint_sha256(file_);
    EXPECT_FALSE(r.from_cache) << bad;
    EXPECT_EQ(r.sha256, sha256_file(file_)) << bad;
    EXPECT_TRUE(checkpoint_sha256(file_).from_cache) << "the cache was not rewritten after: " << bad;
  }
  // An entry edited to another hash is taken at its word without verify, and found out with it.
  std::string text = test::slurp(cache_);
  const std::string real = sha256_file(file_);
  const auto at = text.find(real);
  ASSERT_NE(at, std::string::npos);
  text.replace(at, real.size(), std::string(64, '0'));
  test::write_file(cache_, text);
  EXPECT_EQ(checkpoint_sha256(file_).sha256, std::string(64, '0'));
  EXPECT_EQ(checkpoint_sha256(file_, true).sha256, real);
  EXPECT_EQ(checkpoint_sha256(file_).sha256, real) << "verify did not replace the wrong entry";
}

TEST_F(HashCache, AnUnwritableOrDisabledCacheStillHashes) {
  // The cache's folder is a file: nothing can be remembered.
  test::write_file(tmp_.path() / "blocker", "x");
  ::setenv("AIRALIGN_HASH_CACHE", (tmp_.path() / "blocker" / "hashes.json").c_str(), 1);
  for (int i = 0; i < 2; ++i) {
    const auto r = checkpoint_sha256(file_);
    EXPECT_FALSE(r.from_cache);
    EXPECT_EQ(r.sha256, sha256_file(file_));
  }
  ::setenv("AIRALIGN_HASH_CACHE", "off", 1);
  EXPECT_TRUE(hash_cache_path().empty());
  EXPECT_FALSE(checkpoint_sha256(file_).from_cache);
  EXPECT_FALSE(checkpoint_sha256(file_).from_cache);
}

TEST_F(HashCache, AJustWrittenFileIsNotRemembered) {
  // Within the settling time a same-tick rewrite could keep the identity: such a file is hashed every time.
  test::write_file(file_, "fresh");
  EXPECT_FALSE(checkpoint_sha256(file_).from_cache);
  EXPECT_FALSE(checkpoint_sha256(file_).from_cache);
}

// A file stamped ahead of the clock (a companion computer without a real-time clock starts behind its files): a
// write now would stamp it earlier, so its hash is remembered (it was rehashed at every start).
TEST_F(HashCache, AFileStampedAheadOfTheClockIsRemembered) {
  test::write_file(file_, "from the future");
  fs::last_write_time(file_, fs::file_time_type::clock::now() + std::chrono::hours(24));
  EXPECT_FALSE(checkpoint_sha256(file_).from_cache);
  const auto r = checkpoint_sha256(file_);
  EXPECT_TRUE(r.from_cache);
  EXPECT_EQ(r.sha256, sha256_file(file_));
}

TEST_F(HashCache, AMissingFileIsAnErrorNamingIt) {
  test::expect_error([&] { checkpoint_sha256(tmp_.path() / "absent.safetensors"); }, "",
                     {"absent.safetensors", "cannot stat"});
}

}  // namespace
}  // namespace airalign
