#include "airalign/data/folder_listing.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <string_view>

#include "airalign/common/error.h"

namespace airalign::data::detail {

namespace {

int64_t ns_of(const struct timespec& t) {
  return static_cast<int64_t>(t.tv_sec) * 1000000000LL + t.tv_nsec;
}

bool ends_with(std::string_view s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

Listing list_folder(const std::string& dir) {
  Listing L;
  DIR* d = ::opendir(dir.c_str());
  if (!d) {
    L.error = errno;
    return L;
  }
  int dfd = ::dirfd(d);
  errno = 0;
  while (dirent* e = ::readdir(d)) {
    std::string name = e->d_name;
    if (name == "." || name == "..") continue;
    bool hidden = name[0] == '.';
    bool json = ends_with(name, ".json");
    bool need_stat = json || e->d_type == DT_UNKNOWN || e->d_type == DT_LNK || e->d_type == DT_DIR;
    struct stat st {};
    bool have = need_stat && ::fstatat(dfd, e->d_name, &st, 0) == 0;
    bool is_dir = have ? S_ISDIR(st.st_mode) : e->d_type == DT_DIR;
    bool is_reg = have && S_ISREG(st.st_mode);
    if (hidden) {
      L.ignored.push_back({name, "hidden"});
    } else if (is_dir) {
      L.dirs.push_back(name);
    } else if (json && is_reg) {
      L.json.push_back({name, static_cast<int64_t>(st.st_size), ns_of(st.st_mtim), ns_of(st.st_ctim)});
    } else if (json) {
      L.ignored.push_back({name, have ? "not a regular file" : "cannot stat (dangling link?)"});
    } else {
      L.ignored.push_back({name, "not a .json file"});
    }
    errno = 0;
  }
  if (errno != 0) L.error = errno;
  ::closedir(d);
  std::sort(L.json.begin(), L.json.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
  std::sort(L.dirs.begin(), L.dirs.end());
  std::sort(L.ignored.begin(), L.ignored.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
  return L;
}

Fingerprint fingerprint(const std::vector<FileEntry>& files) {
  Fingerprint fp;
  uint64_t h = fnv1a(nullptr, 0);
  for (const auto& f : files) {
    h = fnv1a(f.name.data(), f.name.size() + 1, h);  // + the terminating NUL: names cannot run together
    int64_t v[3] = {f.size, f.mtime_ns, f.ctime_ns};
    h = fnv1a(v, sizeof v, h);
    fp.bytes += static_cast<uint64_t>(f.size);
  }
  fp.files = files.size();
  fp.hash = h;
  return fp;
}

DirStat stat_dir(const std::string& abs, const std::string& rel) {
  DirStat d;
  d.rel = rel;
  struct stat st {};
  if (::stat(abs.c_str(), &st) == 0 && S_ISDIR(st.st_mode)) {
    d.exists = true;
    d.mtime_ns = ns_of(st.st_mtim);
    d.ctime_ns = ns_of(st.st_ctim);
  }
  return d;
}

bool is_regular_file(const std::string& abs) {
  struct stat st {};
  return ::stat(abs.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

std::string read_small_file(int dir_fd, const std::string& name, const std::string& path) {
  int fd = ::openat(dir_fd, name.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail("{}: cannot open for reading: {}", path, std::strerror(errno));
  std::string s;
  char buf[8192];
  while (true) {
    ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR) continue;
      int err = errno;
      ::close(fd);
      fail("{}: read error: {}", path, std::strerror(err));
    }
    if (n == 0) break;
    s.append(buf, static_cast<size_t>(n));
    if (s.size() > (1u << 20)) {
      ::close(fd);
      fail("{}: larger than 1 MiB: not a label file", path);
    }
  }
  ::close(fd);
  return s;
}

DirFd::DirFd(const std::string& path) : fd(::open(path.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC)) {}

DirFd::~DirFd() {
  if (fd >= 0) ::close(fd);
}

std::string join_rel(const std::string& a, const std::string& b) {
  if (a.empty()) return b;
  if (b.empty()) return a;
  return a + "/" + b;
}

std::string parent_of(const std::string& rel) {
  auto p = rel.find_last_of('/');
  return p == std::string::npos ? "" : rel.substr(0, p);
}

std::string base_of(const std::string& rel) {
  auto p = rel.find_last_of('/');
  return p == std::string::npos ? rel : rel.substr(p + 1);
}

std::string scene_folder(const std::string& split_dir, const std::string& scene) {
  return scene == "." ? split_dir : split_dir + "/" + scene;
}

std::string errno_text(int e) {
  return std::strerror(e);
}

}  // namespace airalign::data::detail
