// Crash-safety helpers for the kill -9 tests (header-only, shared by test_features and test_align).
//
// OutputWatch: a reader thread that polls an output folder in a tight loop while jobs run, and checks every file
// under a final name (not a temp name of common/fs.h's atomic writer, ".<name>.tmp.<pid>.<n>.<t>") the moment it
// appears or changes: complete and valid by the rule of its kind (file_problem), plus a test's own rules (e.g.
// "bytes equal the reference run's"). Any bad observation is recorded, naming the file.
//
// run_and_kill: runs a CLI command in its own process and kill -9s it at a chosen moment (after a time, when the
// temp file of a write matching a pattern is created (inotify), after the n-th finished file). The process is
// frozen first (SIGSTOP) so that the moment of the kill is known exactly and reported.
#pragma once

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/inotify.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <iostream>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "airalign/common/fs.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"

namespace airalign::test {

namespace cfs = std::filesystem;

// The temp names of common/fs.h's atomic writer.
inline bool is_temp_name(const std::string& name) {
  return name.size() > 1 && name[0] == '.' && name.find(".tmp.") != std::string::npos;
}

// Regular files under `root` (paths relative to it), split by name into final and temp files. Files or folders
// that vanish during the scan are skipped.
struct Listing {
  std::vector<std::string> finals, temps;
};
inline Listing list_outputs(const cfs::path& root) {
  Listing l;
  std::error_code ec;
  cfs::recursive_directory_iterator it(root, ec), end;
  for (; !ec && it != end; it.increment(ec)) {
    std::error_code e2;
    if (!it->is_regular_file(e2)) continue;
    auto name = it->path().filename().string();
    if (name == ".lock") continue;  // the trainer's flock file: empty by design, not an output
    (is_temp_name(name) ? l.temps : l.finals).push_back(it->path().lexically_relative(root).string());
  }
  return l;
}

// Whether `bytes`, the content of the output file `rel`, is complete and valid for its kind; "" when it is.
//   .safetensors  the 8-byte length, then a header that validates against the file size (every tensor's range
//                 lies inside the data section, no holes: a truncated file fails)
//   .json         one strict JSON object, ending in a newline (every writer ends the file with one)
//   .csv / .tsv   ends in a newline; every line has the field count of the first (csv: the header)
//   .svg          an XML/SVG start and the closing </svg> at the end
// Any other final-named file is a problem too: an output the tests do not know.
inline std::string file_problem(const std::string& rel, const std::string& bytes) {
  const cfs::path p(rel);
  const auto ext = p.extension().string();
  const bool newline_end = !bytes.empty() && bytes.back() == '\n';
  if (ext == ".safetensors") {
    if (bytes.size() < 8) return fmt::format("{} bytes, shorter than the 8-byte header length", bytes.size());
    uint64_t n = 0;
    for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<uint8_t>(bytes[static_cast<size_t>(i)]);
    if (n > bytes.size() - 8) return fmt::format("header length {} runs past the end ({} bytes)", n, bytes.size());
    try {
      io::parse_safetensors_header(std::string_view(bytes).substr(8, n), bytes.size(), rel);
    } catch (const std::exception& e) {
      return e.what();
    }
    return "";
  }
  if (ext == ".json") {
    if (!newline_end) return "does not end in a newline (truncated?)";
    try {
      if (!io::parse_json_strict(bytes, rel).is_object()) return "not a JSON object";
    } catch (const std::exception& e) {
      return e.what();
    }
    return "";
  }
  if (ext == ".csv" || ext == ".tsv") {
    if (!newline_end) return "does not end in a newline (a partial last row?)";
    const char sep = ext == ".csv" ? ',' : '\t';
    size_t want = 0, line = 0;
    for (size_t b = 0; b < bytes.size();) {
      const size_t e = bytes.find('\n', b);
      const size_t fields = 1 + static_cast<size_t>(std::count(bytes.begin() + static_cast<long>(b),
                                                               bytes.begin() + static_cast<long>(e), sep));
      ++line;
      if (line == 1) want = fields;
      if (e == b) return fmt::format("line {} is empty", line);
      if (fields != want) return fmt::format("line {} has {} fields, line 1 has {}", line, fields, want);
      b = e + 1;
    }
    return "";
  }
  if (ext == ".svg") {
    if (bytes.rfind("<?xml", 0) != 0 && bytes.rfind("<svg", 0) != 0) return "does not start like an SVG file";
    const std::string tail = "</svg>\n";
    if (bytes.size() < tail.size() || bytes.compare(bytes.size() - tail.size(), tail.size(), tail) != 0)
      return "does not end with </svg> (truncated?)";
    return "";
  }
  return "no rule for this kind of file (an output the crash tests do not know)";
}

// A test's own rule for one file (rel, bytes) -> problem or "", and its rule across files (root) -> problem or "".
using FileRule = std::function<std::string(const std::string&, const std::string&)>;
using FolderRule = std::function<std::string(const cfs::path&)>;

// Checks every final-named file under `root` now (for a folder no process is writing to): one line per problem.
inline std::vector<std::string> output_problems(const cfs::path& root, const FileRule& rule = {},
                                                const FolderRule& folder_rule = {}) {
  std::vector<std::string> out;
  for (const auto& rel : list_outputs(root).finals) {
    std::string bytes;
    try {
      bytes = read_file(root / rel);
    } catch (const std::exception& e) {
      out.push_back(rel + ": " + e.what());
      continue;
    }
    auto p = file_problem(rel, bytes);
    if (p.empty() && rule) p = rule(rel, bytes);
    if (!p.empty()) out.push_back(fmt::format("{} ({} bytes): {}", rel, bytes.size(), p));
  }
  if (folder_rule) {
    auto p = folder_rule(root);
    if (!p.empty()) out.push_back(p);
  }
  return out;
}

class OutputWatch {
 public:
  explicit OutputWatch(cfs::path root, FileRule rule = {}, FolderRule folder_rule = {})
      : root_(std::move(root)), rule_(std::move(rule)), folder_rule_(std::move(folder_rule)) {
    thread_ = std::thread([this] { loop(); });
  }
  ~OutputWatch() { stop(); }
  OutputWatch(const OutputWatch&) = delete;
  OutputWatch& operator=(const OutputWatch&) = delete;

