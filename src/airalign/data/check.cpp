#include "airalign/data/check.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <set>
#include <thread>
#include <unordered_map>

#include "airalign/common/error.h"
#include "airalign/common/parallel.h"
#include "airalign/common/progress.h"

namespace airalign::data {

int64_t SplitReport::errors() const {
  return std::count_if(problems.begin(), problems.end(), [](const Problem& p) { return p.is_error(); });
}
int64_t SplitReport::warnings() const {
  return static_cast<int64_t>(problems.size()) - errors();
}
std::map<std::string, int64_t> SplitReport::counts() const {
  std::map<std::string, int64_t> m;
  for (const auto& p : problems) ++m[p.code];
  return m;
}

namespace {

Problem error(std::string code, std::string file, std::string msg) {
  return {Problem::Severity::Error, std::move(code), std::move(file), std::move(msg)};
}
Problem warning(std::string code, std::string file, std::string msg) {
  return {Problem::Severity::Warning, std::move(code), std::move(file), std::move(msg)};
}

// Existence was checked by the index; here: can the bytes be read, is the file non-empty, and (optionally) does
// it decode. "" when fine, else the problem text.
std::string read_check(const std::string& path, std::string* code) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    *code = "unreadable_image";
    return fmt::format("{}: cannot open: {}", path, std::strerror(errno));
  }
  char buf[64];
  ssize_t n;
  do {
    n = ::read(fd, buf, sizeof buf);
  } while (n < 0 && errno == EINTR);
  int err = errno;
  ::close(fd);
  if (n < 0) {
    *code = "unreadable_image";
    return fmt::format("{}: read error: {}", path, std::strerror(err));
  }
  if (n == 0) {
    *code = "empty_image";
    return fmt::format("{}: empty file", path);
  }
  return "";
}

std::vector<Problem> check_images(const PairIndex& index, const CheckOptions& opts) {
  std::vector<std::string> images = index.images();
  std::vector<Problem> found(images.size());
  std::vector<char> bad(images.size(), 0);
  auto check = [&](size_t i) {
    std::string path = index.path(images[i]);
    std::string code;
    std::string msg = read_check(path, &code);
    if (msg.empty() && opts.decode) {
      try {
        opts.decode(path);
      } catch (const std::exception& e) {
        code = "bad_image";
        msg = describe_exception(e);
        if (msg.rfind(path, 0) != 0) msg = path + ": " + msg;
      }
    }
    if (!msg.empty()) {
      found[i] = error(code, path, msg);
      bad[i] = 1;
    }
  };
  parallel_for(images.size(), pool_threads(opts.index.threads, images.size()), check);
  std::vector<Problem> out;
  for (size_t i = 0; i < images.size(); ++i)
    if (bad[i]) out.push_back(std::move(found[i]));
  return out;
}

// A labelled pair whose images lie in another scene's folder (train_tour/T/... named by a label file in train/S/):
// the folds are scene-disjoint by the label's folder, so such a pair sits in S's fold with T's images, and T's
// held-out score sees images it trained on. One warning per (S, T) with the first file and the count; images in a
// flat image folder (no scene folders) are not compared.
void check_image_scenes(const PairIndex& index, std::vector<Problem>& out) {
  struct Seen {
    std::string first, image;
    int64_t count = 0;
  };
  std::map<std::pair<std::string, std::string>, Seen> other;
  auto scene_of = [](const std::string& image) -> std::string {
    const std::filesystem::path p(image);
    const auto parent = p.parent_path();
    return parent.has_parent_path() && !parent.parent_path().empty() ? parent.filename().string() : "";
  };
  for (const auto& p : index.pairs) {
    if (!p.has_label || p.scene == ".") continue;
    for (const std::string* image : {&p.image_a, &p.image_b}) {
      const std::string s = scene_of(*image);
      if (s.empty() || s == p.scene) continue;
      auto& seen = other[{p.scene, s}];
      if (seen.count++ == 0) {
        seen.first = index.path(p.json_path);
        seen.image = *image;
      }
      break;
    }
  }
  for (const auto& [key, seen] : other)
    out.push_back(
        warning("other_scene_image", seen.first,
                fmt::format("{}: a label file of scene {} names {}, an image of scene {} ({} labelled pair(s) "
                            "like this): the pair is put in {}'s fold, so folds are not scene-disjoint",
                            seen.first, key.first, seen.image, key.second, seen.count, key.first)));
}

