// Scene-disjoint K-fold assignment (docs/method.md §5): every scene (PairUAV: building) lands in exactly one
// fold, fold sizes differ by at most one scene, and the assignment is a pure function of the scene set, K and the
// seed (independent of row order, platform and standard library). Pure C++: no torch.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace airalign::align {

struct SceneFolds {
  uint64_t seed = 0;
  std::vector<std::vector<std::string>> scenes;  // scenes[f]: fold f's scenes, sorted; K = scenes.size()
  // Fold of every row of the table the folds were made for (same order as its rows).
  std::vector<int> row_fold;

  // K, the number of folds: the training config's `folds` the assignment was made with, held nowhere else here.
  int64_t k() const { return static_cast<int64_t>(scenes.size()); }
  int fold_of_scene(const std::string& scene) const;  // -1 when absent
  std::vector<int64_t> rows_in(int fold) const;       // row numbers whose fold is `fold`, ascending
  std::vector<int64_t> rows_not_in(int fold) const;
  nlohmann::json to_json() const;  // {"k", "seed", "folds": [{"fold", "scenes": [...], "rows"}]}
};

// Distinct scenes are sorted, shuffled by a seeded Fisher–Yates (splitmix64 stream, rejection-sampled indices:
// the same on every platform), and dealt round-robin: scene i of the shuffled list goes to fold i mod K.
// Fails when there are fewer scenes than folds.
SceneFolds make_scene_folds(const std::vector<std::string>& row_scenes, int64_t k, uint64_t seed);

// splitmix64: the seed mixer used for every seeded stream of the trainer (folds, initialisation, batch order).
uint64_t splitmix64(uint64_t& state);
uint64_t mix_seed(uint64_t seed, uint64_t a, uint64_t b = 0);

}  // namespace airalign::align
