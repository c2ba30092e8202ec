#include "airalign/data/scene_scan.h"

#include <fmt/format.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <optional>
#include <unordered_map>

#include "airalign/common/error.h"
#include "airalign/data/image_paths.h"
#include "airalign/data/labels.h"

namespace airalign::data::detail {

bool SceneResult::has_error() const {
  return std::any_of(problems.begin(), problems.end(), [](const Problem& p) { return p.is_error(); });
}

Problem make_problem(Problem::Severity sev, std::string code, std::string file, std::string message) {
  return {sev, std::move(code), std::move(file), std::move(message)};
}

namespace {

void add_scan_error(std::vector<Problem>& problems, const char* code, const std::string& path, const std::string& msg) {
  problems.push_back(make_problem(Problem::Severity::Error, code, path, msg));
}

// One label file of the scene folder `dir_fd`, read and parsed; nullopt (and the problem) when it is unreadable,
// not JSON or not a valid label file.
std::optional<LabelFile> read_label_file(ScanContext& ctx, int dir_fd, const std::string& name, const std::string& path,
                                         std::vector<Problem>& problems) {
  std::string text;
  try {
    text = read_small_file(dir_fd, name, path);
  } catch (const Error& e) {
    add_scan_error(problems, "unreadable_file", path, e.what());
    return std::nullopt;
  }
  ctx.json_read.fetch_add(1, std::memory_order_relaxed);
  try {
    return label_from_json(parse_label_json(text, path), path, ctx.split == Split::Train);
  } catch (const Error& e) {
    std::string msg = e.what();
    add_scan_error(problems, msg.find(": invalid JSON: ") != std::string::npos ? "bad_json" : "bad_label", path, msg);
    return std::nullopt;
  }
}

// One problem per missing image and scene, however many label files name it: the later ones are counted into the
// first one's message.
class MissingImages {
 public:
  // Reports `value`, named by `field` of label file number `file` (`path`), unless it was reported already.
  void report(const std::string& value, const char* field, size_t file, const std::string& path,
              const std::vector<std::string>& tried, std::vector<Problem>& problems) {
    auto it = missing_.find(value);
    if (it != missing_.end()) {
      if (it->second.last_file != file) ++it->second.more;
      it->second.last_file = file;
      return;
    }
    std::string list;
    for (const auto& t : tried) list += (list.empty() ? "" : ", ") + t;
    missing_[value] = {problems.size(), 0, file};
    add_scan_error(problems, "missing_image", path,
                   fmt::format("{}: field \"{}\": image \"{}\" not found (tried {})", path, field, value, list));
  }

  // Appends "(and N more label files of this scene)" to the problems of images named more than once.
  void add_counts(std::vector<Problem>& problems) const {
    for (const auto& [value, m] : missing_)
      if (m.more > 0) problems[m.slot].message += fmt::format(" (and {} more label files of this scene)", m.more);
  }

 private:
  struct Missing {
    size_t slot;       // its problem
    int64_t more = 0;  // further label files naming it
    size_t last_file;  // the last file counted
  };
  std::unordered_map<std::string, Missing> missing_;
};

// Resolves image_a and image_b of label file number `file` into `p`; false (and the problems) when one is missing.
bool resolve_pair_images(ImageResolver& res, const LabelFile& lf, size_t file, const std::string& path,
                         MissingImages& missing, std::vector<Problem>& problems, ScenePair& p) {
  bool ok = true;
  for (int side = 0; side < 2; ++side) {
    const std::string& value = side == 0 ? lf.image_a : lf.image_b;
    std::vector<std::string> tried;
    auto id = res.resolve(value, &tried);
    if (id) {
      (side == 0 ? p.image_a : p.image_b) = *id;
      continue;
    }
    ok = false;
    missing.report(value, side == 0 ? "image_a" : "image_b", file, path, tried, problems);
  }
  return ok;
}

}  // namespace

SceneResult scan_scene(ScanContext& ctx, const std::string& scene, const std::vector<FileEntry>& files) {
  SceneResult r;
  SceneData& d = r.data;
  d.name = scene;
  d.fp = fingerprint(files);
  const std::string dir = scene_folder(ctx.split_dir, scene);
  const bool collect = ctx.policy == ErrorPolicy::Collect;
  ImageResolver res(ctx.split, ctx.image_root, ctx.image_root_abs, d);
  std::unordered_map<std::string, uint32_t> id_of;  // group_id / json_id values -> ids
  auto intern = [&](const std::optional<std::string>& v) -> uint32_t {
    if (!v) return kNoId;
    auto [it, fresh] = id_of.emplace(*v, static_cast<uint32_t>(d.ids.size()));
    if (fresh) d.ids.push_back(*v);
    return it->second;
  };
  MissingImages missing;
  DirFd dfd(dir);
  if (dfd.fd < 0) {
    r.problems.push_back(make_problem(Problem::Severity::Error, "unreadable_folder", dir,
                                      fmt::format("{}: cannot open: {}", dir, std::strerror(errno))));
    return r;
  }

  for (size_t fi = 0; fi < files.size(); ++fi) {
    const auto& f = files[fi];
    const std::string path = dir + "/" + f.name;
    std::optional<LabelFile> lf = read_label_file(ctx, dfd.fd, f.name, path, r.problems);
    ScenePair p;
    if (!lf || !resolve_pair_images(res, *lf, fi, path, missing, r.problems, p)) {
      if (!collect) break;
      continue;
    }
    p.file = f.name;
    p.has_label = lf->has_label;
    p.heading = lf->heading;
    p.range = lf->range;
    p.group_id = intern(lf->group_id);
    p.json_id = intern(lf->json_id);
    d.pairs.push_back(std::move(p));
  }
  missing.add_counts(r.problems);
  d.dirs = res.dirs();
  return r;
}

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

}  // namespace airalign::data::detail