// The label against the closed form of docs/pairuav.md §3.2, with D from the frame numbers in the two image names.
void check_closed_form(const PairIndex& index, const CheckOptions& opts, std::vector<Problem>& out) {
  int64_t unknown = 0;
  std::string first_unknown;
  for (const auto& p : index.pairs) {
    if (!p.has_label) continue;
    std::string file = index.path(p.json_path);
    if (p.frame_a < 1 || p.frame_b < 1) {
      // "image-00" has a number but no frame (frames count from 1): that is an error, not an unknown frame.
      auto ra = frame_number(p.image_a), rb = frame_number(p.image_b);
      if (ra && rb)
        out.push_back(error("closed_form", file,
                            fmt::format("{}: frame numbers {} -> {} outside 1..{} (image names {}, {})", file, *ra, *rb,
                                        opts.frames, p.image_a, p.image_b)));
      else if (unknown++ == 0)
        first_unknown = file;
      continue;
    }
    if (p.frame_a > opts.frames || p.frame_b > opts.frames) {
      out.push_back(error("closed_form", file,
                          fmt::format("{}: frame numbers {} -> {} outside 1..{} (image names {}, {})", file, p.frame_a,
                                      p.frame_b, opts.frames, p.image_a, p.image_b)));
      continue;
    }
    int64_t d = frame_offset(p.frame_a, p.frame_b);
    double h = closed_form_heading(d), r = closed_form_range(d);
    double dh = heading_distance(p.heading, h), dr = std::fabs(p.range - r);
    if (!(dh <= opts.heading_tolerance) || !(dr <= opts.range_tolerance))
      out.push_back(
          error("closed_form", file,
                fmt::format("{}: label (heading_num {}, range_num {}) breaks the closed form for frames {} -> "
                            "{} (D = {}): expected heading wrap180(4D) = {} (off by {:.3g} deg), range "
                            "-0.5 D = {} (off by {:.3g} m)",
                            file, p.heading, p.range, p.frame_a, p.frame_b, d, h, dh, r, dr)));
  }
  if (unknown > 0)
    out.push_back(warning("no_frame_number", first_unknown,
                          fmt::format("{}: image names without a frame number (image-XX): the closed form is not "
                                      "checked for {} labelled pair(s) like this one",
                                      first_unknown, unknown)));
}

// "<fa>_<fb>.json" names (train) that disagree with the frames of the images they name.
void check_names(const PairIndex& index, std::vector<Problem>& out) {
  for (const auto& p : index.pairs) {
    if (p.frame_a < 1 || p.frame_b < 1) continue;
    std::string stem = std::filesystem::path(p.json_path).stem().string();
    auto us = stem.find('_');
    if (us == std::string::npos || us == 0 || us + 1 == stem.size()) continue;
    auto digits = [](const std::string& s) {
      return !s.empty() && s.size() < 7 && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
    };
    std::string a = stem.substr(0, us), b = stem.substr(us + 1);
    if (!digits(a) || !digits(b)) continue;
    if (std::stoi(a) != p.frame_a || std::stoi(b) != p.frame_b) {
      std::string file = index.path(p.json_path);
      out.push_back(warning("name_mismatch", file,
                            fmt::format("{}: file name says frames {} -> {} but image_a/image_b are frames {} -> {}",
                                        file, std::stoi(a), std::stoi(b), p.frame_a, p.frame_b)));
    }
  }
}

std::string list_some(const std::vector<std::string>& v, size_t max = 5) {
  std::string s;
  for (size_t i = 0; i < v.size() && i < max; ++i) s += (i ? ", " : "") + v[i];
  if (v.size() > max) s += fmt::format(", ... ({} in all)", v.size());
  return s;
}

