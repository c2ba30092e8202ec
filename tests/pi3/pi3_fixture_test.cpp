// π³ against the reference's golden fixtures (tests/data/pi3_tiny, see its README): float64 at 1e-10 and float32
// at 2e-5 of max(1, max|ref|), both cases (b1n2, b2n3), the RoPE and pos-embed-interpolation unit files, the full
// model's key layout, and view-order equivariance.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/version.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <iostream>
#include <set>
#include <sstream>
#include <vector>

#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/layout.h"
#include "airalign/pi3/model.h"
#include "test_util.h"

namespace airalign::pi3 {
namespace {

using test::data_path;
using test::scaled_diff;

// Tolerances (scaled diff, tests/data/pi3_tiny/README.md's measure) against the float64 reference. The reference ran
// libtorch 1.13's float32 pos-embed resize (docs/pi3.md §3); libtorch 2.x's kernel gives results about one float32
// ulp away (measured: 2.5e-8 on the 4x3 grid), and a float64 run carries that into every later tensor at the same
// size. So a float64 run matches at 1e-10 on 1.13, and at 1e-7 on 2.x; with the reference's resized table put in
// (kF64GivenTheIsland) every tensor matches at 1e-10 on both, which is what shows that the rest of the 2.x path
// (fused attention included) computes the same numbers.
constexpr double kF64Tol = test::kFixtureF64Tol;
constexpr double kF64GivenTheIsland = test::kFixtureF64GivenTheIsland;
constexpr double kF32Tol = test::kFixtureF32Tol;

struct Tiny {
  Pi3 model{nullptr};
  explicit Tiny(c10::ScalarType dtype) {
    auto cfg = Pi3Config::from_file(data_path("pi3_tiny/config.json"));
    auto file = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
    model = Pi3(cfg);
    load_weights(*model, file, Precision::make(dtype, test::device()));
  }
  // The reference's own resized pos-embed table for the fixture's 4x3 grid.
  void use_reference_pos_embed() const {
    auto ref = io::SafetensorsFile::open(data_path("pi3_tiny/outputs.safetensors"));
    model->encoder->set_pos_embed_for(4, 3, io::tensor(*ref, "enc_pos_embed_interp"));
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
    auto r = io::tensor(*ref, e.name);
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
  t.model->forward(io::tensor(*ref, "images").to(test::device(), dtype), &taps);
  return taps;
}

TEST(Pi3Fixture, Float64MatchesReferenceB1N2) {
  Tiny t(at::kDouble);
  compare_all(run(t, "pi3_tiny/outputs.safetensors", at::kDouble), "pi3_tiny/outputs.safetensors", kF64Tol, "f64 b1n2");
}

TEST(Pi3Fixture, Float64MatchesReferenceB2N3) {
  Tiny t(at::kDouble);
  compare_all(run(t, "pi3_tiny/outputs_b2n3.safetensors", at::kDouble), "pi3_tiny/outputs_b2n3.safetensors", kF64Tol,
              "f64 b2n3");
}

TEST(Pi3Fixture, Float64GivenTheReferencePosEmbedMatchesAt1e10OnEveryStack) {
  Tiny t(at::kDouble);
  t.use_reference_pos_embed();
  compare_all(run(t, "pi3_tiny/outputs.safetensors", at::kDouble), "pi3_tiny/outputs.safetensors", kF64GivenTheIsland,
              "f64 b1n2, reference pos-embed");
  compare_all(run(t, "pi3_tiny/outputs_b2n3.safetensors", at::kDouble), "pi3_tiny/outputs_b2n3.safetensors",
              kF64GivenTheIsland, "f64 b2n3, reference pos-embed");
}

TEST(Pi3Fixture, Float32MatchesReferenceBothCases) {
  Tiny t(at::kFloat);
  compare_all(run(t, "pi3_tiny/outputs.safetensors", at::kFloat), "pi3_tiny/outputs.safetensors", kF32Tol, "f32 b1n2");
  compare_all(run(t, "pi3_tiny/outputs_b2n3.safetensors", at::kFloat), "pi3_tiny/outputs_b2n3.safetensors", kF32Tol,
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
  auto imgs = io::tensor(*ref, "images").clone();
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
  auto pos = io::tensor(*f, "rope_pos");
  for (auto [in, out, dt, tol] : {std::tuple{"rope_in", "rope_out", at::kDouble, 1e-12},
                                  std::tuple{"rope_in_f32", "rope_out_f32", at::kFloat, 1e-6}}) {
    auto x = io::tensor(*f, in);
    auto tables = make_rope_tables(pos, x.size(-1), 100.0, dt);
    auto y = apply_rope(x, tables);
    EXPECT_EQ(y.scalar_type(), dt);
    EXPECT_LE(scaled_diff(y, io::tensor(*f, out)), tol) << in;
  }
}

// apply_rope's one-pass form (a swap of quarters, the sign in the sin table) is the rotate-half form per axis bit for
// bit, in every dtype: each product and their sum are rounded the same way.
TEST(Pi3Unit, RopeIsTheRotateHalfFormExactly) {
  at::manual_seed(3);
  const auto pos = at::randint(0, 37, {2, 50, 2}, at::kLong);
  for (auto dt : {at::kDouble, at::kFloat, at::kBFloat16}) {
    const auto x = (at::randn({2, 4, 50, 64}, at::kDouble) * 3).to(dt);
    const auto t = make_rope_tables(pos, 64, 100.0, dt, 37);
    ASSERT_EQ(t.cos.sizes(), (std::vector<int64_t>{2, 1, 50, 64}));
    // the per-axis tables back: halves of cos, and of sin with the first quarter's sign undone (exact)
    const auto sign = at::cat({-at::ones({16}), at::ones({16})}).repeat({2}).to(dt);
    const auto sin = t.sin * sign;
    auto rotate_half = [](const at::Tensor& u) {
      auto h = u.chunk(2, -1);
      return at::cat({-h[1], h[0]}, -1);
    };
    auto axis = [&](const at::Tensor& u, int64_t a) {
      const auto c = t.cos.narrow(-1, 32 * a, 32), s = sin.narrow(-1, 32 * a, 32);
      return u * c + rotate_half(u) * s;
    };
    const auto yx = x.chunk(2, -1);
    const auto expected = at::cat({axis(yx[0], 0), axis(yx[1], 1)}, -1);
    const auto got = apply_rope(x, t);
    EXPECT_EQ(got.scalar_type(), dt);
    EXPECT_TRUE(at::equal(got, expected))
        << c10::toString(dt) << ": largest difference "
        << (got.to(at::kDouble) - expected.to(at::kDouble)).abs().max().item<double>();
    // and on a strided view (q, k come out of the qkv projection as views)
    const auto wide = at::cat({x, x}, -1).narrow(-1, 64, 64);
    EXPECT_TRUE(at::equal(apply_rope(wide, t), expected)) << c10::toString(dt) << " (strided)";
  }
  EXPECT_THROW(make_rope_tables(pos, 66, 100.0, at::kFloat), c10::Error);
}

TEST(Pi3Unit, PosEmbedInterpolationMatchesReference) {
  auto w = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/unit_interp.safetensors"));
  auto pe = io::tensor(*w, "encoder.pos_embed");
  auto a = interpolate_pos_embed(pe, 4, 3, true, 0.0, "bicubic", at::kFloat);
  auto b = interpolate_pos_embed(pe, 27, 48, true, 0.0, "bicubic", at::kFloat);
  // Equal on 1.13 (the reference's kernel); about one float32 ulp off on 2.x.
  EXPECT_LE(scaled_diff(a, io::tensor(*f, "pos_embed_interp_4x3")), TORCH_VERSION_MAJOR >= 2 ? 1e-6 : 0.0);
  EXPECT_LE(scaled_diff(b, io::tensor(*f, "pos_embed_interp_27x48")), TORCH_VERSION_MAJOR >= 2 ? 1e-6 : 0.0);
  // float64 model dtype keeps the float32 island: exactly the f32 result, upcast
  auto c = interpolate_pos_embed(pe.to(at::kDouble), 4, 3, true, 0.0, "bicubic", at::kDouble);
  EXPECT_EQ(scaled_diff(c, a), 0.0);
  // the non-antialiased kernel is far off (what the check exists to catch)
  auto wrong = interpolate_pos_embed(pe, 4, 3, false, 0.0, "bicubic", at::kFloat);
  EXPECT_GT(scaled_diff(wrong, io::tensor(*f, "pos_embed_interp_4x3")), 1e-2);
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
  // the torch-free layout (what `inspect` uses) is the model's, key for key, in the same order
  auto plain = checkpoint_layout(Pi3Config::full());
  EXPECT_EQ(plain.tensors, layout);
  EXPECT_EQ(plain.parameters, 958696732);
  EXPECT_EQ(plain.buffers, 2u);
}

// checkpoint_layout must follow every switch the model's constructors follow: run both over configs that flip them.
TEST(Pi3Layout, TorchFreeLayoutEqualsTheModelForEveryConfigSwitch) {
  auto base = Pi3Config::from_file(data_path("pi3_tiny/config.json")).to_json();
  std::vector<std::pair<std::string, nlohmann::json>> variants = {{"tiny fixture", base}};
  auto with = [&](const std::string& label, auto edit) {
    auto j = base;
    edit(j);
    variants.emplace_back(label, j);
  };
  with("no encoder registers", [](auto& j) {
    j["encoder"]["num_register_tokens"] = 0;
    j["encoder"]["type"] = "dinov2_vit";
  });
  with("no layerscale anywhere", [](auto& j) {
    j["encoder"]["layerscale"] = false;
    j["decoder"]["layerscale"] = false;
  });
  with("biases off in the encoder", [](auto& j) {
    j["encoder"]["qkv_bias"] = false;
    j["encoder"]["proj_bias"] = false;
    j["encoder"]["ffn_bias"] = false;
  });
  with("qk-norm off in the decoder, on in the transformer decoders", [](auto& j) {
    j["decoder"]["qk_norm"] = false;
    for (const char* k : {"point_decoder", "conf_decoder", "camera_decoder"}) {
      j[k]["qk_norm"] = true;
      j[k]["layerscale"] = true;
    }
  });
  with("odd mlp ratio, other depths and heads", [](auto& j) {
    j["encoder"]["mlp_ratio"] = 2.5;
    j["encoder"]["depth"] = 3;
    j["decoder"]["depth"] = 5;
    j["camera_head"]["num_res_blocks"] = 3;
    j["point_decoder"]["depth"] = 1;
  });
  with("another patch size and grid", [](auto& j) {
    j["patch_size"] = 8;
    j["point_head"]["patch_size"] = 8;
    j["conf_head"]["patch_size"] = 8;
    j["encoder"]["pos_embed_grid"] = 5;
    j["encoder"]["img_size"] = 40;
  });
  variants.emplace_back("small preset", Pi3Config::small().to_json());
  for (const auto& [label, j] : variants) {
    Pi3Config cfg;
    try {
      cfg = Pi3Config::from_json(j, label);
    } catch (const std::exception& e) {
      ADD_FAILURE() << label << ": " << e.what();
      continue;
    }
    Pi3 model(cfg);
    auto plain = checkpoint_layout(cfg);
    EXPECT_EQ(plain.tensors, state_layout(*model)) << label;
    EXPECT_EQ(plain.parameters, count_parameters(*model)) << label;
  }
}

TEST(Pi3Layout, HostileConfigsAreRefusedNotOverflowedOrLooped) {
  auto cfg = Pi3Config::from_file(data_path("pi3_tiny/config.json"));
  auto huge = cfg;
  huge.encoder.embed_dim = huge.decoder.dim = int64_t{1} << 40;  // [3·dim, dim] overflows int64
  huge.encoder.num_heads = huge.decoder.num_heads = 1 << 20;
  huge.point_decoder.in_dim = huge.conf_decoder.in_dim = huge.camera_decoder.in_dim =
      huge.decoder.dim * huge.decoder.concat_last_n;
  EXPECT_THROW(checkpoint_layout(huge), airalign::Error);
  auto deep = cfg;
  deep.decoder.depth = int64_t{1} << 40;  // would loop for hours
  EXPECT_THROW(checkpoint_layout(deep), airalign::Error);
}

// The config's own check refuses what would be allocated without bound or compute NaN without an error, naming the
// field: `make-weights` builds the model from the config alone (an encoder depth of 10^9 grew memory by 1.2 GB/s; a
// negative ln_eps gave a store of NaN features), and every loader runs the same check.
TEST(Pi3ConfigCheck, SizesAboveAnyPi3AndBadEpsilonsAreRefusedNamingTheField) {
  const auto cfg = Pi3Config::from_file(data_path("pi3_tiny/config.json"));
  EXPECT_NO_THROW(cfg.validate("tiny"));
  struct Case {
    const char* fragment;
    std::function<void(Pi3Config&)> edit;
  };
  const std::vector<Case> cases = {
      {"encoder depth 1000000000 is above 1024", [](Pi3Config& c) { c.encoder.depth = 1000000000; }},
      {"camera_decoder depth 5000 is above 1024", [](Pi3Config& c) { c.camera_decoder.depth = 5000; }},
      {"encoder pos_embed_grid 100000 is above 16384", [](Pi3Config& c) { c.encoder.pos_embed_grid = 100000; }},
      {"decoder num_register_tokens 1000000000 is above",
       [](Pi3Config& c) { c.decoder.num_register_tokens = 1000000000; }},
      {"encoder mlp_ratio must be above 0 and at most 64, got 1000000",
       [](Pi3Config& c) { c.encoder.mlp_ratio = 1e6; }},
      {"decoder mlp_ratio must be above 0", [](Pi3Config& c) { c.decoder.mlp_ratio = -1; }},
      {"encoder ln_eps must be positive and finite, got -1", [](Pi3Config& c) { c.encoder.ln_eps = -1; }},
      {"decoder ln_eps must be positive and finite, got 0", [](Pi3Config& c) { c.decoder.ln_eps = 0; }},
      {"point_decoder qk_norm_eps must be positive and finite",
       [](Pi3Config& c) { c.point_decoder.qk_norm_eps = std::nan(""); }},
      {"encoder num_heads must be positive, got 0", [](Pi3Config& c) { c.encoder.num_heads = 0; }},
      {"point_decoder depth must be positive, got 0", [](Pi3Config& c) { c.point_decoder.depth = 0; }},
  };
  for (const auto& k : cases) {
    auto c = cfg;
    k.edit(c);
    test::expect_error([&] { c.validate("cfg.json"); }, "", {"cfg.json", k.fragment});
  }
}

}  // namespace
}  // namespace airalign::pi3