  // Stops the reader; returns every bad observation (deduplicated), naming the file.
  std::vector<std::string> stop() {
    if (thread_.joinable()) {
      stop_ = true;
      thread_.join();
    }
    return {problems_.begin(), problems_.end()};
  }
  int64_t reads() const { return reads_; }
  int64_t sweeps() const { return sweeps_; }

 private:
  void loop() {
    // A file is read again whenever its inode, size or mtime changed since the last read.
    std::map<std::string, std::tuple<ino_t, off_t, int64_t>> seen;
    while (!stop_) {
      for (const auto& rel : list_outputs(root_).finals) {
        struct stat st {};
        const auto path = root_ / rel;
        if (::stat(path.c_str(), &st) != 0) continue;  // renamed over or removed since the scan
        auto key = std::make_tuple(st.st_ino, st.st_size,
                                   static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec);
        auto it = seen.find(rel);
        if (it != seen.end() && it->second == key) continue;
        std::string bytes;
        try {
          bytes = read_file(path);
        } catch (const std::exception&) {
          continue;  // vanished between stat and open
        }
        ++reads_;
        auto p = file_problem(rel, bytes);
        if (p.empty() && rule_) p = rule_(rel, bytes);
        if (!p.empty()) problems_.insert(fmt::format("a reader saw {} ({} bytes): {}", rel, bytes.size(), p));
        seen[rel] = key;
      }
      if (folder_rule_) {
        auto p = folder_rule_(root_);
        if (!p.empty()) problems_.insert("a reader saw " + p);
      }
      ++sweeps_;
      std::this_thread::sleep_for(std::chrono::microseconds(50));  // tight, but leaves the cores to the job
    }
  }

  cfs::path root_;
  FileRule rule_;
  FolderRule folder_rule_;
  std::set<std::string> problems_;  // written by the thread only; read after join
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> reads_{0}, sweeps_{0};
  std::thread thread_;
};

// The files created under a folder tree, from inotify (subfolders are watched as they appear).
class Inotify {
 public:
  Inotify() : fd_(inotify_init1(IN_NONBLOCK | IN_CLOEXEC)) {}
  ~Inotify() {
    if (fd_ >= 0) ::close(fd_);
  }
  Inotify(const Inotify&) = delete;
  Inotify& operator=(const Inotify&) = delete;
  void watch_tree(const cfs::path& root) {
    root_ = root;
    add("");
    std::error_code ec;
    for (cfs::recursive_directory_iterator it(root, ec), end; !ec && it != end; it.increment(ec))
      if (it->is_directory(ec)) add(it->path().lexically_relative(root).string());
  }
  // Paths (relative to the root) of the files created since the last call; waits up to `timeout_ms` for one.
  std::vector<std::string> created(int timeout_ms) {
    std::vector<std::string> out;
    struct pollfd p {
      fd_, POLLIN, 0
    };
    if (fd_ < 0 || ::poll(&p, 1, timeout_ms) <= 0) return out;
    alignas(struct inotify_event) char buf[16384];
    for (;;) {
      const ssize_t n = ::read(fd_, buf, sizeof buf);
      if (n <= 0) break;
      for (ssize_t i = 0; i < n;) {
        const auto* e = reinterpret_cast<const struct inotify_event*>(buf + i);
        i += static_cast<ssize_t>(sizeof(struct inotify_event) + e->len);
        auto dir = dirs_.find(e->wd);
        if (e->len == 0 || dir == dirs_.end()) continue;
        const auto rel = (cfs::path(dir->second) / e->name).string();
        if (e->mask & IN_ISDIR)
          add(rel);
        else
          out.push_back(rel);
      }
    }
    return out;
  }

