// Strict checkpoint loading (missing / unexpected / mismatched keys, each named), config resolution, and the
// `airalign pi3` CLI reproducing the fixtures through a dump file.
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <fstream>

#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/model.h"
#include "test_util.h"

namespace airalign::pi3 {
namespace {

using test::data_path;
using test::scaled_diff;
using test::shell_quote;

io::NamedTensors tiny_weights() {
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  io::NamedTensors ts;
  for (const auto& e : f->tensors()) ts.emplace_back(e.name, io::tensor(*f, e.name).clone());
  return ts;
}

std::string load_error(const io::NamedTensors& ts, Parts parts = Parts::All) {
  test::TempDir d;
  auto p = d.str("w.safetensors");
  io::write_safetensors(p, ts);
  try {
    load_pi3(p, data_path("pi3_tiny/config.json"), Precision::make(at::kFloat, at::kCPU), parts);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Pi3Load, MissingKeyIsNamed) {
  auto ts = tiny_weights();
  ts.erase(std::remove_if(ts.begin(), ts.end(), [](auto& kv) { return kv.first == "decoder.1.attn.q_norm.weight"; }),
           ts.end());
  auto m = load_error(ts);
  EXPECT_NE(m.find("missing keys (1)"), std::string::npos) << m;
  EXPECT_NE(m.find("decoder.1.attn.q_norm.weight"), std::string::npos) << m;
}

TEST(Pi3Load, UnexpectedKeyIsNamed) {
  auto ts = tiny_weights();
  ts.emplace_back("encoder.mask_token", at::zeros({1, 64}));
  auto m = load_error(ts);
  EXPECT_NE(m.find("unexpected keys (1)"), std::string::npos) << m;
  EXPECT_NE(m.find("encoder.mask_token"), std::string::npos) << m;
}

TEST(Pi3Load, MismatchedShapeIsNamed) {
  auto ts = tiny_weights();
  for (auto& [k, v] : ts)
    if (k == "camera_head.fc_rot.weight") v = at::zeros({9, 31});
  auto m = load_error(ts);
  EXPECT_NE(m.find("mismatched keys (1)"), std::string::npos) << m;
  EXPECT_NE(m.find("camera_head.fc_rot.weight (file [9, 31], model [9, 32])"), std::string::npos) << m;
}

TEST(Pi3Load, ConvertsStoredDtypes) {
  // bf16 storage loads into an f32 model (converted), f32 storage zero-copy
  auto ts = tiny_weights();
  for (auto& [k, v] : ts) v = v.to(at::kBFloat16);
  test::TempDir d;
  auto p = d.str("bf16.safetensors");
  io::write_safetensors(p, ts);
  auto l = load_pi3(p, data_path("pi3_tiny/config.json"), Precision::make(at::kFloat, at::kCPU));
  EXPECT_EQ(l.stats.converted, l.stats.tensors);
  EXPECT_EQ(l.model->encoder->pos_embed.scalar_type(), at::kFloat);
  auto z = load_pi3(data_path("pi3_tiny/weights.safetensors"), data_path("pi3_tiny/config.json"),
                    Precision::make(at::kFloat, at::kCPU));
  EXPECT_EQ(z.stats.zero_copy, z.stats.tensors);
  EXPECT_GT(z.stats.prefault_seconds, 0.0);  // the mapping was paged in at load
  EXPECT_EQ(z.stats.parameters, 661756);
}

// The weights features() never reads, named here independently of the loader's list.
bool off_feature_path(const std::string& k) {
  for (const char* p : {"conf_decoder.", "conf_head.", "point_head.", "camera_head.fc_t.", "camera_head.fc_rot."})
    if (k.rfind(p, 0) == 0) return true;
  return false;
}

TEST(Pi3Load, FeaturePathLoadGivesTheSameFeaturesAndLeavesTheRestEmpty) {
  const auto w = data_path("pi3_tiny/weights.safetensors"), c = data_path("pi3_tiny/config.json");
  auto whole = load_pi3(w, c, Precision::make(at::kFloat, at::kCPU));
  auto feat = load_pi3(w, c, Precision::make(at::kFloat, at::kCPU), Parts::Features);
  EXPECT_EQ(feat.model->parts(), Parts::Features);
  EXPECT_EQ(whole.model->parts(), Parts::All);

  // What was left out: exactly the keys off the feature path, as counted from the file itself.
  auto file = io::SafetensorsFile::open(w);
  int64_t off = 0, off_params = 0;
  uint64_t on_bytes = 0;
  for (const auto& e : file->tensors()) {
    if (off_feature_path(e.name)) {
      ++off;
      off_params += static_cast<int64_t>(e.numel);  // all of them are parameters (the buffers are image mean/std)
    } else {
      on_bytes += e.end - e.begin;
    }
  }
  ASSERT_GT(off, 0);
  EXPECT_EQ(feat.stats.skipped, off);
  EXPECT_EQ(feat.stats.skipped_parameters, off_params);
  EXPECT_EQ(feat.stats.parameters + feat.stats.skipped_parameters, whole.stats.parameters);
  EXPECT_EQ(feat.stats.tensors + feat.stats.skipped, whole.stats.tensors);
  EXPECT_EQ(feat.stats.bytes_paged, on_bytes);
  EXPECT_EQ(whole.stats.bytes_paged, file->header().data_size);
  EXPECT_LT(feat.stats.bytes_paged, whole.stats.bytes_paged);

  auto whole_params = whole.model->named_parameters(true);
  for (const auto& kv : feat.model->named_parameters(true)) {
    if (off_feature_path(kv.key()))
      EXPECT_EQ(kv.value().numel(), 0) << kv.key();
    else
      EXPECT_TRUE(at::equal(kv.value(), whole_params[kv.key()])) << kv.key();
  }

  // The features are those of the whole model, bit for bit; the full forward pass is refused with a reason.
  auto ref = io::SafetensorsFile::open(data_path("pi3_tiny/outputs.safetensors"));
  auto images = io::tensor(*ref, "images").to(at::kFloat);
  const int64_t B = images.size(0), N = images.size(1), H = images.size(3), W = images.size(4);
  const int64_t p = whole.config.config.patch_size;
  at::NoGradGuard ng;
  auto run = [&](const Pi3Impl& m) {
    auto tokens = m.encode(images.reshape({B * N, 3, H, W}));
    return m.features(tokens, B, N, H / p, W / p);
  };
  auto a = run(*whole.model), b = run(*feat.model);
  EXPECT_TRUE(at::equal(a.cam, b.cam));
  EXPECT_TRUE(at::equal(a.pts, b.pts));
  try {
    feat.model->forward(images);
    ADD_FAILURE() << "forward ran on a features-only model";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("loaded for features only"), std::string::npos) << e.what();
  }

  // Still a strict load: a missing or misshapen key off the feature path is refused all the same.
  auto ts = tiny_weights();
  ts.erase(std::remove_if(ts.begin(), ts.end(), [](auto& kv) { return kv.first == "conf_head.proj.weight"; }),
           ts.end());
  auto m = load_error(ts, Parts::Features);
  EXPECT_NE(m.find("missing keys (1)"), std::string::npos) << m;
  EXPECT_NE(m.find("conf_head.proj.weight"), std::string::npos) << m;
  ts = tiny_weights();
  for (auto& [k, v] : ts)
    if (k == "conf_decoder.blocks.0.norm1.bias") v = at::zeros({v.size(0) + 1});
  m = load_error(ts, Parts::Features);
  EXPECT_NE(m.find("mismatched keys (1)"), std::string::npos) << m;
  EXPECT_NE(m.find("conf_decoder.blocks.0.norm1.bias"), std::string::npos) << m;

  // In bf16 the trunk is converted: the skipped tensors are not, and stay empty in their target dtype.
  auto bf = load_pi3(w, c, Precision::make(at::kBFloat16, at::kCPU), Parts::Features);
  EXPECT_EQ(bf.model->conf_decoder->linear_out->weight.numel(), 0);
  EXPECT_EQ(bf.stats.skipped, off);
  // The trunk's f32 pages were dropped again once converted (whole pages only: the tiny tensors are small, so
  // fewer bytes than they hold); the heads, kept in f32, still alias the file.
  EXPECT_GT(bf.stats.bytes_released, 0u);
  EXPECT_GT(bf.stats.zero_copy, 0);
  EXPECT_TRUE(
      bf.model->weights_file->aliases_mapping(bf.model->camera_head->more_mlps->at<LinearImpl>(0).weight.data_ptr()));
  auto bf_whole = load_pi3(w, c, Precision::make(at::kBFloat16, at::kCPU));
  auto bb = run(*bf_whole.model), bc = run(*bf.model);
  EXPECT_TRUE(at::equal(bb.cam, bc.cam));
  EXPECT_TRUE(at::equal(bb.pts, bc.pts));
}

TEST(Pi3Load, ReducedPrecisionKeepsHeadsAndNormsInFloat32) {
  auto l = load_pi3(data_path("pi3_tiny/weights.safetensors"), data_path("pi3_tiny/config.json"),
                    Precision::make(at::kBFloat16, at::kCPU));
  auto& m = *l.model;
  EXPECT_EQ(m.decoder->at<BlockImpl>(0).attn->qkv->weight.scalar_type(), at::kBFloat16);
  EXPECT_EQ(m.decoder->at<BlockImpl>(0).norm1->weight.scalar_type(), at::kFloat);
  EXPECT_EQ(m.camera_head->fc_rot->weight.scalar_type(), at::kFloat);
  EXPECT_EQ(m.point_head->proj->weight.scalar_type(), at::kFloat);
  // bf16 trunk stays close to the f64 reference on the tiny model
  auto ref = io::SafetensorsFile::open(data_path("pi3_tiny/outputs.safetensors"));
  at::NoGradGuard ng;
  Taps taps;
  m.forward(io::tensor(*ref, "images").to(at::kFloat), &taps);
  EXPECT_EQ(taps.at("cam_more_mlps").scalar_type(), at::kFloat);
  EXPECT_LE(scaled_diff(taps.at("cam_more_mlps"), io::tensor(*ref, "cam_more_mlps")), 0.1);
}

TEST(Pi3Config, RejectsInconsistentConfigs) {
  auto j = io::read_json_file(data_path("pi3_tiny/config.json"));
  j["decoder"]["dim"] = 96;
  EXPECT_THROW(Pi3Config::from_json(j, "c.json"), Error);
  j = io::read_json_file(data_path("pi3_tiny/config.json"));
  j["point_decoder"]["num_heads"] = 5;
  EXPECT_THROW(Pi3Config::from_json(j, "c.json"), Error);
  j = io::read_json_file(data_path("pi3_tiny/config.json"));
  j["encoder"]["depth"] = "two";
  try {
    Pi3Config::from_json(j, "c.json");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("depth"), std::string::npos) << e.what();
  }
}

TEST(Pi3Cli, DumpReproducesFixturesFloat64AndFloat32) {
  test::TempDir d;
  for (auto [fixture, dtype, tol] : {std::tuple{"outputs.safetensors", "f64", test::kFixtureF64Tol},
                                     std::tuple{"outputs_b2n3.safetensors", "f64", test::kFixtureF64Tol},
                                     std::tuple{"outputs_b2n3.safetensors", "f32", test::kFixtureF32Tol}}) {
    auto in = data_path(std::string("pi3_tiny/") + fixture);
    auto out = d.str(std::string(dtype) + fixture);
    auto r = test::run_cli("pi3 --weights " + shell_quote(data_path("pi3_tiny/weights.safetensors")) + " --config " +
                           shell_quote(data_path("pi3_tiny/config.json")) + " --input " + shell_quote(in) +
                           " --dtype " + dtype + " --device " + test::device_flag() + " --dump " + shell_quote(out));
    ASSERT_EQ(r.exit_code, 0) << r.err;
    auto ref = io::SafetensorsFile::open(in);
    auto got = io::SafetensorsFile::open(out);
    for (const char* name :
         {"enc_patch_tokens", "dec_pos", "dec_out", "point_dec_out", "conf_dec_out", "camera_dec_out",
          "point_dec_patch_mean", "cam_avgpool", "cam_more_mlps", "camera_poses", "local_points", "conf", "points"}) {
      ASSERT_TRUE(got->contains(name)) << name;
      EXPECT_LE(scaled_diff(io::tensor(*got, name), io::tensor(*ref, name)), tol)
          << fixture << " " << dtype << " " << name;
    }
  }
}

TEST(Pi3Cli, RunsAnyConfigTheCheckpointImplies) {
  // An odd config (not the tiny one): the checkpoint written by make-weights carries it in its metadata, and
  // `pi3` without --config must use it; the result equals an in-process forward of the same weights.
  auto j = io::read_json_file(data_path("pi3_tiny/config.json"));
  j["encoder"]["embed_dim"] = 32;
  j["encoder"]["num_heads"] = 2;
  j["decoder"]["dim"] = 32;
  j["decoder"]["num_heads"] = 2;
  j["decoder"]["depth"] = 6;
  j["decoder"]["concat_last_n"] = 3;
  for (const char* td : {"point_decoder", "conf_decoder", "camera_decoder"}) {
    j[td]["in_dim"] = 96;
    j[td]["embed_dim"] = 24;
    j[td]["num_heads"] = 2;
  }
  j["camera_decoder"]["out_dim"] = 16;
  j["camera_head"]["dim"] = 16;
  j["camera_head"]["num_res_blocks"] = 1;
  test::TempDir d;
  auto cfg = d.str("odd.json");
  std::ofstream(cfg) << j.dump();
  auto w = d.str("odd.safetensors");
  auto r = test::run_cli("make-weights --config " + shell_quote(cfg) + " --seed 7 --out " + shell_quote(w));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto dump = d.str("dump.safetensors");
  r = test::run_cli("pi3 --weights " + shell_quote(w) + " --input " +
                    shell_quote(data_path("pi3_tiny/outputs_b2n3.safetensors")) + " --dtype f64 --dump " +
                    shell_quote(dump));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto l = load_pi3(w, "", Precision::make(at::kDouble, at::kCPU));
  EXPECT_EQ(l.config.source, "checkpoint metadata (airalign_config)");
  auto ref = io::SafetensorsFile::open(data_path("pi3_tiny/outputs_b2n3.safetensors"));
  at::NoGradGuard ng;
  auto o = l.model->forward(io::tensor(*ref, "images"));
  auto got = io::SafetensorsFile::open(dump);
  EXPECT_EQ(io::tensor(*got, "dec_out").size(2), 96);
  EXPECT_EQ(io::tensor(*got, "cam_more_mlps").size(1), 16);
  EXPECT_LE(scaled_diff(io::tensor(*got, "points"), o.points), 1e-12);
}

TEST(Pi3Cli, BadInputsFailClearly) {
  test::TempDir d;
  auto w = shell_quote(data_path("pi3_tiny/weights.safetensors"));
  auto c = shell_quote(data_path("pi3_tiny/config.json"));
  auto r =
      test::run_cli("pi3 --weights " + w + " --config " + c + " --input " + w + " --dump " + shell_quote(d.str("x")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("no tensor named \"images\""), std::string::npos) << r.err;
  r = test::run_cli("pi3 --weights " + w + " --config " + c + " --dtype f8 --input " +
                    shell_quote(data_path("pi3_tiny/outputs.safetensors")) + " --dump " + shell_quote(d.str("x")));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown dtype"), std::string::npos) << r.err;
  auto nan_in = d.str("nan.safetensors");  // one NaN among the images: refused before π³ runs
  auto images = at::rand({1, 2, 3, 28, 28});
  images[0][1][2][3][4] = std::nan("");
  io::write_safetensors(nan_in, {{"images", images}});
  r = test::run_cli("pi3 --weights " + w + " --config " + c + " --dtype f32 --input " + shell_quote(nan_in) +
                    " --dump " + shell_quote(d.str("x")));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find(nan_in + ": \"images\" holds NaN or infinite values"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(d.str("x")));
}

}  // namespace
}  // namespace airalign::pi3

namespace airalign::pi3 {
namespace {

TEST(Pi3Config, SmallPresetIsTheTinyFixtureArchitecture) {
  auto fixture = Pi3Config::from_file(test::data_path("pi3_tiny/config.json")).to_json();
  auto small = Pi3Config::small().to_json();
  fixture.erase("model");
  small.erase("model");
  EXPECT_EQ(small, fixture);
}

}  // namespace
}  // namespace airalign::pi3
