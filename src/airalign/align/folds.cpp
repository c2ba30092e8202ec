#include "airalign/align/folds.h"

#include <algorithm>
#include <map>

#include "airalign/common/error.h"

namespace airalign::align {

uint64_t splitmix64(uint64_t& state) {
  uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

uint64_t mix_seed(uint64_t seed, uint64_t a, uint64_t b) {
  uint64_t s = seed;
  uint64_t x = splitmix64(s);
  s = x ^ (a * 0xd1b54a32d192ed03ULL);
  x = splitmix64(s);
  s = x ^ (b * 0x8cb92ba72f3d8dd7ULL);
  return splitmix64(s);
}

namespace {

// Uniform integer in [0, n) without modulo bias.
uint64_t below(uint64_t& state, uint64_t n) {
  const uint64_t limit = UINT64_MAX - UINT64_MAX % n;
  for (;;) {
    uint64_t x = splitmix64(state);
    if (x < limit) return x % n;
  }
}

}  // namespace

SceneFolds make_scene_folds(const std::vector<std::string>& row_scenes, int64_t k, uint64_t seed) {
  if (k < 2) fail("folds: K must be at least 2, got {}", k);
  std::vector<std::string> scenes(row_scenes.begin(), row_scenes.end());
  std::sort(scenes.begin(), scenes.end());
  scenes.erase(std::unique(scenes.begin(), scenes.end()), scenes.end());
  if (static_cast<int64_t>(scenes.size()) < k)
    fail("folds: {} scene(s) cannot be split into {} scene-disjoint folds (need at least one scene per fold)",
         scenes.size(), k);
  uint64_t state = mix_seed(seed, 0x666f6c6473ULL);  // "folds"
  for (size_t i = scenes.size() - 1; i > 0; --i) std::swap(scenes[i], scenes[below(state, i + 1)]);
  SceneFolds f;
  f.seed = seed;
  f.scenes.resize(static_cast<size_t>(k));
  std::map<std::string, int> fold_of;
  for (size_t i = 0; i < scenes.size(); ++i) {
    int fold = static_cast<int>(i % static_cast<size_t>(k));
    f.scenes[fold].push_back(scenes[i]);
    fold_of[scenes[i]] = fold;
  }
  for (auto& s : f.scenes) std::sort(s.begin(), s.end());
  f.row_fold.reserve(row_scenes.size());
  for (const auto& s : row_scenes) f.row_fold.push_back(fold_of.at(s));
  return f;
}

int SceneFolds::fold_of_scene(const std::string& scene) const {
  for (size_t i = 0; i < scenes.size(); ++i)
    if (std::binary_search(scenes[i].begin(), scenes[i].end(), scene)) return static_cast<int>(i);
  return -1;
}

std::vector<int64_t> SceneFolds::rows_in(int fold) const {
  std::vector<int64_t> r;
  for (size_t i = 0; i < row_fold.size(); ++i)
    if (row_fold[i] == fold) r.push_back(static_cast<int64_t>(i));
  return r;
}

std::vector<int64_t> SceneFolds::rows_not_in(int fold) const {
  std::vector<int64_t> r;
  for (size_t i = 0; i < row_fold.size(); ++i)
    if (row_fold[i] != fold) r.push_back(static_cast<int64_t>(i));
  return r;
}

nlohmann::json SceneFolds::to_json() const {
  nlohmann::json folds = nlohmann::json::array();
  std::vector<int64_t> rows(scenes.size(), 0);
  for (int f : row_fold) ++rows[static_cast<size_t>(f)];
  for (size_t i = 0; i < scenes.size(); ++i) folds.push_back({{"fold", i}, {"scenes", scenes[i]}, {"rows", rows[i]}});
  return {{"k", k()}, {"seed", seed}, {"folds", folds}};
}

}  // namespace airalign::align
