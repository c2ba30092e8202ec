// File helpers: whole-file reads with clear errors, and atomic writes (temp file in the same folder + fsync +
// rename), so that a reader never sees a half-written output and an interrupted job leaves no partial file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <string_view>

namespace airalign {

namespace fs = std::filesystem;

std::string read_file(const fs::path& path);

// Writes `bytes` to `path` atomically.
void write_file_atomic(const fs::path& path, std::string_view bytes);

// Streams into a temp file next to `path`; commit() flushes, fsyncs and renames it into place. Destroying an
// uncommitted AtomicFile removes the temp file, so an exception mid-write leaves nothing behind. A `path` that is a
// symbolic link is written through (the target replaced, the link kept); a character device or FIFO (/dev/stdout, a
// pipe) is written straight into, not replaced by a plain file; a folder, block device or socket is refused.
class AtomicFile {
 public:
  explicit AtomicFile(fs::path path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  std::ostream& stream() { return out_; }
  const fs::path& temp_path() const { return tmp_; }
  void commit();

 private:
  fs::path path_;
  fs::path tmp_;
  std::ofstream out_;
  bool committed_ = false;
  bool direct_ = false;  // a device or FIFO written in place
};

// A unique temp name beside `path` (same folder, so rename() is atomic): ".<name>.tmp.<pid>.<n>.<t>.<host>", where
// <name> is temp_stem(path's file name) and <host> at most 64 characters, so the temp name stays within 255 bytes.
fs::path temp_path_for(const fs::path& path);
// A file name as temp names carry it: itself up to 120 bytes, else its first 64 bytes, "~" and a 64-bit hash of it in
// hex (the same every time, so that a stale temp of that name is found).
std::string temp_stem(const std::string& name);
// The <host> part: gethostname with characters other than [A-Za-z0-9-] replaced by '_'. A temp file is removed as
// stale only when it carries this host's tag and its writer's pid is gone.
std::string temp_host_tag();
// Whether the file `name` is a temp file temp_path_for made for a file named `target_name` by a process of this
// host that no longer exists: a killed writer's leftover, safe to remove. Another host's temps (a folder shared by a
// cluster job) and a live process's are not.
bool is_stale_temp(const std::string& name, const std::string& target_name);
// Whether `pid` names no process of this host (a killed writer's), and is not this process: what is_stale_temp asks
// of the pid in a temp's name.
bool local_process_gone(long pid);

// One writer per folder, held while the object lives (flock, released on close). acquire(): LOCK_EX | LOCK_NB on
// DIR/.lock, failing with `busy` when another process holds it (and naming the file when it cannot be created): run
// and ablation folders. wait_for(): a blocking LOCK_EX on the folder itself, which leaves no file in it (a feature
// store while its manifest is made); a file system without flock gives no lock, which is logged.
class FolderLock {
 public:
  FolderLock() = default;
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;
  ~FolderLock();
  void acquire(const fs::path& dir, const std::string& busy);
  void wait_for(const fs::path& dir);

 private:
  int fd_ = -1;
};

// fsync a file or folder by path; errors are reported, not ignored.
void fsync_path(const fs::path& path, bool directory);

// Hex SHA-256 of a file's content (streamed; 3.8 GB checkpoints are fine).
std::string sha256_file(const fs::path& path);
std::string sha256_bytes(std::string_view bytes);

}  // namespace airalign