// Per scene: duplicate ordered pairs (error), and missing ordered pairs / self-pairs among the images the scene
// uses (warnings: PairUAV lists every ordered pair, self-pairs included, docs/pairuav.md §4).
void check_scene_pairs(const PairIndex& index, const CheckOptions& opts, std::vector<Problem>& out) {
  std::unordered_map<std::string, std::vector<const Pair*>> by_scene;
  for (const auto& p : index.pairs) by_scene[p.scene].push_back(&p);
  for (const auto& scene : index.scenes) {
    const auto& members = by_scene[scene];
    std::string dir = index.path(split_name(index.split) + (scene == "." ? "" : "/" + scene));
    std::map<std::pair<std::string, std::string>, const Pair*> seen;
    std::set<std::string> images;
    for (const Pair* p : members) {
      images.insert(p->image_a);
      images.insert(p->image_b);
      auto [it, fresh] = seen.emplace(std::make_pair(p->image_a, p->image_b), p);
      if (!fresh) {
        std::string file = index.path(p->json_path);
        out.push_back(error("duplicate_pair", file,
                            fmt::format("{}: the same ordered pair ({} -> {}) as {}", file, p->image_a, p->image_b,
                                        index.path(it->second->json_path))));
      }
    }
    if (index.split == Split::Train && static_cast<int>(images.size()) != opts.frames)
      out.push_back(warning("image_count", dir,
                            fmt::format("{}: the scene's pairs use {} images (PairUAV has {} per building)", dir,
                                        images.size(), opts.frames)));
    if (images.size() > 4000) continue;  // not a PairUAV scene; the n^2 listing below would be unreadable
    std::vector<std::string> no_self, no_pair;
    for (const auto& a : images)
      for (const auto& b : images)
        if (!seen.count({a, b})) (a == b ? no_self : no_pair).push_back(a + " -> " + b);
    if (!no_self.empty())
      out.push_back(warning("missing_self_pairs", dir,
                            fmt::format("{}: {} of {} images have no self-pair: {}", dir, no_self.size(), images.size(),
                                        list_some(no_self))));
    if (!no_pair.empty())
      out.push_back(
          warning("missing_pairs", dir,
                  fmt::format("{}: {} of {} ordered pairs of its {} images are missing: {}", dir, no_pair.size(),
                              images.size() * (images.size() - 1), images.size(), list_some(no_pair))));
  }
}

}  // namespace

SplitReport check_split(const std::string& root, Split split, const CheckOptions& opts) {
  SplitReport rep;
  rep.split = split;
  const std::string sname = split_name(split);
  rep.present = std::filesystem::is_directory(std::filesystem::path(root) / sname);
  IndexOptions io = opts.index;
  io.errors = ErrorPolicy::Collect;
  io.scenes.clear();
  io.pairs_per_scene = 0;
  PairIndex index;
  try {
    index = load_pair_index(root, split, io);
  } catch (const Error& e) {
    rep.problems.push_back(error("layout", root, e.what()));
    return rep;
  }
  std::vector<Problem> found = std::move(index.problems);
  for (auto& p : check_images(index, opts)) found.push_back(std::move(p));
  check_closed_form(index, opts, found);
  if (split == Split::Train) check_names(index, found);
  if (split == Split::Train) check_image_scenes(index, found);
  check_scene_pairs(index, opts, found);
  if (index.pairs.empty() && std::none_of(found.begin(), found.end(), [](const Problem& p) { return p.is_error(); }))
    found.push_back(error("no_pairs", index.path(sname), fmt::format("{}: no label files", index.path(sname))));
  std::stable_sort(found.begin(), found.end(), [](const Problem& a, const Problem& b) {
    if (a.is_error() != b.is_error()) return a.is_error();
    return a.file < b.file;
  });
  rep.problems = std::move(found);
  rep.scenes = static_cast<int64_t>(index.scenes.size());
  rep.images = static_cast<int64_t>(index.images().size());
  rep.pairs = static_cast<int64_t>(index.pairs.size());
  rep.labelled = std::count_if(index.pairs.begin(), index.pairs.end(), [](const Pair& p) { return p.has_label; });
  return rep;
}

}  // namespace airalign::data
