// Synthetic feature stores for the align tests: PairUAV-like labels (frame offset D of two frames 1..54,
// heading = wrap180(4 D) with the real labels' float noise, range = −0.5 D, docs/pairuav.md §3.2) and features that are
// a smooth invertible function of (cos θ, sin θ, range / 132): f = tanh(A z + b) with fixed random A, b. So the
// labels are a smooth function of the features and the heads can learn them.
#pragma once

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "airalign/common/circular.h"
#include "airalign/features/store.h"
#include "closed_form.h"

namespace airalign::test {

struct SynthOptions {
  int scenes = 6;
  int pairs_per_scene = 400;  // includes `self_per_scene` self-pairs
  int self_per_scene = 8;
  int64_t cam_dim = 12, pts_dim = 10;
  bool labels = true;
  uint64_t seed = 7;
  std::string dtype = "f16";
  bool nan_feature = false;   // put a NaN into one feature value
  std::vector<int64_t> drop;  // pair indices left out of the store (gaps)
  int shards_per_scene = 2;
  std::string recipe = "synthetic-test";
  double feature_offset = 0;  // added to f_cam before the tanh: other features, the same settings and fingerprint
};

struct SynthRow {
  int64_t pair_index;
  std::string scene;
  int fa, fb;
  double heading, range;
};

inline std::vector<SynthRow> synth_rows(const SynthOptions& o) {
  std::mt19937_64 rng(o.seed);
  std::uniform_int_distribution<int> frame(1, 54);
  std::vector<SynthRow> rows;
  int64_t idx = 0;
  for (int s = 0; s < o.scenes; ++s) {
    for (int p = 0; p < o.pairs_per_scene; ++p) {
      SynthRow r;
      r.pair_index = idx++;
      r.scene = "s" + std::to_string(100 + s);
      r.fa = frame(rng);
      r.fb = p < o.self_per_scene ? r.fa : frame(rng);
      if (p >= o.self_per_scene)
        while (r.fb == r.fa) r.fb = frame(rng);
      const int64_t d = spec_step(r.fb) - spec_step(r.fa);
      r.heading = angles::wrap180(4.0 * static_cast<double>(d));
      // the real labels carry float noise around the grid values (docs/pairuav.md §3.2)
      if (r.heading == 0.0 && d != 0) r.heading = (p % 2) ? -2.842170943040401e-14 : 2.842170943040401e-14;
      r.range = -0.5 * static_cast<double>(d);
      rows.push_back(r);
    }
  }
  return rows;
}

// Writes a complete store to `dir` and returns its rows (before `drop`).
inline std::vector<SynthRow> write_synth_store(const std::string& dir, const SynthOptions& o) {
  auto rows = synth_rows(o);
  features::StoreSpec spec;
  spec.split = o.labels ? "train" : "test";
  spec.feature_recipe = o.recipe;
  spec.backbone_file = "none";
  spec.backbone_size = 1;
  spec.backbone_sha256 = "0";
  spec.cam_dim = o.cam_dim;
  spec.pts_dim = o.pts_dim;
  spec.labels = o.labels;
  spec.store_dtype = o.dtype;
  std::vector<SynthRow> kept;
  for (const auto& r : rows)
    if (std::find(o.drop.begin(), o.drop.end(), r.pair_index) == o.drop.end()) kept.push_back(r);
  for (const auto& r : kept)
    spec.pairs.push_back({r.pair_index, r.scene, "x/" + std::to_string(r.pair_index) + ".json",
                          r.scene + "/image-" + std::to_string(r.fa), r.scene + "/image-" + std::to_string(r.fb)});
  // Shards: each scene split into shards_per_scene interleaved parts, written in reverse order (row order must
  // come from pair_index, not from the shard layout).
  std::map<std::string, std::vector<std::vector<size_t>>> by_scene;
  for (size_t i = 0; i < kept.size(); ++i) {
    auto& v = by_scene[kept[i].scene];
    v.resize(static_cast<size_t>(o.shards_per_scene));
    v[i % static_cast<size_t>(o.shards_per_scene)].push_back(i);
  }
  std::vector<std::vector<size_t>> shard_rows;
  for (auto& [scene, parts] : by_scene)
    for (size_t k = 0; k < parts.size(); ++k) {
      if (parts[k].empty()) continue;
      features::ShardPlan p;
      p.name = scene + "_" + std::to_string(k);
      p.scene = scene;
      for (auto it = parts[k].rbegin(); it != parts[k].rend(); ++it) p.pair_index.push_back(kept[*it].pair_index);
      spec.shards.push_back(p);
      shard_rows.emplace_back(parts[k].rbegin(), parts[k].rend());
    }
  at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(1234);
  auto A = at::randn({o.cam_dim, 3}, gen, at::kDouble) * 1.2;
  auto a = at::randn({o.cam_dim}, gen, at::kDouble) * 0.3;
  auto B = at::randn({o.pts_dim, 3}, gen, at::kDouble) * 1.2;
  auto b = at::randn({o.pts_dim}, gen, at::kDouble) * 0.3;
  features::StoreWriter w(dir, spec);
  bool nan_done = false;
  for (size_t s = 0; s < spec.shards.size(); ++s) {
    const auto& rs = shard_rows[s];
    const int64_t n = static_cast<int64_t>(rs.size());
    auto z = at::empty({n, 3}, at::kDouble);
    std::vector<int64_t> pi;
    std::vector<double> h, r;
    for (int64_t i = 0; i < n; ++i) {
      const auto& row = kept[rs[static_cast<size_t>(i)]];
      z[i][0] = std::cos(row.heading * M_PI / 180.0);
      z[i][1] = std::sin(row.heading * M_PI / 180.0);
      z[i][2] = row.range / 132.0;
      pi.push_back(row.pair_index);
      h.push_back(row.heading);
      r.push_back(row.range);
    }
    features::ShardData d;
    d.name = spec.shards[s].name;
    d.device = "cpu";
    d.pair_index = at::tensor(pi, at::kLong);
    d.f_cam = at::tanh(at::matmul(z, A.t()) + a + o.feature_offset).to(at::kFloat);
    d.f_pts = at::tanh(at::matmul(z, B.t()) + b).to(at::kFloat);
    if (o.nan_feature && !nan_done) {
      d.f_pts[0][1] = NAN;
      nan_done = true;
    }
    if (o.labels) {
      d.heading = at::tensor(h, at::kDouble);
      d.range = at::tensor(r, at::kDouble);
    }
    w.write_shard(d);
  }
  return rows;
}

}  // namespace airalign::test
