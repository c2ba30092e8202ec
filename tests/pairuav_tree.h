// Small PairUAV-layout trees for the tests (docs/pairuav.md §2): Tree writes label files and images by hand, with
// labels from the closed form as the spec states it (closed_form.h, independently of src/airalign/data/labels.cpp);
// small_synth_options describes a small tree rendered by `airalign synth`. Also the index options the tests load
// with.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "airalign/data/pairuav.h"
#include "airalign/data/synth.h"
#include "closed_form.h"
#include "test_util.h"

namespace airalign::test {

// Index options without progress output and, by default, without the cache.
inline data::IndexOptions quiet_index(data::CacheMode cache = data::CacheMode::Off) {
  data::IndexOptions o;
  o.cache = cache;
  o.progress = false;
  return o;
}

// data::generate_synth's options for a tree in `out` of `train_scenes` buildings and `test_scenes` groups of
// `frames` frames each, `image_size` pixels square (no progress output).
inline data::SynthOptions small_synth_options(const std::filesystem::path& out, int train_scenes, int test_scenes,
                                              int frames, int image_size, uint64_t seed) {
  data::SynthOptions o;
  o.out_dir = out;
  o.train_scenes = train_scenes;
  o.test_scenes = test_scenes;
  o.frames = frames;
  o.image_size = image_size;
  o.seed = seed;
  o.progress = false;
  return o;
}

class Tree {
 public:
  std::string root() const { return dir_.str("pairUAV"); }
  std::filesystem::path path(const std::string& rel) const { return std::filesystem::path(root()) / rel; }

  void write(const std::string& rel, const std::string& content) const { write_file(path(rel), content); }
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
