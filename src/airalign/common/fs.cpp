#include "airalign/common/fs.h"

#include <fcntl.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/config.h"

#if AIRALIGN_HAVE_OPENSSL
#include <openssl/evp.h>
#endif

namespace airalign {

std::string read_file(const fs::path& path) {
  // open(2) + fstat rather than a stream: a folder "opens" as a stream and reads as empty, and a device such as
  // /dev/zero never ends; both are refused here, naming the file. The buffer is sized by the file's real size.
  // O_NONBLOCK: a FIFO must not block the open (no writer may ever come); it has no effect on regular files.
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) fail("{}: cannot open for reading: {}", path.string(), std::strerror(errno));
  struct FdCloser {
    int fd;
    ~FdCloser() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) fail("{}: cannot stat: {}", path.string(), std::strerror(errno));
  if (S_ISDIR(st.st_mode)) fail("{}: is a directory, not a file", path.string());
  if (!S_ISREG(st.st_mode)) fail("{}: not a regular file (a device, pipe or socket)", path.string());
  std::string s;
  try {
    s.resize(static_cast<size_t>(st.st_size));
  } catch (const std::bad_alloc&) {
    fail("{}: file of {} bytes does not fit in memory", path.string(), st.st_size);
  }
  size_t got = 0;
  while (got < s.size()) {
    ssize_t r = ::read(fd, s.data() + got, s.size() - got);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) fail("{}: read error: {}", path.string(), std::strerror(errno));
    if (r == 0) break;  // the file shrank while being read
    got += static_cast<size_t>(r);
  }
  s.resize(got);
  return s;
}

std::string temp_host_tag() {
  char h[256] = {0};
  if (::gethostname(h, sizeof h - 1) != 0 || !h[0]) return "localhost";
  std::string s(h);
  for (auto& c : s)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-') c = '_';
  return s;
}

std::string temp_stem(const std::string& name) {
  // A name near the 255-byte limit leaves no room for the temp suffix (pid, counter, time, host): its head and a hash
  // of the whole name stand in for it, the same every time, so that stale temps are still found.
  if (name.size() <= 120) return name;
  uint64_t h = 1469598103934665603ull;  // FNV-1a: stable, and there without OpenSSL (sha256_bytes needs it)
  for (unsigned char c : name) h = (h ^ c) * 1099511628211ull;
  return fmt::format("{}~{:016x}", name.substr(0, 64), h);
}

fs::path temp_path_for(const fs::path& path) {
  static std::atomic<uint64_t> counter{0};
  static const std::string host = temp_host_tag();
  auto now = std::chrono::steady_clock::now().time_since_epoch().count();
  auto name = fmt::format(".{}.tmp.{}.{}.{}.{}", temp_stem(path.filename().string()), ::getpid(), counter++,
                          now % 1000000, host.substr(0, 64));
  return path.parent_path() / name;
}

bool is_stale_temp(const std::string& name, const std::string& target_name) {
  static const std::string host = temp_host_tag();
  const std::string prefix = "." + temp_stem(target_name) + ".tmp.";
  const std::string suffix = "." + host.substr(0, 64);
  if (name.size() <= prefix.size() + suffix.size() || name.compare(0, prefix.size(), prefix) != 0 ||
      name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0)
    return false;
  // Only this host's temps whose writer is gone: another host's pid means nothing here, and a live writer (or a pid
  // now reused) keeps its file.
  char* endp = nullptr;
  const long pid = std::strtol(name.c_str() + prefix.size(), &endp, 10);
  if (!endp || *endp != '.') return false;
  return local_process_gone(pid);
}

bool local_process_gone(long pid) {
  return pid > 0 && pid != ::getpid() && ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH;
}

namespace {

// Removes the temp files of `path` that a killed writer on this host left (is_stale_temp).
void remove_stale_temps(const fs::path& path) {
  const std::string target = path.filename().string();
  std::error_code ec;
  auto dir = path.parent_path().empty() ? fs::path(".") : path.parent_path();
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (!is_stale_temp(it->path().filename().string(), target)) continue;
    std::error_code rm;
    fs::remove(it->path(), rm);
  }
}

}  // namespace

void fsync_path(const fs::path& path, bool directory) {
  int fd = ::open(path.empty() ? "." : path.c_str(), directory ? (O_RDONLY | O_DIRECTORY) : O_RDONLY);
  if (fd < 0) fail("{}: cannot open to sync: {}", path.string(), std::strerror(errno));
  int rc = ::fsync(fd);
  int err = errno;
  ::close(fd);
  // Some file systems refuse fsync on directories (EINVAL); the data itself was synced already.
  if (rc != 0 && !(directory && (err == EINVAL || err == EBADF)))
    fail("{}: fsync failed: {}", path.string(), std::strerror(err));
}

