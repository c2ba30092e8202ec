// Small PairUAV-layout trees for the data-layer tests (docs/pairuav.md §2). Labels are computed here from the closed form
// as the spec states it (docs/pairuav.md §3.2), independently of src/airalign/data/labels.cpp.
#pragma once

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>

#include "test_util.h"

namespace airalign::test {

inline double spec_step(int f) {
  return f == 1 ? 0.0 : 4.0 + 5.0 * (f - 2);
}
// wrap180 into [-180, 180), written out from the spec's definition.
inline double spec_heading(int fa, int fb) {
  double h = 4.0 * (spec_step(fb) - spec_step(fa));
  while (h >= 180.0) h -= 360.0;
  while (h < -180.0) h += 360.0;
  return h;
}
inline double spec_range(int fa, int fb) {
  return -0.5 * (spec_step(fb) - spec_step(fa));
}

class Tree {
 public:
  std::string root() const { return dir_.str("pairUAV"); }
  std::filesystem::path path(const std::string& rel) const { return std::filesystem::path(root()) / rel; }

  void write(const std::string& rel, const std::string& content) const {
    auto p = path(rel);
    std::filesystem::create_directories(p.parent_path());
    std::ofstream out(p, std::ios::binary | std::ios::trunc);
    out << content;
    if (!out) throw std::runtime_error("cannot write " + p.string());
  }
  // Any bytes will do: the index checks existence, `data check` readability.
  void image(const std::string& rel) const { write(rel, "\xff\xd8\xff\xe0 not really a jpeg"); }

  static std::string frame_name(int f) {
    char b[32];
    std::snprintf(b, sizeof b, "image-%02d.jpeg", f);
    return b;
  }
  static std::string pair_name(int fa, int fb) {
    char b[32];
    std::snprintf(b, sizeof b, "%02d_%02d.json", fa, fb);
    return b;
  }
  static std::string num(double v) {
    char b[64];
    std::snprintf(b, sizeof b, "%.17g", v);
    return b;
  }
  static std::string train_json(const std::string& scene, int fa, int fb, double h, double r) {
    return "{\"image_a\": \"" + scene + "/" + frame_name(fa) + "\", \"image_b\": \"" + scene + "/" + frame_name(fb) +
           "\", \"heading_num\": " + num(h) + ", \"range_num\": " + num(r) + "}";
  }

  // train/<scene>/<fa>_<fb>.json for every ordered pair of frames 1..frames (self-pairs included) with closed-form
  // labels, and train_tour/<scene>/image-XX.jpeg.
  void train_scene(const std::string& scene, int frames) const {
    for (int f = 1; f <= frames; ++f) image("train_tour/" + scene + "/" + frame_name(f));
    for (int a = 1; a <= frames; ++a)
      for (int b = 1; b <= frames; ++b)
        write("train/" + scene + "/" + pair_name(a, b), train_json(scene, a, b, spec_heading(a, b), spec_range(a, b)));
  }

  // test/<group>/<NNNN>.json for every ordered pair of `ids` and test_tour/<id>.webp.
  void test_group(const std::string& group, const std::vector<std::string>& ids) const {
    for (const auto& id : ids) image("test_tour/" + id + ".webp");
    int n = 0;
    for (const auto& a : ids)
      for (const auto& b : ids) {
        char name[32];
        std::snprintf(name, sizeof name, "%04d.json", n++);
        write("test/" + group + "/" + name, "{\"image_a\": \"" + a + ".webp\", \"image_b\": \"" + b + ".webp\"}");
      }
  }

  // The index cache treats files changed within ~0.1 s of a scan as possibly still changing (racy) and re-reads
  // them next time; tests that want a cache hit let the tree settle first.
  static void settle() { std::this_thread::sleep_for(std::chrono::milliseconds(150)); }

 private:
  TempDir dir_;
};

}  // namespace airalign::test
