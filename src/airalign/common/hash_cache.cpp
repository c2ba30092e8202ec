#include "airalign/common/hash_cache.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <optional>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"

namespace airalign {

namespace {

using nlohmann::json;
constexpr const char* kFormat = "airalign-checkpoint-hashes";
constexpr int kVersion = 1;
constexpr size_t kMaxEntries = 256;  // the oldest entries go first beyond this

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

bool is_hex_sha256(const std::string& s) {
  return s.size() == 64 &&
         std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

json identity_json(const FileIdentity& id) {
  return {{"size", id.size},
          {"inode", id.inode},
          {"device", id.device},
          {"mtime_ns", id.mtime_ns},
          {"ctime_ns", id.ctime_ns}};
}

// An entry's identity, or nullopt when it is malformed (a hand-edited or damaged cache entry is ignored).
std::optional<FileIdentity> entry_identity(const json& e) {
  try {
    FileIdentity id;
    id.size = e.at("size").get<uint64_t>();
    id.inode = e.at("inode").get<uint64_t>();
    id.device = e.at("device").get<uint64_t>();
    id.mtime_ns = e.at("mtime_ns").get<int64_t>();
    id.ctime_ns = e.at("ctime_ns").get<int64_t>();
    if (!e.at("sha256").is_string() || !is_hex_sha256(e.at("sha256").get<std::string>())) return std::nullopt;
    return id;
  } catch (const json::exception&) {
    return std::nullopt;
  }
}

// Whether the file at the cache's path may be replaced: absent, or a JSON object of this cache's format (any
// version, entries valid or not). Anything else may be someone's file (AIRALIGN_HASH_CACHE mistyped): never
// overwritten.
enum class CacheFile { Absent, Ours, Foreign };

// The cache's entries; an absent file is empty, a foreign or unreadable one, or one of another version, is empty
// with a warning (when `warn`).
json read_cache(const fs::path& cache, CacheFile* kind = nullptr, bool warn = true) {
  std::error_code ec;
  CacheFile k = CacheFile::Absent;
  json files = json::object();
  if (fs::exists(cache, ec)) {
    k = CacheFile::Foreign;
    std::string problem;
    try {
      json doc = json::parse(read_file(cache));
      if (doc.is_object() && doc.value("format", "") == kFormat) {
        k = CacheFile::Ours;
        if (doc.value("version", 0) == kVersion && doc.contains("files") && doc.at("files").is_object())
          files = doc.at("files");
        else if (warn)
          spdlog::warn("{}: a checkpoint-hash cache of another version: ignored (rewritten on the next hash)",
                       cache.string());
      } else {
        problem = "JSON, but not of this cache's format";
      }
    } catch (const std::exception& e) {
      problem = e.what();
      // A parser's message quotes the bytes it stopped at: a binary file's would go to the terminal raw.
      for (char& c : problem)
        if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7F) c = '?';
    }
    if (k == CacheFile::Foreign && warn)
      spdlog::warn(
          "{}: not an airalign checkpoint-hash cache ({}): ignored and left as it is, so the checkpoint is hashed in "
          "full at every start; remove the file, or point AIRALIGN_HASH_CACHE at another one",
          cache.string(), problem);
  }
  if (kind) *kind = k;
  return files;
}

// Adds `key` -> entry under an exclusive lock (concurrent starts each add their own file); failures only warn.
void remember(const fs::path& cache, const std::string& key, const FileIdentity& id, const std::string& sha) {
  try {
    std::error_code ec;
    fs::create_directories(cache.parent_path(), ec);
    const std::string lock_path = cache.string() + ".lock";
    const int fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) fail("cannot open {}: {}", lock_path, std::strerror(errno));
    struct Unlock {
      int fd;
      ~Unlock() { ::close(fd); }  // closing releases the flock
    } unlock{fd};
    if (::flock(fd, LOCK_EX) != 0) fail("cannot lock {}: {}", lock_path, std::strerror(errno));
    CacheFile kind = CacheFile::Absent;
    json files = read_cache(cache, &kind, /*warn=*/false);  // the lookup before the hash has warned already
    if (kind == CacheFile::Foreign) return;
    json e = identity_json(id);
    e["sha256"] = sha;
    e["hashed_unix"] =
        std::chrono::duration_cast<std::chrono::seconds>(std::chrono::system_clock::now().time_since_epoch()).count();
    files[key] = e;
    if (files.size() > kMaxEntries) {
      std::vector<std::pair<int64_t, std::string>> by_age;
      for (auto it = files.begin(); it != files.end(); ++it)
        by_age.emplace_back(it->is_object() ? it->value("hashed_unix", int64_t{0}) : 0, it.key());
      std::sort(by_age.begin(), by_age.end());
      for (size_t i = 0; i + kMaxEntries < by_age.size(); ++i) files.erase(by_age[i].second);
    }
    const json doc = {{"format", kFormat}, {"version", kVersion}, {"files", files}};
    write_file_atomic(cache, doc.dump(1) + "\n");
  } catch (const std::exception& e) {
    spdlog::warn("{}: cannot remember the checkpoint hash ({}); the next start hashes the file again", cache.string(),
                 e.what());
  }
}

}  // namespace