namespace {

// Where an output named `path` goes. A symbolic link is written through (its target replaced atomically, the link
// kept); a character device or a FIFO (/dev/stdout, /dev/null, a pipe) is written straight into, since renaming
// over it would replace the node with a plain file; a folder, a block device or a socket is refused.
fs::path destination_of(const fs::path& path, bool& direct) {
  direct = false;
  {
    // What the name finally opens, links followed by the kernel: /dev/stdout is a link to /proc/self/fd/1, whose
    // "target" for a pipe is the text "pipe:[N]", no path to follow by hand; opened by name it is the pipe.
    std::error_code ec;
    const auto st = fs::status(path, ec);
    if (!ec && (st.type() == fs::file_type::character || st.type() == fs::file_type::fifo)) {
      direct = true;
      return path;
    }
  }
  fs::path p = path;
  for (int hops = 0;; ++hops) {
    std::error_code ec;
    const auto st = fs::symlink_status(p, ec);
    if (ec || st.type() == fs::file_type::not_found || st.type() == fs::file_type::regular) return p;
    if (st.type() == fs::file_type::symlink) {
      if (hops >= 40) fail("{}: too many levels of symbolic links", path.string());
      const fs::path target = fs::read_symlink(p, ec);
      if (ec) fail("{}: cannot read the symbolic link: {}", path.string(), ec.message());
      p = target.is_absolute() ? target : p.parent_path() / target;
      continue;
    }
    if (st.type() == fs::file_type::character || st.type() == fs::file_type::fifo) {
      direct = true;
      return p;
    }
    const char* kind = st.type() == fs::file_type::directory ? "a folder"
                       : st.type() == fs::file_type::block   ? "a block device"
                       : st.type() == fs::file_type::socket  ? "a socket"
                                                             : "not a regular file";
    fail("{}: is {}: refusing to write an output over it", path.string(), kind);
  }
}

}  // namespace

FolderLock::~FolderLock() {
  if (fd_ >= 0) ::close(fd_);
}

void FolderLock::acquire(const fs::path& dir, const std::string& busy) {
  const auto path = (dir / ".lock").string();
  fd_ = ::open(path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  if (fd_ < 0) fail("{}: cannot create: {}", path, std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) fail("{}", busy);
}

void FolderLock::wait_for(const fs::path& dir) {
  fd_ = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd_ < 0) fail("{}: cannot open the folder: {}", dir.string(), std::strerror(errno));
  if (::flock(fd_, LOCK_EX) != 0)
    spdlog::debug("{}: no flock on this file system ({}): writers started at once are not serialised", dir.string(),
                  std::strerror(errno));
}

AtomicFile::AtomicFile(fs::path path) : path_(std::move(path)) {
  const fs::path named = path_;
  path_ = destination_of(named, direct_);
  if (direct_) {  // a device or a pipe: no temp, nothing to rename
    tmp_ = path_;
    out_.open(path_, std::ios::binary);
    if (!out_) fail("{}: cannot open for writing: {}", named.string(), std::strerror(errno));
    return;
  }
  tmp_ = temp_path_for(path_);
  remove_stale_temps(path_);
  out_.open(tmp_, std::ios::binary | std::ios::trunc);
  if (!out_) fail("{}: cannot create temp file {}: {}", named.string(), tmp_.string(), std::strerror(errno));
}

AtomicFile::~AtomicFile() {
  if (!committed_ && !direct_) {
    out_.close();
    std::error_code ec;
    fs::remove(tmp_, ec);
  }
}

void AtomicFile::commit() {
  out_.flush();
  if (!out_) fail("{}: write failed (disk full?)", path_.string());
  out_.close();
  if (direct_) {
    if (!out_) fail("{}: write failed", path_.string());
    committed_ = true;
    return;
  }
  fsync_path(tmp_, false);
  std::error_code ec;
  fs::rename(tmp_, path_, ec);
  if (ec) fail("{}: cannot move temp file into place: {}", path_.string(), ec.message());
  committed_ = true;
  fsync_path(path_.parent_path(), true);
}

void write_file_atomic(const fs::path& path, std::string_view bytes) {
  AtomicFile f(path);
  f.stream().write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  f.commit();
}

#if AIRALIGN_HAVE_OPENSSL
namespace {
struct Sha256 {
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  Sha256() {
    if (!ctx || EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr) != 1) fail("SHA-256: OpenSSL init failed");
  }
  ~Sha256() { EVP_MD_CTX_free(ctx); }
  void update(const void* p, size_t n) {
    if (EVP_DigestUpdate(ctx, p, n) != 1) fail("SHA-256: OpenSSL update failed");
  }
  std::string hex() {
    unsigned char md[EVP_MAX_MD_SIZE];
    unsigned int len = 0;
    if (EVP_DigestFinal_ex(ctx, md, &len) != 1) fail("SHA-256: OpenSSL final failed");
    std::string out;
    for (unsigned i = 0; i < len; ++i) out += fmt::format("{:02x}", md[i]);
    return out;
  }
};
}  // namespace

std::string sha256_file(const fs::path& path) {
  // A device (/dev/zero never ends) or a FIFO (its open blocks until a writer comes) is refused before it is opened.
  std::error_code ec;
  if (!fs::is_regular_file(path, ec))
    fail("{}: {}", path.string(),
         fs::exists(path, ec) ? "not a regular file (a device, pipe or folder cannot be hashed)" : "no such file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail("{}: cannot open for hashing: {}", path.string(), std::strerror(errno));
  Sha256 h;
  std::vector<char> buf(1 << 22);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    if (in.gcount() > 0) h.update(buf.data(), static_cast<size_t>(in.gcount()));
  }
  if (in.bad()) fail("{}: read error while hashing", path.string());
  return h.hex();
}

std::string sha256_bytes(std::string_view bytes) {
  Sha256 h;
  h.update(bytes.data(), bytes.size());
  return h.hex();
}
#else
std::string sha256_file(const fs::path& path) {
  fail("{}: cannot hash: this build has no OpenSSL (install libssl-dev and rebuild)", path.string());
}
std::string sha256_bytes(std::string_view) {
  fail("cannot hash: this build has no OpenSSL");
}
#endif

}  // namespace airalign
