#include "airalign/common/fs.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/config.h"

#if AIRALIGN_HAVE_OPENSSL
#include <openssl/evp.h>
#endif

namespace airalign {

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail("{}: cannot open for reading: {}", path.string(), std::strerror(errno));
  std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) fail("{}: read error", path.string());
  return s;
}

fs::path temp_path_for(const fs::path& path) {
  static std::atomic<uint64_t> counter{0};
  auto now = std::chrono::steady_clock::now().time_since_epoch().count();
  auto name = fmt::format(".{}.tmp.{}.{}.{}", path.filename().string(), ::getpid(), counter++, now % 1000000);
  return path.parent_path() / name;
}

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

AtomicFile::AtomicFile(fs::path path) : path_(std::move(path)), tmp_(temp_path_for(path_)) {
  out_.open(tmp_, std::ios::binary | std::ios::trunc);
  if (!out_) fail("{}: cannot create temp file {}: {}", path_.string(), tmp_.string(), std::strerror(errno));
}

AtomicFile::~AtomicFile() {
  if (!committed_) {
    out_.close();
    std::error_code ec;
    fs::remove(tmp_, ec);
  }
}

void AtomicFile::commit() {
  out_.flush();
  if (!out_) fail("{}: write failed (disk full?)", path_.string());
  out_.close();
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
std::string sha256_bytes(std::string_view) { fail("cannot hash: this build has no OpenSSL"); }
#endif

}  // namespace airalign
