// π³ against the reference's golden fixtures (tests/data/pi3_tiny, see its README): float64 at 1e-10 and float32
// at 2e-5 of max(1, max|ref|), both cases (b1n2, b2n3), the RoPE and pos-embed-interpolation unit files, the full
// model's key layout, and view-order equivariance.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <fstream>
#include <iostream>
#include <set>
#include <sstream>

#include "airalign/io/safetensors.h"
#include "airalign/pi3/model.h"
#include "test_util.h"

namespace airalign::pi3 {
namespace {

using test::data_path;
using test::scaled_diff;

struct Tiny {
  Pi3 model{nullptr};
  explicit Tiny(c10::ScalarType dtype) {
    auto cfg = Pi3Config::from_file(data_path("pi3_tiny/config.json"));
    auto file = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
    model = Pi3(cfg);
    load_weights(*model, file, Precision::make(dtype, at::kCPU));
  }
};

void compare_all(const Taps& taps, const std::string& fixture, double tol, const std::string& label) {
  auto ref = io::SafetensorsFile::open(data_path(fixture));
  int compared = 0;
  double worst = 0;
  std::string worst_name;
  for (const auto& e : ref->tensors()) {
    auto it = taps.find(e.name);
    ASSERT_NE(it, taps.end()) << label << ": no tap named " << e.name;
    auto r = ref->tensor(e.name);
    ASSERT_EQ(it->second.sizes(), r.sizes()) << label << ": shape of " << e.name;
    if (r.scalar_type() == at::kLong) {
      EXPECT_TRUE(at::equal(it->second.to(at::kLong), r)) << label << ": " << e.name << " differs (must be exact)";
    } else {
      double d = scaled_diff(it->second, r);
      EXPECT_LE(d, tol) << label << ": " << e.name << " scaled diff " << d;
      if (d > worst) worst = d, worst_name = e.name;
    }
    ++compared;
  }
  EXPECT_GE(compared, 16) << label;
  std::cout << label << ": " << compared << " tensors, worst scaled diff " << worst << " (" << worst_name << ")\n";
}

Taps run(const Tiny& t, const std::string& fixture, c10::ScalarType dtype) {
  auto ref = io::SafetensorsFile::open(data_path(fixture));
  at::NoGradGuard ng;
  Taps taps;
  t.model->forward(ref->tensor("images").to(dtype), &taps);
  return taps;
}

TEST(Pi3Fixture, Float64MatchesReferenceB1N2) {
  Tiny t(at::kDouble);
  compare_all(run(t, "pi3_tiny/outputs.safetensors", at::kDouble), "pi3_tiny/outputs.safetensors", 1e-10, "f64 b1n2");
}

TEST(Pi3Fixture, Float64MatchesReferenceB2N3) {
  Tiny t(at::kDouble);
  compare_all(run(t, "pi3_tiny/outputs_b2n3.safetensors", at::kDouble), "pi3_tiny/outputs_b2n3.safetensors", 1e-10,
              "f64 b2n3");
}

TEST(Pi3Fixture, Float32MatchesReferenceBothCases) {
  Tiny t(at::kFloat);
  compare_all(run(t, "pi3_tiny/outputs.safetensors", at::kFloat), "pi3_tiny/outputs.safetensors", 2e-5, "f32 b1n2");
  compare_all(run(t, "pi3_tiny/outputs_b2n3.safetensors", at::kFloat), "pi3_tiny/outputs_b2n3.safetensors", 2e-5,
              "f32 b2n3");
}

TEST(Pi3Fixture, FeaturePathEqualsFullForward) {
  Tiny t(at::kDouble);
  auto taps = run(t, "pi3_tiny/outputs_b2n3.safetensors", at::kDouble);
  at::NoGradGuard ng;
  auto tokens = taps.at("enc_patch_tokens");
  auto f = t.model->features(tokens, 2, 3, 4, 3);
  EXPECT_LE(scaled_diff(f.cam, taps.at("cam_more_mlps")), 1e-13);
  EXPECT_LE(scaled_diff(f.pts, taps.at("point_dec_patch_mean")), 1e-13);
}

TEST(Pi3Fixture, ViewOrderReversalReversesOutputs) {
  Tiny t(at::kDouble);
  auto ref = io::SafetensorsFile::open(data_path("pi3_tiny/outputs_b2n3.safetensors"));
  auto imgs = ref->tensor("images").clone();
  at::NoGradGuard ng;
  auto a = t.model->forward(imgs);
  auto b = t.model->forward(imgs.flip({1}));
  EXPECT_LE(scaled_diff(b.points.flip({1}), a.points), 1e-12);
  EXPECT_LE(scaled_diff(b.local_points.flip({1}), a.local_points), 1e-12);
  EXPECT_LE(scaled_diff(b.conf.flip({1}), a.conf), 1e-12);
  EXPECT_LE(scaled_diff(b.camera_poses.flip({1}), a.camera_poses), 1e-12);
  // and it is not trivially symmetric: the two views differ
  EXPECT_GT(scaled_diff(a.points.select(1, 0), a.points.select(1, 1)), 1e-3);
}

TEST(Pi3Unit, RopeMatchesReference) {
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/unit_rope.safetensors"));
  auto pos = f->tensor("rope_pos");
  for (auto [in, out, dt, tol] : {std::tuple{"rope_in", "rope_out", at::kDouble, 1e-12},
                                  std::tuple{"rope_in_f32", "rope_out_f32", at::kFloat, 1e-6}}) {
    auto x = f->tensor(in);
    auto tables = make_rope_tables(pos, x.size(-1), 100.0, dt);
    auto y = apply_rope(x, tables);
    EXPECT_EQ(y.scalar_type(), dt);
    EXPECT_LE(scaled_diff(y, f->tensor(out)), tol) << in;
  }
}

TEST(Pi3Unit, PosEmbedInterpolationMatchesReference) {
  auto w = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/unit_interp.safetensors"));
  auto pe = w->tensor("encoder.pos_embed");
  auto a = interpolate_pos_embed(pe, 4, 3, true, 0.0, "bicubic", at::kFloat);
  auto b = interpolate_pos_embed(pe, 27, 48, true, 0.0, "bicubic", at::kFloat);
  EXPECT_LE(scaled_diff(a, f->tensor("pos_embed_interp_4x3")), 1e-6);
  EXPECT_LE(scaled_diff(b, f->tensor("pos_embed_interp_27x48")), 1e-6);
  // float64 model dtype keeps the float32 island: same values as the f32 result, upcast
  auto c = interpolate_pos_embed(pe.to(at::kDouble), 4, 3, true, 0.0, "bicubic", at::kDouble);
  EXPECT_EQ(scaled_diff(c, f->tensor("pos_embed_interp_4x3")), 0.0);
  // the non-antialiased kernel is far off (what the check exists to catch)
  auto wrong = interpolate_pos_embed(pe, 4, 3, false, 0.0, "bicubic", at::kFloat);
  EXPECT_GT(scaled_diff(wrong, f->tensor("pos_embed_interp_4x3")), 1e-2);
}

TEST(Pi3Layout, FullModelKeysEqualReferenceList) {
  std::ifstream in(data_path("pi3_full_keys.tsv"));
  ASSERT_TRUE(in) << "pi3_full_keys.tsv";
  std::map<std::string, std::vector<int64_t>> ref;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::stringstream ss(line);
    std::string key, shape;
    std::getline(ss, key, '\t');
    std::getline(ss, shape, '\t');
    std::vector<int64_t> dims;
    std::stringstream sh(shape);
    std::string d;
    while (std::getline(sh, d, 'x')) dims.push_back(std::stoll(d));
    ref[key] = dims;
  }
  ASSERT_EQ(ref.size(), 1210u);
  Pi3 model(Pi3Config::full());
  auto layout = state_layout(*model);
  std::map<std::string, std::vector<int64_t>> ours(layout.begin(), layout.end());
  EXPECT_EQ(ours.size(), layout.size()) << "duplicate names";
  for (const auto& [k, s] : ref) {
    auto it = ours.find(k);
    if (it == ours.end()) {
      ADD_FAILURE() << "missing " << k;
      continue;
    }
    EXPECT_EQ(it->second, s) << k;
  }
  for (const auto& [k, s] : ours) EXPECT_TRUE(ref.count(k)) << "unexpected " << k;
  EXPECT_EQ(count_parameters(*model), 958696732);
}

}  // namespace
}  // namespace airalign::pi3