 private:
  void add(const std::string& rel) {
    const int wd = inotify_add_watch(fd_, (root_ / rel).c_str(), IN_CREATE | IN_ONLYDIR);
    if (wd >= 0) dirs_[wd] = rel;
  }
  int fd_;
  cfs::path root_;
  std::map<int, std::string> dirs_;
};

// When to kill: after `seconds`; on the creation of the `nth` temp file whose name contains `pattern` (the kill
// lands in mid-write, or just after the rename for a very small file); or once `nth` new versions of final files whose
// path contains `pattern` have appeared.
struct KillAt {
  enum Kind { kAfter, kWriting, kFinished } kind = kAfter;
  double seconds = 0;
  std::string pattern;
  int nth = 1;
  double fraction = 0;  // kFinished: then wait this fraction of the time between versions n-1 and n (n >= 2)
  static KillAt after(double seconds) { return {kAfter, seconds, "", 1, 0}; }
  static KillAt writing(std::string pattern, int nth = 1) { return {kWriting, 0, std::move(pattern), nth, 0}; }
  // `fraction` in [0, 1) puts the kill inside the work that follows the n-th file (the next epoch, shard, ...),
  // at a moment that scales with the machine's speed, so that the run cannot finish before it.
  static KillAt finished(std::string pattern, int nth, double fraction = 0) {
    return {kFinished, 0, std::move(pattern), nth, fraction};
  }
  std::string describe() const {
    if (kind == kAfter) return fmt::format("after {:.3f} s", seconds);
    if (kind == kWriting) return fmt::format("during write #{} of a file matching \"{}\"", nth, pattern);
    if (fraction > 0)
      return fmt::format("{:.2f} of a file's time after {} new file(s) matching \"{}\"", fraction, nth, pattern);
    return fmt::format("after {} new file(s) matching \"{}\"", nth, pattern);
  }
};

struct KillResult {
  bool killed = false;     // false: the command finished first
  int exit_code = 0;       // when it finished
  double seconds = 0;      // from the start to the kill / the end
  std::string moment;      // what was being written when it was killed (from the frozen process's folder)
  bool mid_write = false;  // a temp file of the process existed at the kill
};

// Runs `/bin/sh -c "exec <command>"` (the CLI becomes the child itself) and kills it -9 as `at` says; gives up
// (kill, exit_code -1) after `limit_s`.
inline KillResult run_and_kill(const std::string& command, const cfs::path& root, const KillAt& at, double limit_s) {
  const std::string sh = "exec " + command;  // built before fork: the child only calls execl
  // kWriting: inotify reports each file created under `root` (folders as they appear) within microseconds; a
  // small write with its fsync takes well under a millisecond, too short for polling the folder.
  Inotify ino;
  if (at.kind == KillAt::kWriting) ino.watch_tree(root);
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", sh.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  KillResult r;
  if (pid < 0) {
    r.exit_code = -1;
    r.moment = "fork failed";
    return r;
  }
  auto exit_code = [](int status) { return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status); };
  // Freezes the child; false if it exited instead (r filled in).
  auto freeze = [&]() {
    ::kill(pid, SIGSTOP);
    int status = 0;
    if (waitpid(pid, &status, WUNTRACED) == pid && !WIFSTOPPED(status)) {
      r.exit_code = exit_code(status);
      r.seconds = elapsed();
      r.moment = "finished";
      return false;
    }
    return true;
  };
  // Temp files of this process (their names carry its pid); others are leftovers of earlier kills.
  const std::string own_tag = fmt::format(".tmp.{}.", pid);
  auto own = [&](const std::string& t) { return t.find(own_tag) != std::string::npos; };
  auto kill_frozen = [&](const Listing& l) {
    r.killed = true;
    r.seconds = elapsed();
    std::vector<std::string> writing;
    for (const auto& t : l.temps)
      if (own(t)) writing.push_back(t);
    r.mid_write = !writing.empty();
    r.moment = fmt::format("{} final files; ", l.finals.size());
    if (writing.empty()) r.moment += "no write in flight";
    for (size_t i = 0; i < writing.size(); ++i) r.moment += (i ? ", " : "writing ") + writing[i];
    ::kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
  };
  int64_t writes_seen = 0;
  // A version of a file: its path, inode and mtime (an inode number can be reused by the next rename).
  using Version = std::tuple<std::string, ino_t, int64_t>;
  auto versions = [&](const Listing& l) {
    std::set<Version> v;
    for (const auto& f : l.finals) {
      struct stat st {};
      if (f.find(at.pattern) != std::string::npos && ::stat((root / f).c_str(), &st) == 0)
        v.insert({f, st.st_ino, static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec});
    }
    return v;
  };
  std::set<Version> versions_before, versions_new;
  std::vector<double> seen_at;  // when each new version was seen
  double deadline = -1;
  if (at.kind == KillAt::kFinished) versions_before = versions(list_outputs(root));
  for (;;) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) {
      r.exit_code = exit_code(status);
      r.seconds = elapsed();
      r.moment = "finished";
      return r;
    }
    if (elapsed() > limit_s) {
      if (!freeze()) return r;
      kill_frozen(list_outputs(root));
      r.killed = false;
      r.exit_code = -1;
      r.moment = fmt::format("still running after {} s: killed", limit_s);
      return r;
    }
    if (at.kind == KillAt::kAfter) {
      if (elapsed() < at.seconds) {
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        continue;
      }
      if (!freeze()) return r;
      kill_frozen(list_outputs(root));
      return r;
    }
    if (at.kind == KillAt::kWriting) {
      for (const auto& rel : ino.created(1)) {
        const auto name = cfs::path(rel).filename().string();
        if (!is_temp_name(name) || !own(name) || name.find(at.pattern) == std::string::npos) continue;
        if (static_cast<int>(++writes_seen) < at.nth) continue;
        if (!freeze()) return r;
        kill_frozen(list_outputs(root));
        if (!r.mid_write) r.moment += " (the write of " + rel + " had just ended)";
        return r;
      }
      continue;
    }
    if (deadline >= 0) {  // kFinished, the n-th file seen: wait for the moment inside the work that follows
      if (elapsed() < deadline) {
        std::this_thread::sleep_for(std::chrono::microseconds(100));
        continue;
      }
      if (!freeze()) return r;
      kill_frozen(list_outputs(root));
      return r;
    }
    auto l = list_outputs(root);
    for (const auto& v : versions(l))  // kFinished
      if (!versions_before.count(v) && versions_new.insert(v).second) seen_at.push_back(elapsed());
    if (static_cast<int>(versions_new.size()) >= at.nth) {
      // (a first file's time would include start-up: it does not count)
      const double gap = seen_at.size() > 1 ? seen_at.back() - seen_at[seen_at.size() - 2] : 0.0;
      deadline = elapsed() + at.fraction * gap;
      continue;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(100));
  }
}

// The seed of a randomised crash test: AIRALIGN_CRASH_SEED when set (to reproduce a failure), else random.
inline uint64_t crash_seed() {
  if (const char* s = std::getenv("AIRALIGN_CRASH_SEED")) return std::strtoull(s, nullptr, 10);
  return (static_cast<uint64_t>(std::random_device{}()) << 32) ^ std::random_device{}();
}

// The random source of a crash test's kill plan: seeded by crash_seed(), the seed printed and added to every
// failure message of the test, so that AIRALIGN_CRASH_SEED=<seed> replays the plan.
struct KillPlanRandom {
  KillPlanRandom()
      : seed(crash_seed()), rng(seed), trace(__FILE__, __LINE__, "AIRALIGN_CRASH_SEED=" + std::to_string(seed)) {
    std::cout << "crash seed " << seed << " (AIRALIGN_CRASH_SEED=" << seed << " replays this kill plan)\n";
  }
  double uniform(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); }
  int pick(int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); }

  const uint64_t seed;
  std::mt19937_64 rng;
  ::testing::ScopedTrace trace;
};

inline std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += "\n  " + x;
  return s;
}

}  // namespace airalign::test
