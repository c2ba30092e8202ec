// Scene selection and per-scene subsampling of a PairIndex, for users who cannot afford all 2M pairs. The random
// streams are our own (splitmix64 + unbiased bounded draws), not <random>'s distributions, whose output differs
// between standard libraries: the same seed gives the same pairs everywhere.
#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <unordered_map>

#include "airalign/common/error.h"
#include "airalign/data/index_cache.h"
#include "airalign/data/pairuav.h"

namespace airalign::data {

namespace {

class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(seed) {}
  uint64_t next() {
    uint64_t z = (s_ += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, n), n > 0 (Lemire's multiply-shift with rejection: no modulo bias).
  uint64_t below(uint64_t n) {
    unsigned __int128 m = static_cast<unsigned __int128>(next()) * n;
    auto lo = static_cast<uint64_t>(m);
    if (lo < n) {
      uint64_t t = (0 - n) % n;
      while (lo < t) {
        m = static_cast<unsigned __int128>(next()) * n;
        lo = static_cast<uint64_t>(m);
      }
    }
    return static_cast<uint64_t>(m >> 64);
  }

 private:
  uint64_t s_;
};

// k distinct positions of [0, n), in ascending order (partial Fisher-Yates).
std::vector<size_t> choose(size_t n, size_t k, Rng& rng) {
  std::vector<size_t> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = i;
  k = std::min(k, n);
  for (size_t i = 0; i < k; ++i) std::swap(v[i], v[i + rng.below(n - i)]);
  v.resize(k);
  std::sort(v.begin(), v.end());
  return v;
}

uint64_t scene_seed(uint64_t seed, const std::string& scene) {
  uint64_t h = detail::fnv1a(&seed, sizeof seed);
  return detail::fnv1a(scene.data(), scene.size(), h);
}

int64_t offset_of(const Pair& p) {
  if (auto d = p.offset()) return *d;
  if (p.has_label) {
    double d = -2.0 * p.range;  // range = -0.5 D (docs/pairuav.md §3.2)
    double r = std::round(d);
    if (std::fabs(d - r) < 1e-6) return static_cast<int64_t>(r);
    fail("{}: range_num {} is not a half-metre multiple: no frame offset D for balanced subsampling", p.json_path,
         p.range);
  }
  fail(
      "{}: balanced subsampling needs the frame offset D, but the image names carry no frame numbers "
      "(image-XX) and the pair has no label; use uniform subsampling",
      p.json_path);
}

// Positions (into `members`) of a D-balanced draw of k: every D value present gets floor(k/B) or one more, values
// with fewer pairs than their share give the rest to the others (water-filling), and which values get the extra
// one is drawn at random, so that across scenes every D is drawn about equally often.
std::vector<size_t> balanced(const std::vector<const Pair*>& members, size_t k, Rng& rng) {
  std::map<int64_t, std::vector<size_t>> bins;  // D -> positions, ascending D: a fixed order for the draws
  for (size_t i = 0; i < members.size(); ++i) bins[offset_of(*members[i])].push_back(i);
  std::vector<std::vector<size_t>*> order;
  for (auto& [d, v] : bins) order.push_back(&v);
  std::stable_sort(order.begin(), order.end(), [](auto* a, auto* b) { return a->size() < b->size(); });
  std::vector<size_t> quota(order.size(), 0);
  size_t remaining = std::min(k, members.size()), left = order.size(), i = 0;
  for (; i < order.size(); ++i, --left) {
    size_t share = remaining / left;
    if (order[i]->size() > share) break;
    quota[i] = order[i]->size();
    remaining -= quota[i];
  }
  if (i < order.size()) {
    // Every bin from i on holds more than remaining / left pairs, so base and base + 1 both fit.
    size_t base = remaining / left, extra = remaining % left;
    for (size_t j = i; j < order.size(); ++j) quota[j] = base;
    for (size_t j : choose(left, extra, rng)) ++quota[i + j];
  }
  std::vector<size_t> out;
  for (size_t b = 0; b < order.size(); ++b)
    for (size_t j : choose(order[b]->size(), quota[b], rng)) out.push_back((*order[b])[j]);
  std::sort(out.begin(), out.end());
  return out;
}

void rebuild_scenes(PairIndex& index) {
  std::set<std::string> present;
  for (const auto& p : index.pairs) present.insert(p.scene);
  std::vector<std::string> kept;
  for (const auto& s : index.scenes)
    if (present.count(s)) kept.push_back(s);
  index.scenes = std::move(kept);
}

}  // namespace

void select_scenes(PairIndex& index, const std::vector<std::string>& scenes) {
  std::set<std::string> want(scenes.begin(), scenes.end());
  std::set<std::string> have(index.scenes.begin(), index.scenes.end());
  for (const auto& s : want)
    if (!have.count(s))
      fail("scene \"{}\" not found in {} ({} scenes with label files, e.g. \"{}\")", s,
           index.path(split_name(index.split)), index.scenes.size(), index.scenes.empty() ? "" : index.scenes.front());
  std::vector<Pair> kept;
  for (auto& p : index.pairs)
    if (want.count(p.scene)) kept.push_back(std::move(p));
  index.pairs = std::move(kept);
  rebuild_scenes(index);
}

SubsampleMode parse_subsample_mode(const std::string& text) {
  if (text == "uniform") return SubsampleMode::Uniform;
  if (text == "balanced") return SubsampleMode::Balanced;
  usage_fail("--subsample must be uniform or balanced, got \"{}\"", text);
}

const char* subsample_mode_name(SubsampleMode m) {
  return m == SubsampleMode::Uniform ? "uniform" : "balanced";
}

void subsample_pairs(PairIndex& index, int64_t k, SubsampleMode mode, uint64_t seed) {
  if (k <= 0) return;
  std::unordered_map<std::string, std::vector<size_t>> by_scene;  // positions in official order
  for (size_t i = 0; i < index.pairs.size(); ++i) by_scene[index.pairs[i].scene].push_back(i);
  std::vector<char> keep(index.pairs.size(), 0);
  for (const auto& [scene, pos] : by_scene) {
    Rng rng(scene_seed(seed, scene));
    std::vector<size_t> chosen;
    if (mode == SubsampleMode::Uniform) {
      chosen = choose(pos.size(), static_cast<size_t>(k), rng);
    } else {
      std::vector<const Pair*> members;
      for (size_t i : pos) members.push_back(&index.pairs[i]);
      chosen = balanced(members, static_cast<size_t>(k), rng);
    }
    for (size_t j : chosen) keep[pos[j]] = 1;
  }
  std::vector<Pair> kept;
  for (size_t i = 0; i < index.pairs.size(); ++i)
    if (keep[i]) kept.push_back(std::move(index.pairs[i]));
  index.pairs = std::move(kept);
  rebuild_scenes(index);
}

}  // namespace airalign::data
