// The checkpoint's SHA-256 without rereading it at every start. Every command that uses a π³ checkpoint identifies
// it by content (a fine-tune of the same size gives other features), and hashing the published 3.83 GB file takes
// seconds even from the page cache. So the hash is remembered, per file, with what identifies that file on disk:
// size, modification and status-change times (ns), inode and device. A later start that finds all of them equal
// takes the remembered hash; a file that differs in any of them is hashed again. `verify` (--verify-weights)
// always reads the whole file. The cache is a small JSON file (hash_cache_path()); when it cannot be read or
// written the hash is computed in full and a warning says why: the cache never changes a result, only its time.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

namespace airalign {

struct FileIdentity {
  uint64_t size = 0, inode = 0, device = 0;
  int64_t mtime_ns = 0, ctime_ns = 0;
  bool operator==(const FileIdentity& o) const {
    return size == o.size && inode == o.inode && device == o.device && mtime_ns == o.mtime_ns &&
           ctime_ns == o.ctime_ns;
  }
  bool operator!=(const FileIdentity& o) const { return !(*this == o); }
};
// stat() of `path` (following links); fails naming the file when it cannot be read.
FileIdentity file_identity(const std::filesystem::path& path);

// Where the remembered hashes live: $AIRALIGN_HASH_CACHE (a file path; "off" disables the cache), else
// $XDG_CACHE_HOME/airalign/checkpoint-sha256.json, else ~/.cache/airalign/checkpoint-sha256.json. Empty = off.
std::filesystem::path hash_cache_path();

struct FileHash {
  std::string sha256;
  bool from_cache = false;  // taken from the cache, the file unread
  double seconds = 0;       // spent here (a full hash, or the cache lookup)
};

// A file is remembered only once its modification and status-change times are this much older than the moment it
// is hashed: a write within the same timestamp tick as the one before it (tick: a few ms) would leave the identity
// unchanged, and a file that has not been written for a second is past that race.
inline constexpr double kHashCacheSettleSeconds = 1.0;

// The SHA-256 of `path`, from the cache when the file's identity is unchanged since it was hashed (and `verify` is
// false), else computed and remembered. A full hash whose result differs from a remembered one for the same
// identity is reported (the file's content changed behind unchanged metadata, or the cache was edited).
FileHash checkpoint_sha256(const std::filesystem::path& path, bool verify = false);

}  // namespace airalign