FileIdentity file_identity(const fs::path& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) fail("{}: cannot stat: {}", path.string(), std::strerror(errno));
  FileIdentity id;
  id.size = static_cast<uint64_t>(st.st_size);
  id.inode = static_cast<uint64_t>(st.st_ino);
  id.device = static_cast<uint64_t>(st.st_dev);
  id.mtime_ns = static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec;
  id.ctime_ns = static_cast<int64_t>(st.st_ctim.tv_sec) * 1000000000 + st.st_ctim.tv_nsec;
  return id;
}

fs::path hash_cache_path() {
  if (const char* p = std::getenv("AIRALIGN_HASH_CACHE")) {
    const std::string s = p;
    if (s == "off" || s == "0" || s == "none") return {};
    if (!s.empty()) return s;
  }
  // XDG_CACHE_HOME counts only when absolute (the XDG specification: a relative one is ignored).
  const char* xdg = std::getenv("XDG_CACHE_HOME");
  if (xdg && *xdg == '/') return fs::path(xdg) / "airalign" / "checkpoint-sha256.json";
  const char* home = std::getenv("HOME");
  if (home && *home) return fs::path(home) / ".cache" / "airalign" / "checkpoint-sha256.json";
  static std::once_flag said;
  std::call_once(said, [] {
    spdlog::warn(
        "no checkpoint-hash cache: neither HOME nor an absolute XDG_CACHE_HOME is set (AIRALIGN_HASH_CACHE names "
        "one); the checkpoint is hashed in full at every start");
  });
  return {};
}

FileHash checkpoint_sha256(const fs::path& path, bool verify) {
  const auto t0 = std::chrono::steady_clock::now();
  const FileIdentity before = file_identity(path);
  const fs::path cache = hash_cache_path();
  std::error_code ec;
  const fs::path canon = fs::weakly_canonical(path, ec);
  const std::string key = (ec ? fs::absolute(path) : canon).string();
  std::string remembered;
  if (!cache.empty()) {
    const json files = read_cache(cache);
    if (files.contains(key)) {
      const json& e = files.at(key);
      const auto id = entry_identity(e);
      if (id && *id == before) remembered = e.at("sha256").get<std::string>();
    }
  }
  if (!remembered.empty() && !verify) {
    spdlog::debug("{}: SHA-256 from {} (size, times, inode and device unchanged)", path.string(), cache.string());
    return {remembered, true, seconds_since(t0)};
  }
  const int64_t started_ns =
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  FileHash r{sha256_file(path), false, 0};
  if (!remembered.empty() && remembered != r.sha256)
    spdlog::warn(
        "{}: its content changed behind unchanged size, times, inode and device (SHA-256 was {}, is {}): the "
        "cache entry is replaced",
        path.string(), remembered, r.sha256);
  // Remember only a hash of a file that did not change while it was read, and had settled before (see
  // kHashCacheSettleSeconds).
  // A file's times ahead of the clock by more than the settling time (a computer without a real-time clock,
  // whose clock starts behind the files'): a write now would stamp it with an earlier time, so it is safe too.
  const auto settle_ns = static_cast<int64_t>(kHashCacheSettleSeconds * 1e9);
  const int64_t newest = std::max(before.mtime_ns, before.ctime_ns);
  const bool settled = newest <= started_ns - settle_ns || newest > started_ns + settle_ns;
  if (!cache.empty() && settled && file_identity(path) == before)
    remember(cache, key, before, r.sha256);
  else if (!cache.empty() && !settled)
    spdlog::debug(
        "{}: written within {} s of now: its hash is not remembered (a same-tick rewrite could keep its "
        "identity)",
        path.string(), kHashCacheSettleSeconds);
  r.seconds = seconds_since(t0);
  return r;
}

}  // namespace airalign
