// The atomic writer's destination (common/fs.h): a symbolic link is written through, a device or FIFO is written
// into, never replaced by a plain file (renaming over /dev/full or /dev/stdout made them plain files), and a folder is
// refused untouched.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <unistd.h>

#include <filesystem>
#include <string>
#include <thread>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "test_util.h"

namespace airalign {
namespace {

TEST(AtomicFile, ALinkIsWrittenThroughAndKept) {
  test::TempDir d;
  fs::create_directories(d.path() / "sub");
  test::write_file(d.path() / "sub" / "target.txt", "old");
  fs::create_symlink("sub/target.txt", d.path() / "link.txt");  // relative to the link's folder
  write_file_atomic(d.path() / "link.txt", "new");
  EXPECT_TRUE(fs::is_symlink(d.path() / "link.txt"));
  EXPECT_EQ(test::slurp(d.path() / "sub" / "target.txt"), "new");
  EXPECT_EQ(test::count_files(d.path() / "sub"), 1u);  // no temp left beside the target
  // A link to a link, and a dangling one (its target is made, as a shell redirection does).
  fs::create_symlink("link.txt", d.path() / "link2.txt");
  write_file_atomic(d.path() / "link2.txt", "newer");
  EXPECT_EQ(test::slurp(d.path() / "sub" / "target.txt"), "newer");
  fs::create_symlink("sub/made.txt", d.path() / "dangling.txt");
  write_file_atomic(d.path() / "dangling.txt", "made");
  EXPECT_TRUE(fs::is_symlink(d.path() / "dangling.txt"));
  EXPECT_EQ(test::slurp(d.path() / "sub" / "made.txt"), "made");
  // A loop is an error naming the path.
  fs::create_symlink("loop_b", d.path() / "loop_a");
  fs::create_symlink("loop_a", d.path() / "loop_b");
  test::expect_error([&] { write_file_atomic(d.path() / "loop_a", "x"); }, "",
                     {"loop_a", "too many levels of symbolic links"});
}

TEST(AtomicFile, AFifoOrDeviceIsWrittenIntoNotReplaced) {
  test::TempDir d;
  const auto fifo = d.path() / "pipe";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  std::string got;
  std::thread reader([&] { got = test::slurp(fifo); });
  write_file_atomic(fifo, "through the pipe");
  reader.join();
  EXPECT_EQ(got, "through the pipe");
  EXPECT_EQ(fs::symlink_status(fifo).type(), fs::file_type::fifo);
  EXPECT_EQ(test::count_files(d.path()), 0u);  // no temp file, no plain file (count_files counts regular ones)
  // A character device of its own (the null device's numbers; only where this process may make one, as root).
  const auto dev = d.path() / "null";
  if (::mknod(dev.c_str(), S_IFCHR | 0666, makedev(1, 3)) == 0) {
    write_file_atomic(dev, "gone");
    EXPECT_EQ(fs::symlink_status(dev).type(), fs::file_type::character);
  }
  // The full device's numbers (a node of its own, never the machine's /dev/full): the write fails and says so.
  const auto full = d.path() / "full";
  if (::mknod(full.c_str(), S_IFCHR | 0666, makedev(1, 7)) == 0) {
    test::expect_error([&] { write_file_atomic(full, std::string(1 << 16, 'x')); }, full.string(), {"failed"});
    EXPECT_EQ(fs::symlink_status(full).type(), fs::file_type::character);
  }
}

// An anonymous pipe by its /proc name, directly or through a link as /dev/stdout is one: `--out /dev/stdout | cat`
// failed, the link's target being the text "pipe:[N]" and no path ("cannot create temp file /proc/self/fd/.pipe:[N]").
TEST(AtomicFile, AnAnonymousPipeIsWrittenIntoByItsProcName) {
  int fds[2];
  ASSERT_EQ(::pipe(fds), 0);
  const std::string proc = "/proc/self/fd/" + std::to_string(fds[1]);
  test::TempDir d;
  fs::create_symlink(proc, d.path() / "stdout");  // as /dev/stdout -> /proc/self/fd/1
  write_file_atomic(proc, "direct;");
  write_file_atomic(d.path() / "stdout", "linked");
  ::close(fds[1]);
  std::string got;
  char buf[64];
  for (ssize_t n; (n = ::read(fds[0], buf, sizeof buf)) > 0;) got.append(buf, static_cast<size_t>(n));
  ::close(fds[0]);
  EXPECT_EQ(got, "direct;linked");
  EXPECT_TRUE(fs::is_symlink(d.path() / "stdout"));
  EXPECT_EQ(test::count_files(d.path()), 0u);
}

TEST(AtomicFile, AFolderIsRefusedUntouched) {
  test::TempDir d;
  fs::create_directories(d.path() / "out");
  test::write_file(d.path() / "out" / "keep.txt", "keep");
  test::expect_error([&] { write_file_atomic(d.path() / "out", "x"); }, "", {"out: is a folder"});
  EXPECT_EQ(test::slurp(d.path() / "out" / "keep.txt"), "keep");
  EXPECT_EQ(test::count_files(d.path()), 0u);
}

// A name near the 255-byte limit: its temp name is shortened the same way every time (it went past the limit and the
// write failed with "File name too long").
TEST(AtomicFile, ANameNearTheLengthLimitIsWritten) {
  test::TempDir d;
  const std::string name(250, 'a');
  write_file_atomic(d.path() / name, "long");
  EXPECT_EQ(test::slurp(d.path() / name), "long");
  EXPECT_EQ(test::count_files(d.path()), 1u);
  EXPECT_LE(temp_path_for(d.path() / name).filename().string().size(), 255u);
  EXPECT_EQ(temp_stem(name), temp_stem(name));
  EXPECT_NE(temp_stem(name), temp_stem(std::string(249, 'a') + "b"));
  EXPECT_EQ(temp_stem("short.json"), "short.json");
}

}  // namespace
}  // namespace airalign
