// The upload zip (docs/pairuav.md §7): read back with libzip, an independent reader of what we wrote.
#include "airalign/eval/submission.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "test_util.h"

#if AIRALIGN_HAVE_LIBZIP
#include <zip.h>
#endif

namespace airalign::eval {
namespace {

#if AIRALIGN_HAVE_LIBZIP
struct ZipEntry {
  std::string name, content;
};

std::vector<ZipEntry> read_zip(const std::string& path) {
  int err = 0;
  zip_t* za = zip_open(path.c_str(), ZIP_RDONLY | ZIP_CHECKCONS, &err);
  if (!za) throw std::runtime_error("cannot open zip " + path);
  std::vector<ZipEntry> out;
  zip_int64_t n = zip_get_num_entries(za, 0);
  for (zip_int64_t i = 0; i < n; ++i) {
    zip_stat_t st;
    zip_stat_index(za, i, 0, &st);
    ZipEntry e;
    e.name = zip_get_name(za, i, 0);
    e.content.resize(st.size);
    zip_file_t* f = zip_fopen_index(za, i, 0);
    zip_int64_t got = zip_fread(f, e.content.data(), st.size);
    zip_fclose(f);
    if (got != static_cast<zip_int64_t>(st.size)) throw std::runtime_error("short read");
    out.push_back(e);
  }
  zip_close(za);
  return out;
}

TEST(Submission, OneEntryNamedResultTxtWithTheSameBytes) {
  test::TempDir dir;
  std::string txt = dir.str("result.txt"), zip = dir.str("submission.zip");
  std::string content;
  for (int i = 0; i < 5000; ++i) content += fmt::format("{:.6f} {:.6f}\n", i * 0.37 - 180, -132 + i * 0.05);
  write_file_atomic(txt, content);
  write_submission_zip(zip, txt, 5000);
  auto entries = read_zip(zip);
  ASSERT_EQ(entries.size(), 1u);
  EXPECT_EQ(entries[0].name, "result.txt");
  EXPECT_EQ(entries[0].content, content);
  EXPECT_LT(std::filesystem::file_size(zip), content.size());  // deflated
  EXPECT_EQ(test::count_files(dir.path()), 2u);                // no temp file left
}

TEST(Submission, EntryIsAtTheRootWhateverTheSourcePath) {
  test::TempDir dir;
  std::filesystem::create_directories(dir.path() / "run" / "pred");
  std::string txt = dir.str("run/pred/preds_v2.txt"), zip = dir.str("up.zip");
  write_file_atomic(txt, "0.000000 0.000000\n");
  write_submission_zip(zip, txt);
  auto entries = read_zip(zip);
  ASSERT_EQ(entries.size(), 1u);
  EXPECT_EQ(entries[0].name, "result.txt");
}

TEST(Submission, ReplacesAnExistingZip) {
  test::TempDir dir;
  std::string txt = dir.str("result.txt"), zip = dir.str("submission.zip");
  write_file_atomic(zip, "old bytes, not a zip");
  write_file_atomic(txt, "1 2\n");
  write_submission_zip(zip, txt);
  auto entries = read_zip(zip);
  ASSERT_EQ(entries.size(), 1u);
  EXPECT_EQ(entries[0].content, "1 2\n");
}

TEST(Submission, MalformedResultGivesNoZip) {
  test::TempDir dir;
  std::string txt = dir.str("result.txt"), zip = dir.str("submission.zip");
  write_file_atomic(txt, "1 2\n3 4x\n");
  try {
    write_submission_zip(zip, txt);
    FAIL() << "zipped a malformed result.txt";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(":2: field 2: trailing characters"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(std::filesystem::exists(zip));
  write_file_atomic(txt, "1 2\n3 4\n");
  EXPECT_THROW(write_submission_zip(zip, txt, 3), Error);  // wrong row count
  EXPECT_FALSE(std::filesystem::exists(zip));
  write_file_atomic(txt, "");
  EXPECT_THROW(write_submission_zip(zip, txt), Error);  // empty
  EXPECT_THROW(write_submission_zip(zip, dir.str("missing.txt")), Error);
  EXPECT_EQ(test::count_files(dir.path()), 1u);
  EXPECT_THROW(write_submission_zip(dir.str("no/such/dir/s.zip"), txt), Error);
}
#else
TEST(Submission, FailsClearlyWithoutLibzip) {
  test::TempDir dir;
  std::string txt = dir.str("result.txt");
  write_file_atomic(txt, "1 2\n");
  EXPECT_THROW(write_submission_zip(dir.str("s.zip"), txt), Error);
}
#endif

}  // namespace
}  // namespace airalign::eval
