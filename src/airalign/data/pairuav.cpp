// The PairUAV index: scan (or take from the cache) every scene folder of a split, resolve image paths, put the
// pairs in the official row order. Scene folders are scanned in parallel; every result lands in its scene's own
// slot, so the outcome does not depend on the thread count or timing.
#include "airalign/data/pairuav.h"

#include <dirent.h>
#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>
#include <unordered_map>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/progress.h"
#include "airalign/data/index_cache.h"
#include "airalign/data/labels.h"

namespace airalign::data {

using detail::DirStat;
using detail::Fingerprint;
using detail::kNoId;
using detail::SceneData;
using detail::ScenePair;

// ---- small public helpers -----------------------------------------------------------------------------------------

std::string split_name(Split s) {
  return s == Split::Train ? "train" : "test";
}

Split parse_split(const std::string& name) {
  if (name == "train") return Split::Train;
  if (name == "test") return Split::Test;
  usage_fail("unknown split \"{}\" (expected train or test)", name);
}

std::optional<int64_t> Pair::offset() const {
  if (frame_a < 1 || frame_b < 1) return std::nullopt;
  return frame_offset(frame_a, frame_b);
}

std::string PairIndex::path(const std::string& rel) const {
  return (fs::path(root) / rel).string();
}

std::vector<std::string> PairIndex::images() const {
  std::set<std::string> s;
  for (const auto& p : pairs) {
    s.insert(p.image_a);
    s.insert(p.image_b);
  }
  return {s.begin(), s.end()};
}

int64_t PairIndex::error_count() const {
  return std::count_if(problems.begin(), problems.end(), [](const Problem& p) { return p.is_error(); });
}

// ---- row order (docs/pairuav.md §5) ------------------------------------------------------------------------------------

namespace {

// The starter kit's key: (int of the first run of digits, or +inf; the string). Digits compare as numbers of any
// length (leading zeros dropped), as Python ints do.
struct OrderKey {
  std::string_view s;
  std::string_view digits;  // without leading zeros
  bool has_number = false;
};

OrderKey make_key(std::string_view s) {
  OrderKey k;
  k.s = s;
  size_t i = 0;
  while (i < s.size() && !(s[i] >= '0' && s[i] <= '9')) ++i;
  if (i == s.size()) return k;
  size_t j = i;
  while (j < s.size() && s[j] >= '0' && s[j] <= '9') ++j;
  while (i < j && s[i] == '0') ++i;
  k.has_number = true;
  k.digits = s.substr(i, j - i);
  return k;
}

// -1, 0, 1
int compare_keys(const OrderKey& a, const OrderKey& b) {
  if (a.has_number != b.has_number) return a.has_number ? -1 : 1;  // no number = +inf: last
  if (a.has_number) {
    if (a.digits.size() != b.digits.size()) return a.digits.size() < b.digits.size() ? -1 : 1;
    int c = a.digits.compare(b.digits);
    if (c != 0) return c < 0 ? -1 : 1;
  }
  int c = a.s.compare(b.s);  // char_traits<char> compares as unsigned char: code-point order for UTF-8
  return c < 0 ? -1 : (c > 0 ? 1 : 0);
}

}  // namespace

bool official_key_less(const std::string& a, const std::string& b) {
  return compare_keys(make_key(a), make_key(b)) < 0;
}

// ---- file system ------------------------------------------------------------------------------------------------

namespace {

int64_t ns_of(const struct timespec& t) {
  return static_cast<int64_t>(t.tv_sec) * 1000000000LL + t.tv_nsec;
}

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

bool ends_with(std::string_view s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// Lists a folder: label files (non-hidden *.json that are regular files, symlinks followed) with their stat, sub-
// folders, and the entries that are ignored (hidden entries such as macOS "._x.json", other files).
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
  uint64_t h = detail::fnv1a(nullptr, 0);
  for (const auto& f : files) {
    h = detail::fnv1a(f.name.data(), f.name.size() + 1, h);  // + the terminating NUL: names cannot run together
    int64_t v[3] = {f.size, f.mtime_ns, f.ctime_ns};
    h = detail::fnv1a(v, sizeof v, h);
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

// Reads a (small) file whole: one openat in the scene folder (no path walk per file) and a read loop; a label
// file over 1 MiB is not one. `path` is for messages.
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

// An open folder, closed on scope exit.
struct DirFd {
  int fd = -1;
  explicit DirFd(const std::string& path) : fd(::open(path.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC)) {}
  ~DirFd() {
    if (fd >= 0) ::close(fd);
  }
  DirFd(const DirFd&) = delete;
  DirFd& operator=(const DirFd&) = delete;
};

std::string join(const std::string& a, const std::string& b) {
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

// ---- scanning one scene ----------------------------------------------------------------------------------------

struct Context {
  std::string root;
  Split split = Split::Train;
  std::string split_dir;       // ROOT/train
  std::string image_root;      // "train_tour"
  std::string image_root_abs;  // ROOT/train_tour
  ErrorPolicy policy = ErrorPolicy::Throw;
  std::atomic<int64_t> json_read{0};
  std::atomic<size_t> first_error_scene{SIZE_MAX};  // Throw: scenes after this one need no scan
};

struct SceneResult {
  SceneData data;
  bool from_cache = false;
  bool cacheable = false;
  std::vector<Problem> problems;
  std::exception_ptr crash;  // anything that is not a data problem (out of memory, ...)
  bool has_error() const {
    return std::any_of(problems.begin(), problems.end(), [](const Problem& p) { return p.is_error(); });
  }
};

Problem make_problem(Problem::Severity sev, std::string code, std::string file, std::string message) {
  return {sev, std::move(code), std::move(file), std::move(message)};
}

// Resolves the image paths of one scene (docs/pairuav.md §2): image_root/<value>, then image_root/<basename>, then
// image_root/<parent>/<basename>; for the test split each of them again with the extension replaced by .webp (the
// written extension may differ from the file on disk). Remembers every folder it consulted, for the cache.
class Resolver {
 public:
  Resolver(const Context& ctx, SceneData& d) : ctx_(ctx), d_(d) {}

  // The image id, or nullopt with the candidates tried.
  std::optional<uint32_t> resolve(const std::string& value, std::vector<std::string>* tried) {
    auto it = memo_.find(value);
    if (it != memo_.end()) {  // a failure is reported once per scene by the caller
      if (it->second == kNoId) return std::nullopt;
      return it->second;
    }
    std::vector<std::string> cands;
    auto add = [&](const std::string& c) {
      if (std::find(cands.begin(), cands.end(), c) == cands.end()) cands.push_back(c);
    };
    std::string base = base_of(value), parent = base_of(parent_of(value));
    add(value);
    add(base);
    if (!parent.empty()) add(parent + "/" + base);
    if (ctx_.split == Split::Test) {
      size_t n = cands.size();
      for (size_t i = 0; i < n; ++i) {
        const std::string& c = cands[i];
        auto slash = c.find_last_of('/');
        auto dot = c.find_last_of('.');
        std::string stem =
            (dot == std::string::npos || (slash != std::string::npos && dot < slash)) ? c : c.substr(0, dot);
        add(stem + ".webp");
      }
    }
    for (const auto& c : cands) {
      if (dir_exists(parent_of(c)) && is_regular_file(ctx_.image_root_abs + "/" + c)) {
        auto id = static_cast<uint32_t>(d_.images.size());
        d_.images.push_back(c);
        memo_[value] = id;
        return id;
      }
    }
    memo_[value] = kNoId;
    if (tried)
      for (const auto& c : cands) tried->push_back(join(ctx_.image_root, c));
    return std::nullopt;
  }

  std::vector<DirStat> dirs() const {
    std::vector<DirStat> v;
    for (const auto& [rel, d] : dirs_) v.push_back(d);
    return v;
  }

 private:
  // Records the folder (and, when it is missing, its parents up to one that exists: creating the folder changes
  // that parent's mtime).
  bool dir_exists(const std::string& rel) {
    auto it = dirs_.find(rel);
    if (it != dirs_.end()) return it->second.exists;
    DirStat d = stat_dir(join(ctx_.image_root_abs, rel), rel);
    dirs_[rel] = d;
    if (!d.exists && !rel.empty()) dir_exists(parent_of(rel));
    return d.exists;
  }

  const Context& ctx_;
  SceneData& d_;
  std::unordered_map<std::string, uint32_t> memo_;
  std::map<std::string, DirStat> dirs_;
};

std::string scene_dir(const Context& ctx, const std::string& scene) {
  return scene == "." ? ctx.split_dir : ctx.split_dir + "/" + scene;
}

SceneResult scan_scene(Context& ctx, const std::string& scene, const std::vector<FileEntry>& files) {
  SceneResult r;
  SceneData& d = r.data;
  d.name = scene;
  d.fp = fingerprint(files);
  const std::string dir = scene_dir(ctx, scene);
  const bool collect = ctx.policy == ErrorPolicy::Collect;
  Resolver res(ctx, d);
  std::unordered_map<std::string, uint32_t> id_of;  // group_id / json_id values -> ids
  auto intern = [&](const std::optional<std::string>& v) -> uint32_t {
    if (!v) return kNoId;
    auto [it, fresh] = id_of.emplace(*v, static_cast<uint32_t>(d.ids.size()));
    if (fresh) d.ids.push_back(*v);
    return it->second;
  };
  // One problem per missing image and scene, however many label files name it.
  struct Missing {
    size_t slot;       // its problem
    int64_t more = 0;  // further label files naming it
    size_t last_file;  // the last file counted
  };
  std::unordered_map<std::string, Missing> missing;
  DirFd dfd(dir);
  if (dfd.fd < 0) {
    r.problems.push_back(make_problem(Problem::Severity::Error, "unreadable_folder", dir,
                                      fmt::format("{}: cannot open: {}", dir, std::strerror(errno))));
    return r;
  }

  for (size_t fi = 0; fi < files.size(); ++fi) {
    const auto& f = files[fi];
    const std::string path = dir + "/" + f.name;
    auto error = [&](const char* code, const std::string& msg) {
      r.problems.push_back(make_problem(Problem::Severity::Error, code, path, msg));
    };
    std::string text;
    try {
      text = read_small_file(dfd.fd, f.name, path);
    } catch (const Error& e) {
      error("unreadable_file", e.what());
      if (!collect) break;
      continue;
    }
    ctx.json_read.fetch_add(1, std::memory_order_relaxed);
    LabelFile lf;
    try {
      lf = label_from_json(parse_label_json(text, path), path, ctx.split == Split::Train);
    } catch (const Error& e) {
      std::string msg = e.what();
      error(msg.find(": invalid JSON: ") != std::string::npos ? "bad_json" : "bad_label", msg);
      if (!collect) break;
      continue;
    }
    ScenePair p;
    p.file = f.name;
    bool ok = true;
    for (int side = 0; side < 2; ++side) {
      const std::string& value = side == 0 ? lf.image_a : lf.image_b;
      const char* field = side == 0 ? "image_a" : "image_b";
      std::vector<std::string> tried;
      auto id = res.resolve(value, &tried);
      if (id) {
        (side == 0 ? p.image_a : p.image_b) = *id;
        continue;
      }
      ok = false;
      auto it = missing.find(value);
      if (it != missing.end()) {
        if (it->second.last_file != fi) ++it->second.more;
        it->second.last_file = fi;
        continue;
      }
      std::string list;
      for (const auto& t : tried) list += (list.empty() ? "" : ", ") + t;
      missing[value] = {r.problems.size(), 0, fi};
      error("missing_image",
            fmt::format("{}: field \"{}\": image \"{}\" not found (tried {})", path, field, value, list));
    }
    if (!ok) {
      if (!collect) break;
      continue;
    }
    p.has_label = lf.has_label;
    p.heading = lf.heading;
    p.range = lf.range;
    p.group_id = intern(lf.group_id);
    p.json_id = intern(lf.json_id);
    d.pairs.push_back(std::move(p));
  }
  for (const auto& [value, m] : missing)
    if (m.more > 0) r.problems[m.slot].message += fmt::format(" (and {} more label files of this scene)", m.more);
  d.dirs = res.dirs();
  return r;
}

// A scene is cached only when nothing in it may still change within the file system's timestamp resolution of our
// reads (git's "racy clean" problem): a file rewritten in the same clock tick as our read keeps its mtime and ctime.
// Timestamps with nanoseconds: the kernel's clock ticks in milliseconds; without: 1 s or 2 s (FAT) resolution.
bool is_racy(const SceneData& d, const std::vector<FileEntry>& files, int64_t scan_start_ns) {
  bool fine = false;
  int64_t newest = 0;
  auto see = [&](int64_t m, int64_t c) {
    if (m % 1000000000LL != 0 || c % 1000000000LL != 0) fine = true;
    newest = std::max({newest, m, c});
  };
  for (const auto& f : files) see(f.mtime_ns, f.ctime_ns);
  for (const auto& dir : d.dirs)
    if (dir.exists) see(dir.mtime_ns, dir.ctime_ns);
  int64_t margin = fine ? 100000000LL : 2500000000LL;
  return newest >= scan_start_ns - margin;
}

int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// ---- cache location ----------------------------------------------------------------------------------------------

struct CacheSlot {
  std::string path;
  std::string root_key;  // "" for the cache inside ROOT
  bool in_root = false;
};

std::vector<CacheSlot> cache_slots(const std::string& root, Split split, const IndexOptions& opts) {
  std::error_code ec;
  std::string canon = fs::weakly_canonical(fs::absolute(root, ec), ec).string();
  if (canon.empty()) canon = root;
  auto key_hash = detail::fnv1a(canon.data(), canon.size());
  std::string name = fmt::format("pairuav-index-{:016x}-{}.bin", key_hash, split_name(split));
  std::vector<CacheSlot> slots;
  if (!opts.cache_dir.empty()) {
    slots.push_back({(fs::path(opts.cache_dir) / name).string(), canon, false});
    return slots;
  }
  slots.push_back({(fs::path(root) / (".airalign-index-" + split_name(split) + ".bin")).string(), "", true});
  std::string base;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x)
    base = x;
  else if (const char* h = std::getenv("HOME"); h && *h)
    base = std::string(h) + "/.cache";
  if (!base.empty()) slots.push_back({(fs::path(base) / "airalign" / name).string(), canon, false});
  return slots;
}

struct LoadedCache {
  std::string path;
  std::unordered_map<std::string, SceneData> scenes;
};

std::optional<LoadedCache> read_cache(const std::vector<CacheSlot>& slots, const detail::CacheHeader& base) {
  // Of the caches that exist and are valid, the newest (a stale cache in a read-only ROOT must not shadow a newer
  // one under $XDG_CACHE_HOME).
  std::optional<LoadedCache> best;
  fs::file_time_type best_time{};
  for (const auto& s : slots) {
    std::error_code ec;
    if (!fs::is_regular_file(s.path, ec)) continue;
    auto t = fs::last_write_time(s.path, ec);
    if (ec) continue;
    if (best && t <= best_time) continue;
    std::string bytes;
    try {
      bytes = read_file(s.path);
    } catch (const std::exception& e) {
      spdlog::warn("index cache {}: {}; ignoring it", s.path, describe_exception(e));
      continue;
    }
    auto h = base;
    h.root_key = s.root_key;
    std::string why;
    auto scenes = detail::decode_cache(bytes, h, &why);
    if (!scenes) {
      spdlog::info("index cache {}: {}; rebuilding it", s.path, why);
      continue;
    }
    LoadedCache lc;
    lc.path = s.path;
    for (auto& sd : *scenes) {
      std::string n = sd.name;
      lc.scenes.emplace(std::move(n), std::move(sd));
    }
    best = std::move(lc);
    best_time = t;
  }
  return best;
}

std::string write_cache(const std::vector<CacheSlot>& slots, const detail::CacheHeader& base,
                        const std::vector<const SceneData*>& scenes) {
  for (const auto& s : slots) {
    auto h = base;
    h.root_key = s.root_key;
    try {
      if (!s.in_root) fs::create_directories(fs::path(s.path).parent_path());
      write_file_atomic(s.path, detail::encode_cache(h, scenes));
      return s.path;
    } catch (const std::exception& e) {
      spdlog::info("cannot write the index cache {}: {}{}", s.path, describe_exception(e),
                   &s == &slots.back() ? "" : "; trying the next place");
    }
  }
  spdlog::warn("no index cache could be written: the next run scans the label files again");
  return "";
}

std::string errno_text(int e) {
  return std::strerror(e);
}

}  // namespace

// ---- the index ----------------------------------------------------------------------------------------------------

PairIndex load_pair_index(const std::string& root, Split split, const IndexOptions& opts) {
  auto t0 = std::chrono::steady_clock::now();
  Context ctx;
  ctx.root = root;
  ctx.split = split;
  ctx.policy = opts.errors;
  const bool collect = opts.errors == ErrorPolicy::Collect;
  const std::string sname = split_name(split);
  {
    struct stat st {};
    if (::stat(root.c_str(), &st) != 0 || !S_ISDIR(st.st_mode))
      fail("{}: not a folder (expected the PairUAV root holding train/, train_tour/, test/, test_tour/)", root);
  }
  ctx.split_dir = (fs::path(root) / sname).string();
  if (!fs::is_directory(ctx.split_dir))
    fail("{}: no such folder (expected {}/<scene>/*.json under the PairUAV root)", ctx.split_dir, sname);
  // docs/pairuav.md §2: tours/ is an alias of train_tour/.
  if (split == Split::Train) {
    ctx.image_root = fs::is_directory(fs::path(root) / "train_tour") ? "train_tour"
                     : fs::is_directory(fs::path(root) / "tours")    ? "tours"
                                                                     : "";
    if (ctx.image_root.empty()) fail("{}: no train_tour/ (or tours/) folder with the training images", root);
  } else {
    ctx.image_root = "test_tour";
    if (!fs::is_directory(fs::path(root) / "test_tour")) fail("{}: no test_tour/ folder with the test images", root);
  }
  ctx.image_root_abs = (fs::path(root) / ctx.image_root).string();

  PairIndex index;
  index.split = split;
  index.root = root;
  index.image_root = ctx.image_root;

  // The split folder: its sub-folders are the scenes; label files lying directly in it form the scene "." (the
  // starter kit lists those too, with the split folder's name as their group).
  Listing top = list_folder(ctx.split_dir);
  if (top.error) fail("{}: cannot list: {}", ctx.split_dir, errno_text(top.error));
  std::vector<std::string> scene_names = top.dirs;
  if (!top.json.empty()) scene_names.push_back(".");
  auto folder_key = [&](const std::string& s) { return s == "." ? sname : s; };
  std::sort(scene_names.begin(), scene_names.end(), [&](const std::string& a, const std::string& b) {
    auto ka = folder_key(a), kb = folder_key(b);
    int c = compare_keys(make_key(ka), make_key(kb));
    return c != 0 ? c < 0 : a < b;
  });
  std::vector<Problem> warnings;
  for (const auto& ig : top.ignored)
    warnings.push_back(make_problem(Problem::Severity::Warning, "ignored_file", ctx.split_dir + "/" + ig.name,
                                    fmt::format("{}/{}: ignored ({})", ctx.split_dir, ig.name, ig.reason)));

  // The cache.
  detail::CacheHeader header{split, ctx.image_root, ""};
  auto slots = opts.cache == CacheMode::Off ? std::vector<CacheSlot>{} : cache_slots(root, split, opts);
  std::optional<LoadedCache> cache;
  if (opts.cache == CacheMode::Auto) cache = read_cache(slots, header);

  // Scan (or validate) every scene, in parallel.
  const size_t n = scene_names.size();
  std::vector<SceneResult> results(n);
  std::vector<Listing> listings(n);
  std::atomic<size_t> next{0}, done{0};
  auto work = [&](size_t i) {
    const std::string& name = scene_names[i];
    SceneResult& r = results[i];
    try {
      int64_t start = now_ns();
      Listing L = name == "." ? Listing{top.json, {}, {}, 0} : list_folder(scene_dir(ctx, name));
      if (L.error) {
        r.data.name = name;
        std::string d = scene_dir(ctx, name);
        r.problems.push_back(make_problem(Problem::Severity::Error, "unreadable_folder", d,
                                          fmt::format("{}: cannot list: {}", d, errno_text(L.error))));
      } else {
        // Each worker touches only its own scene's entry (names are unique), so taking it out is race-free.
        SceneData* cached = nullptr;
        if (cache) {
          auto it = cache->scenes.find(name);
          if (it != cache->scenes.end()) cached = &it->second;
        }
        bool reuse = cached && cached->fp == fingerprint(L.json);
        if (reuse)
          for (const auto& dir : cached->dirs)
            if (!(stat_dir(join(ctx.image_root_abs, dir.rel), dir.rel) == dir)) {
              reuse = false;
              break;
            }
        if (reuse) {
          r.data = std::move(*cached);
          r.from_cache = true;
          r.cacheable = true;
        } else if (ctx.policy == ErrorPolicy::Throw && i > ctx.first_error_scene.load()) {
          // an earlier scene failed already: this one's result is not needed
        } else {
          r = scan_scene(ctx, name, L.json);
          r.cacheable = !r.has_error() && !is_racy(r.data, L.json, start);
          if (r.has_error()) {
            size_t cur = ctx.first_error_scene.load();
            while (i < cur && !ctx.first_error_scene.compare_exchange_weak(cur, i)) {
            }
          }
        }
      }
      for (const auto& ig : L.ignored) {
        std::string p = scene_dir(ctx, name) + "/" + ig.name;
        r.problems.push_back(
            make_problem(Problem::Severity::Warning, "ignored_file", p, fmt::format("{}: ignored ({})", p, ig.reason)));
      }
      for (const auto& sub : L.dirs) {
        std::string p = scene_dir(ctx, name) + "/" + sub;
        r.problems.push_back(make_problem(Problem::Severity::Warning, "ignored_file", p,
                                          fmt::format("{}: ignored (a folder inside a scene folder)", p)));
      }
      if (L.error == 0 && L.json.empty()) {
        std::string p = scene_dir(ctx, name);
        r.problems.push_back(make_problem(Problem::Severity::Warning, "empty_scene", p,
                                          fmt::format("{}: scene folder without label files", p)));
      }
    } catch (...) {
      r.crash = std::current_exception();
    }
  };
  int threads =
      opts.threads > 0 ? opts.threads : std::clamp(static_cast<int>(std::thread::hardware_concurrency()), 1, 16);
  threads = static_cast<int>(std::min<size_t>(static_cast<size_t>(threads), std::max<size_t>(n, 1)));
  std::mutex mu;
  std::condition_variable cv;
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t)
    pool.emplace_back([&] {
      for (size_t i; (i = next.fetch_add(1)) < n;) {
        work(i);
        done.fetch_add(1);
        std::lock_guard<std::mutex> lk(mu);
        cv.notify_one();
      }
    });
  {
    std::unique_ptr<Progress> progress;
    if (opts.progress && n >= 50) progress = std::make_unique<Progress>("index " + sname, n, "scenes");
    size_t shown = 0;
    std::unique_lock<std::mutex> lk(mu);
    while (shown < n) {
      cv.wait_for(lk, std::chrono::milliseconds(200), [&] { return done.load() != shown; });
      size_t d = done.load();
      if (progress && d > shown) progress->advance(static_cast<int64_t>(d - shown));
      shown = d;
    }
    if (progress) progress->finish();
  }
  for (auto& t : pool) t.join();
  for (auto& r : results)
    if (r.crash) std::rethrow_exception(r.crash);

  // Problems: in Throw mode the first error in folder order, else all of them.
  for (auto& r : results)
    for (auto& p : r.problems) {
      if (p.is_error() && !collect) throw Error(p.message);
      (p.is_error() ? index.problems : warnings).push_back(std::move(p));
    }
  if (!collect && !warnings.empty())
    spdlog::info(
        "index {}: ignored {} entries that are not label files (hidden, not *.json or nested folders; "
        "`airalign data check` lists them)",
        sname, warnings.size());
  for (auto& w : warnings) index.problems.push_back(std::move(w));

  // The official order (docs/pairuav.md §5) over all pairs of the split.
  struct Rec {
    uint32_t scene, pair;
    OrderKey group, file;  // views into results[] and folder_keys, which stay put from here on
  };
  size_t total = 0;
  for (const auto& r : results) total += r.data.pairs.size();
  std::vector<Rec> recs;
  recs.reserve(total);
  std::vector<std::string> folder_keys(n);
  for (size_t s = 0; s < n; ++s) folder_keys[s] = folder_key(scene_names[s]);
  for (size_t s = 0; s < n; ++s) {
    const SceneData& d = results[s].data;
    for (size_t k = 0; k < d.pairs.size(); ++k) {
      const ScenePair& p = d.pairs[k];
      std::string_view stem(p.file.data(), p.file.size() - 5);  // without ".json"
      recs.push_back({static_cast<uint32_t>(s), static_cast<uint32_t>(k),
                      make_key(p.group_id != kNoId ? std::string_view(d.ids[p.group_id]) : folder_keys[s]),
                      make_key(p.json_id != kNoId ? std::string_view(d.ids[p.json_id]) : stem)});
    }
  }
  auto rec_less = [&](const Rec& a, const Rec& b) {
    int c = compare_keys(a.group, b.group);
    if (c != 0) return c < 0;
    c = compare_keys(a.file, b.file);
    if (c != 0) return c < 0;
    if (a.scene != b.scene) return a.scene < b.scene;  // scenes are in folder order already
    return results[a.scene].data.pairs[a.pair].file < results[b.scene].data.pairs[b.pair].file;
  };
  // Without group_id/json_id and with distinct folder keys, the scenes are already in order and each scene's
  // records are contiguous: sorting scene by scene gives the same order as one global sort, for less work.
  bool overrides = false;
  for (const auto& r : results)
    for (const auto& p : r.data.pairs) overrides = overrides || p.group_id != kNoId || p.json_id != kNoId;
  bool distinct = true;
  for (size_t s = 1; s < n; ++s) distinct = distinct && folder_keys[s] != folder_keys[s - 1];
  if (overrides || !distinct) {
    std::sort(recs.begin(), recs.end(), rec_less);
  } else {
    for (size_t b = 0; b < recs.size();) {
      size_t e = b;
      while (e < recs.size() && recs[e].scene == recs[b].scene) ++e;
      std::sort(recs.begin() + static_cast<std::ptrdiff_t>(b), recs.begin() + static_cast<std::ptrdiff_t>(e), rec_less);
      b = e;
    }
  }
  // Two files with the same (group, file) key have no defined order: possible only through group_id/json_id.
  for (size_t i = 1; i < recs.size(); ++i) {
    const Rec& a = recs[i - 1];
    const Rec& b = recs[i];
    if (a.group.s == b.group.s && a.file.s == b.file.s) {
      std::string fa = scene_dir(ctx, scene_names[a.scene]) + "/" + results[a.scene].data.pairs[a.pair].file;
      std::string fb = scene_dir(ctx, scene_names[b.scene]) + "/" + results[b.scene].data.pairs[b.pair].file;
      std::string msg = fmt::format(
          "{}: same row-order key (group \"{}\", file \"{}\") as {}: the order of the two rows is undefined "
          "(docs/pairuav.md §5; check group_id / json_id)",
          fb, std::string(b.group.s), std::string(b.file.s), fa);
      if (!collect) throw Error(msg);
      index.problems.push_back(make_problem(Problem::Severity::Error, "duplicate_order_key", fb, msg));
    }
  }

  // The cache: the clean scenes; rewritten when anything changed.
  if (opts.cache != CacheMode::Off) {
    std::vector<const SceneData*> keep;
    bool dirty = !cache || opts.cache == CacheMode::Refresh;
    size_t reused = 0;
    for (const auto& r : results) {
      if (r.cacheable) keep.push_back(&r.data);
      if (r.from_cache)
        ++reused;
      else if (r.cacheable)
        dirty = true;
    }
    if (cache && reused != cache->scenes.size()) dirty = true;  // scenes gone or no longer clean
    if (dirty) {
      index.stats.cache_path = write_cache(slots, header, keep);
      index.stats.cache_written = !index.stats.cache_path.empty();
    } else {
      index.stats.cache_path = cache->path;
    }
  }
  cache.reset();  // what was reused has been moved out; the rest is stale

  // Per scene: the images' ROOT-relative paths and frame numbers, computed once rather than per pair.
  std::vector<std::vector<std::string>> image_paths(n);
  std::vector<std::vector<int>> image_frames(n);
  for (size_t s = 0; s < n; ++s)
    for (const auto& im : results[s].data.images) {
      image_paths[s].push_back(ctx.image_root + "/" + im);
      image_frames[s].push_back(frame_number(im).value_or(0));
    }

  // The pairs.
  index.pairs.reserve(recs.size());
  const std::string split_prefix = sname + "/";
  for (size_t i = 0; i < recs.size(); ++i) {
    const Rec& rec = recs[i];
    const SceneData& d = results[rec.scene].data;
    const ScenePair& sp = d.pairs[rec.pair];
    Pair p;
    p.index = static_cast<int64_t>(i);
    p.scene = scene_names[rec.scene];
    p.json_path = split_prefix + (p.scene == "." ? "" : p.scene + "/") + sp.file;
    p.image_a = image_paths[rec.scene][sp.image_a];
    p.image_b = image_paths[rec.scene][sp.image_b];
    p.has_label = sp.has_label;
    p.heading = sp.heading;
    p.range = sp.range;
    p.frame_a = image_frames[rec.scene][sp.image_a];
    p.frame_b = image_frames[rec.scene][sp.image_b];
    index.pairs.push_back(std::move(p));
  }
  recs = {};
  index.total_pairs = static_cast<int64_t>(index.pairs.size());
  for (size_t s = 0; s < n; ++s)
    if (!results[s].data.pairs.empty()) index.scenes.push_back(scene_names[s]);

  index.stats.scenes_total = static_cast<int64_t>(n);
  for (const auto& r : results) {
    if (r.from_cache)
      ++index.stats.scenes_from_cache;
    else
      ++index.stats.scenes_scanned;
  }
  index.stats.json_files_read = ctx.json_read.load();
  results = {};
  if (index.pairs.empty() && !collect) fail("{}: no label files found ({}/<scene>/*.json)", ctx.split_dir, sname);
  spdlog::info("index {}: {} scenes, {} pairs ({} scenes from the cache, {} scanned, {} label files read)", sname,
               index.scenes.size(), index.pairs.size(), index.stats.scenes_from_cache, index.stats.scenes_scanned,
               index.stats.json_files_read);

  if (!opts.scenes.empty()) select_scenes(index, opts.scenes);
  if (opts.pairs_per_scene > 0) subsample_pairs(index, opts.pairs_per_scene, opts.subsample, opts.seed);
  index.stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return index;
}

}  // namespace airalign::data
