// Internal to data/: the file-system side of the PairUAV index: listing a split or scene folder, the fingerprint of
// its label files, folder stats for the cache, reading one label file. POSIX calls rather than std::filesystem:
// a scan touches every one of 2M label files, and one fstatat per entry in an open folder is what that costs.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "airalign/data/index_cache.h"

namespace airalign::data::detail {

struct FileEntry {
  std::string name;
  int64_t size = 0, mtime_ns = 0, ctime_ns = 0;
};

struct Ignored {
  std::string name, reason;
};

struct Listing {
  std::vector<FileEntry> json;    // regular *.json files, by name
  std::vector<std::string> dirs;  // sub-folders (top level: the scenes)
  std::vector<Ignored> ignored;
  int error = 0;  // errno of a failed opendir
};

// Lists a folder: label files (non-hidden *.json that are regular files, symlinks followed) with their stat, sub-
// folders, and the entries that are ignored (hidden entries such as macOS "._x.json", other files).
Listing list_folder(const std::string& dir);

// The fingerprint (index_cache.h) of a scene's label files, as list_folder gives them.
Fingerprint fingerprint(const std::vector<FileEntry>& files);

// The stat of a folder the image paths were resolved in: `abs` is stat'ed, `rel` is recorded.
DirStat stat_dir(const std::string& abs, const std::string& rel);

bool is_regular_file(const std::string& abs);

// Reads a (small) file whole: one openat in the scene folder (no path walk per file) and a read loop; a label
// file over 1 MiB is not one. `path` is for messages.
std::string read_small_file(int dir_fd, const std::string& name, const std::string& path);

// An open folder, closed on scope exit.
struct DirFd {
  int fd = -1;
  explicit DirFd(const std::string& path);
  ~DirFd();
  DirFd(const DirFd&) = delete;
  DirFd& operator=(const DirFd&) = delete;
};

// Relative paths with '/' only: "a" + "b" = "a/b", "" + "b" = "b".
std::string join_rel(const std::string& a, const std::string& b);
std::string parent_of(const std::string& rel);  // "" when there is none
std::string base_of(const std::string& rel);

// The folder of a scene: ROOT/<split>/<scene>, or the split folder itself for the scene ".".
std::string scene_folder(const std::string& split_dir, const std::string& scene);

std::string errno_text(int e);

}  // namespace airalign::data::detail
