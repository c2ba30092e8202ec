// Where a π³ config comes from (docs/pi3.md §9): --config, the checkpoint's airalign_config metadata, or the
// published layout; any other checkpoint is refused, never run with a guessed config. Values the shapes fix are
// checked against whatever config is used, and the config reader takes no unknown or missing keys.
#include <ATen/ATen.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <limits>

#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"
#include "airalign/pi3/config_resolve.h"
#include "airalign/pi3/layout.h"
#include "airalign/pi3/model.h"
#include "test_util.h"

namespace airalign::pi3 {
namespace {

using test::data_path;
using test::scaled_diff;
using test::shell_quote;

// Sizes no default rule reproduces: head dims 24 (encoder), 12 (decoder, shown by its q_norm) and 20 or 8 (the
// transformer decoders, which have no q_norm), widths that are not multiples of 64.
std::vector<std::pair<std::string, Pi3Config>> odd_configs() {
  std::vector<std::pair<std::string, Pi3Config>> out;
  Pi3Config a = Pi3Config::small();
  a.model = "odd_a";
  a.encoder.embed_dim = a.decoder.dim = 72;
  a.encoder.num_heads = 3;  // head dim 24
  a.decoder.num_heads = 6;  // head dim 12
  for (auto* td : {&a.point_decoder, &a.conf_decoder, &a.camera_decoder}) {
    td->in_dim = 144;
    td->embed_dim = 40;
    td->num_heads = 2;  // head dim 20
  }
  out.emplace_back("a", a);
  Pi3Config b = Pi3Config::small();
  b.model = "odd_b";
  b.encoder.num_heads = 8;  // head dim 8
  b.encoder.depth = 3;
  b.decoder.num_heads = 2;  // head dim 32
  b.decoder.depth = 2;
  for (auto* td : {&b.point_decoder, &b.conf_decoder, &b.camera_decoder}) {
    td->embed_dim = 48;
    td->num_heads = 6;  // head dim 8
    td->depth = 1;
  }
  out.emplace_back("b", b);
  Pi3Config c = Pi3Config::small();  // the decoder without qk-norm: even its head count is not in the shapes
  c.model = "odd_c";
  c.decoder.qk_norm = false;
  c.decoder.num_heads = 8;
  out.emplace_back("c", c);
  for (auto& [n, cfg] : out) cfg.validate("odd config " + n);
  return out;
}

// Seeded random weights of `c` written without any config metadata: a checkpoint of a re-sized π³ as others make.
std::string write_plain(const Pi3Config& c, const std::string& path, uint64_t seed = 3) {
  Pi3 m(c);
  init_random_weights(*m, seed);
  io::NamedTensors ts;
  for (const auto& kv : m->named_parameters(true)) ts.emplace_back(kv.key(), kv.value().clone());
  for (const auto& kv : m->named_buffers(true)) ts.emplace_back(kv.key(), kv.value().clone());
  io::write_safetensors(path, ts);
  return path;
}

std::string write_config(const Pi3Config& c, const std::string& path) {
  std::ofstream(path) << c.to_json().dump(1);
  return path;
}

using test::error_of;

// The images of the b2n3 fixture case (56x42): [2, 3, 3, 56, 42].
at::Tensor fixture_images() {
  return io::tensor(*io::SafetensorsFile::open(data_path("pi3_tiny/outputs_b2n3.safetensors")), "images").clone();
}

TEST(Pi3ConfigResolution, NonPublishedSizesAreRefusedWithoutAConfigAndMatchTheirModelWithOne) {
  test::TempDir d;
  const auto images = fixture_images().to(at::kDouble);
  for (const auto& [name, cfg] : odd_configs()) {
    SCOPED_TRACE(name);
    const auto w = write_plain(cfg, d.str(name + ".safetensors"));
    auto f = io::SafetensorsFile::open(w);
    // Refused, naming the file, values that cannot be inferred, and --config.
    const auto msg = error_of([&] { resolve_config("", *f); });
    EXPECT_NE(msg.find(w), std::string::npos) << msg;
    EXPECT_NE(msg.find("cannot run this pi3 checkpoint without a config"), std::string::npos) << msg;
    EXPECT_NE(msg.find("encoder.num_heads"), std::string::npos) << msg;
    EXPECT_NE(msg.find("point_decoder.num_heads"), std::string::npos) << msg;
    EXPECT_NE(msg.find("encoder.ln_eps"), std::string::npos) << msg;
    EXPECT_NE(msg.find("rope.freq"), std::string::npos) << msg;
    EXPECT_NE(msg.find("--config"), std::string::npos) << msg;
    // The decoder's head count is in the shapes exactly when it has q_norm (its length is the head dim).
    const auto unknown = describe_config("", *f).unknown;
    EXPECT_EQ(std::count(unknown.begin(), unknown.end(), "decoder.num_heads"), cfg.decoder.qk_norm ? 0 : 1);
    EXPECT_EQ(std::count(unknown.begin(), unknown.end(), "decoder.qk_norm_eps"), cfg.decoder.qk_norm ? 1 : 0);
    EXPECT_THROW(load_pi3(w, "", Precision::make(at::kDouble, at::kCPU)), Error);

    // With the config: the model that made the weights, number for number.
    const auto cpath = write_config(cfg, d.str(name + ".json"));
    auto loaded = load_pi3(w, cpath, Precision::make(at::kDouble, at::kCPU));
    EXPECT_EQ(loaded.config.source, "--config " + cpath);
    EXPECT_EQ(loaded.config.config.to_json(), cfg.to_json());
    Pi3 ref(cfg);
    init_random_weights(*ref, 3);
    ref->set_precision(Precision::make(at::kDouble, at::kCPU));
    at::NoGradGuard ng;
    auto a = loaded.model->forward(images), b = ref->forward(images);
    EXPECT_LE(scaled_diff(a.points, b.points), 1e-14);
    EXPECT_LE(scaled_diff(a.camera_poses, b.camera_poses), 1e-14);

    // What the refusal protects against: the old rule (the decoder's head dim everywhere, else 64) runs and gives
    // other numbers, so a guess would have poisoned every feature silently.
    Pi3Config guess = cfg;
    const int64_t hd = cfg.decoder.qk_norm ? cfg.decoder.dim / cfg.decoder.num_heads : 64;
    auto heads = [&](int64_t dim) { return dim % hd == 0 ? dim / hd : 1; };
    guess.encoder.num_heads = heads(guess.encoder.embed_dim);
    guess.decoder.num_heads = heads(guess.decoder.dim);
    for (auto* td : {&guess.point_decoder, &guess.conf_decoder, &guess.camera_decoder})
      td->num_heads = heads(td->embed_dim);
    guess.validate("guess");
    Pi3 wrong(guess);
    load_weights(*wrong, f, Precision::make(at::kDouble, at::kCPU));
    EXPECT_GT(scaled_diff(wrong->forward(images).points, b.points), 1e-3);
  }
}

TEST(Pi3ConfigResolution, TheTinyFixtureNeedsItsConfig) {
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  auto rep = describe_config("", *f);
  EXPECT_FALSE(rep.resolved);
  EXPECT_NE(rep.problem.find("point_decoder.num_heads"), std::string::npos) << rep.problem;
  // What the shapes fix is reported as such: dims, depths, the decoder's heads (shown by its q_norm).
  EXPECT_EQ(rep.origins["decoder.num_heads"]["source"], "shapes");
  EXPECT_EQ(rep.origins["decoder.num_heads"]["value"], 4);
  EXPECT_EQ(rep.origins["point_decoder.embed_dim"]["value"], 48);
  EXPECT_EQ(rep.origins["encoder.num_heads"]["source"], "unknown");
  EXPECT_EQ(rep.origins["image_mean"]["source"], "checkpoint buffers");
  auto r = resolve_config(data_path("pi3_tiny/config.json"), *f);
  EXPECT_EQ(r.origins["encoder.num_heads"]["source"], "config file");
  EXPECT_EQ(r.origins["encoder.num_heads"]["checked"], false);
  EXPECT_EQ(r.origins["decoder.num_heads"]["checked"], true);
}

TEST(Pi3ConfigResolution, AGivenConfigIsCheckedAgainstTheShapesAndBuffers) {
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  test::TempDir d;
  auto base = io::read_json_file(data_path("pi3_tiny/config.json"));
  struct Case {
    const char* section;
    const char* key;
    io::json value;
    const char* names;
  };
  for (const auto& c : std::vector<Case>{{"decoder", "depth", 6,
                                          "decoder.depth: the config says 6, the "
                                          "checkpoint's shapes give 4"},
                                         {"decoder", "num_heads", 8, "decoder.num_heads"},
                                         {"encoder", "num_register_tokens", 2, "encoder.num_register_tokens"},
                                         {"encoder", "pos_embed_grid", 16, "encoder.pos_embed_grid"},
                                         {"camera_head", "num_res_blocks", 1, "camera_head.num_res_blocks"},
                                         {"", "image_mean", io::json::array({0.5, 0.5, 0.5}), "image_mean"}}) {
    SCOPED_TRACE(c.names);
    auto j = base;
    if (*c.section)
      j[c.section][c.key] = c.value;
    else
      j[c.key] = c.value;
    if (std::string(c.key) == "pos_embed_grid") j["encoder"]["img_size"] = 16 * 14;
    if (std::string(c.key) == "depth") j["decoder"]["concat_last_n"] = 2;
    std::ofstream(d.str("c.json")) << j.dump();
    const auto msg = error_of([&] { resolve_config(d.str("c.json"), *f); });
    EXPECT_NE(msg.find("does not fit this checkpoint"), std::string::npos) << msg;
    EXPECT_NE(msg.find(c.names), std::string::npos) << msg;
  }
}

// A checkpoint converted wholesale to another float dtype (buffers too: `model.half()` or `.double()`, then saved) is
// checked against its config within that dtype's rounding: F64 holds float32's 0.48500001430511475 and was refused
// as "not 0.485"; an F16 buffer was not read at all, so a changed value in it went unchecked.
TEST(Pi3ConfigResolution, ACheckpointConvertedToAnotherFloatDtypeIsCheckedWithinItsRounding) {
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  test::TempDir d;
  for (auto dt : {at::kDouble, at::kHalf, at::kBFloat16}) {
    SCOPED_TRACE(c10::toString(dt));
    io::NamedTensors all;
    for (const auto& e : f->tensors()) all.emplace_back(e.name, io::tensor(*f, e.name).to(dt));
    const auto w = d.str("w.safetensors");
    io::write_safetensors(w, all, f->metadata());
    auto g = io::SafetensorsFile::open(w);
    const auto r = resolve_config(data_path("pi3_tiny/config.json"), *g);
    EXPECT_NEAR(r.config.image_mean[0], 0.485, 0.485 / 256);
    // a mean changed in the converted file is refused, whatever the dtype
    for (auto& [name, t] : all)
      if (name == "image_mean") t = t.clone().fill_(0.5);
    io::write_safetensors(w, all, f->metadata());
    g = io::SafetensorsFile::open(w);
    const auto msg = error_of([&] { resolve_config(data_path("pi3_tiny/config.json"), *g); });
    EXPECT_NE(msg.find("image_mean"), std::string::npos) << msg;
  }
}

// A ratio whose product with the width is not whole builds int(dim x ratio) hidden units, as the reference does (2.99
// on 48 is 143, where rounding gave 144); such a checkpoint loads with the config that made it, and a ratio that
// builds another width is refused by the width it builds. Every width read off a checkpoint gives back a ratio that
// builds it.
TEST(Pi3ConfigResolution, AnMlpRatioBuildsTheReferencesTruncatedWidth) {
  EXPECT_EQ(mlp_hidden_width(48, 2.99), 143);
  EXPECT_EQ(mlp_hidden_width(48, 2.3), 110);
  EXPECT_EQ(mlp_hidden_width(1024, 4.0), 4096);
  for (int64_t dim : {1, 3, 48, 64, 100, 768, 1024, 1280, 16384})
    for (int64_t h = 1; h <= 5000; h += (h < 300 ? 1 : 37)) ASSERT_EQ(mlp_hidden_width(dim, mlp_ratio_for(h, dim)), h);
  test::TempDir d;
  auto j = io::read_json_file(data_path("pi3_tiny/config.json"));
  j["encoder"]["mlp_ratio"] = 2.3;         // 64 -> 147 (147.2)
  j["point_decoder"]["mlp_ratio"] = 2.99;  // 48 -> 143 (143.52)
  std::ofstream(d.str("c.json")) << j.dump();
  auto r = test::run_cli("make-weights --config " + shell_quote(d.str("c.json")) + " --out " +
                         shell_quote(d.str("w.safetensors")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto f = io::SafetensorsFile::open(d.str("w.safetensors"));
  EXPECT_EQ(f->find("point_decoder.blocks.0.mlp.fc1.weight")->shape, (std::vector<int64_t>{143, 48}));
  EXPECT_EQ(f->find("encoder.blocks.0.mlp.fc1.weight")->shape, (std::vector<int64_t>{147, 64}));
  EXPECT_EQ(resolve_config(d.str("c.json"), *f).config.point_decoder.mlp_ratio, 2.99);
  EXPECT_EQ(resolve_config("", *f).config.point_decoder.mlp_ratio, 2.99);  // the metadata make-weights wrote
  j["point_decoder"]["mlp_ratio"] = 3.0;                                   // 144
  std::ofstream(d.str("c3.json")) << j.dump();
  const auto msg = error_of([&] { resolve_config(d.str("c3.json"), *f); });
  EXPECT_NE(msg.find("point_decoder.mlp_ratio: the config says 3.0, which builds 144 hidden units on "
                     "point_decoder.embed_dim 48; the checkpoint's shapes give 143"),
            std::string::npos)
      << msg;
  // The encoder type against its register count, and DINOv2's interpolation offset, before anything is built.
  auto k = io::read_json_file(data_path("pi3_tiny/config.json"));
  k["encoder"]["num_register_tokens"] = 0;
  EXPECT_NE(error_of([&] {
              Pi3Config::from_json(k, "c.json");
            }).find("encoder type \"dinov2_vit_reg\" with 0 register tokens"),
            std::string::npos);
  k["encoder"]["type"] = "dinov2_vit";
  EXPECT_EQ(Pi3Config::from_json(k, "c.json").encoder.num_register_tokens, 0);
  for (double off : {1.0, -0.1, 2.5}) {
    k["encoder"]["interpolate_offset"] = off;
    EXPECT_NE(error_of([&] { Pi3Config::from_json(k, "c.json"); }).find("interpolate_offset"), std::string::npos);
  }
  k["encoder"]["interpolate_offset"] = 0.1;  // the classic DINOv2 value
  EXPECT_EQ(Pi3Config::from_json(k, "c.json").encoder.interpolate_offset, 0.1);
  j["point_decoder"]["mlp_ratio"] = 0.01;
  const auto none = error_of([&] { Pi3Config::from_json(j, "c.json"); });
  EXPECT_NE(none.find("point_decoder mlp_ratio 0.01 on width 48 builds no hidden unit"), std::string::npos) << none;
}

// A stray tensor of block 9 beside blocks 0-3 is named with the depth it seems to give (the message said only
// "the checkpoint's shapes give 10").
TEST(Pi3ConfigResolution, AStrayBlockTensorIsNamed) {
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  io::NamedTensors ts;
  for (const auto& e : f->tensors()) ts.emplace_back(e.name, io::tensor(*f, e.name).clone());
  ts.emplace_back("decoder.9.attn.qkv.bias", at::zeros({192}));
  test::TempDir d;
  io::write_safetensors(d.str("w.safetensors"), ts, {});
  auto g = io::SafetensorsFile::open(d.str("w.safetensors"));
  const auto msg = error_of([&] { resolve_config(data_path("pi3_tiny/config.json"), *g); });
  EXPECT_NE(msg.find("decoder.depth: the config says 4, the checkpoint's shapes give 10 (blocks 4.. are missing but "
                     "decoder.9.attn.qkv.bias is there)"),
            std::string::npos)
      << msg;
}

// make-weights --preset small writes the demo's small π³ (Pi3Config::small) with its config in the metadata: weights
// a program built against the installed package can be tried with, without the source tree's test config.
TEST(Pi3ConfigResolution, MakeWeightsPresetSmallIsTheDemosSmallPi3) {
  test::TempDir d;
  auto r = test::run_cli("make-weights --preset small --out " + shell_quote(d.str("s.safetensors")));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto f = io::SafetensorsFile::open(d.str("s.safetensors"));
  EXPECT_EQ(resolve_config("", *f).config.to_json(), Pi3Config::small().to_json());
  EXPECT_EQ(f->tensors().size(), checkpoint_layout(Pi3Config::small()).tensors.size());
  r = test::run_cli("make-weights --preset tiny --out " + shell_quote(d.str("t.safetensors")));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("unknown --preset 'tiny': use full or small, or pass --config"), std::string::npos) << r.err;
}

// A position embedding of [1, 2^63 - 1, 0] (no element, so the file's sizes hold): its grid was squared in 64 bits
// (signed overflow, UBSan's report in the sanitizer job); loading refuses it as a shape the model does not have.
TEST(Pi3ConfigResolution, AHugeEmptyPositionEmbeddingIsRefusedWithoutOverflow) {
  auto f = io::SafetensorsFile::open(data_path("pi3_tiny/weights.safetensors"));
  io::NamedTensors ts;
  for (const auto& e : f->tensors())
    ts.emplace_back(e.name, e.name == "encoder.pos_embed" ? at::empty({1, std::numeric_limits<int64_t>::max(), 0})
                                                          : io::tensor(*f, e.name).clone());
  test::TempDir d;
  io::write_safetensors(d.str("w.safetensors"), ts, {});
  const auto msg = error_of([&] {
    load_pi3(d.str("w.safetensors"), data_path("pi3_tiny/config.json"), Precision::make(at::kFloat, at::kCPU));
  });
  EXPECT_NE(msg.find("encoder.pos_embed"), std::string::npos) << msg;
}

TEST(Pi3ConfigResolution, TheConfigReaderRefusesUnknownAndMissingKeys) {
  auto base = io::read_json_file(data_path("pi3_tiny/config.json"));
  auto j = base;
  j["encoder"]["ln_esp"] = 1e-6;
  auto msg = error_of([&] { Pi3Config::from_json(j, "c.json"); });
  EXPECT_NE(msg.find("c.json encoder: unknown key \"ln_esp\""), std::string::npos) << msg;
  j = base;
  j["decoder"].erase("qk_norm_eps");
  msg = error_of([&] { Pi3Config::from_json(j, "c.json"); });
  EXPECT_NE(msg.find("qk_norm_eps"), std::string::npos) << msg;
  j = base;
  j.erase("rope");
  msg = error_of([&] { Pi3Config::from_json(j, "c.json"); });
  EXPECT_NE(msg.find("rope"), std::string::npos) << msg;
  // The position table's grid times the patch is the encoder's img_size: a patch size changed alone is refused by
  // name (make-weights wrote a checkpoint that its own config then did not fit), changed with img_size it is read.
  j = base;
  j["patch_size"] = 8;
  j["point_head"]["patch_size"] = 8;
  j["conf_head"]["patch_size"] = 8;
  msg = error_of([&] { Pi3Config::from_json(j, "c.json"); });
  EXPECT_NE(msg.find("c.json: encoder img_size 518 must be pos_embed_grid 37 x patch_size 8 = 296"), std::string::npos)
      << msg;
  j["encoder"]["img_size"] = 296;
  EXPECT_EQ(Pi3Config::from_json(j, "c.json").patch_size, 8);
  j = base;
  j["surprise"] = 1;
  msg = error_of([&] { Pi3Config::from_json(j, "c.json"); });
  EXPECT_NE(msg.find("unknown key \"surprise\""), std::string::npos) << msg;
  // A qk_norm_eps may be left out where there is no qk-norm (the fixture's transformer decoders), and what
  // to_json writes reads back to the same config.
  const auto t = Pi3Config::from_json(base, "c.json");
  EXPECT_EQ(Pi3Config::from_json(t.to_json(), "round trip").to_json(), t.to_json());
  EXPECT_EQ(Pi3Config::from_json(Pi3Config::full().to_json(), "full").to_json(), Pi3Config::full().to_json());
}

// A checkpoint with the published layout, written sparse: the header, holes for the weights (no disk used) and
// real values only for the image_mean / image_std buffers, which resolution reads.
std::string write_sparse_layout(const std::string& path, const CheckpointLayout& layout,
                                const std::map<std::string, std::string>& metadata = {},
                                std::array<float, 3> mean = {0.485f, 0.456f, 0.406f}) {
  io::json header = io::json::object();
  uint64_t off = 0;
  std::map<std::string, uint64_t> begin;
  for (const auto& [k, shape] : layout.tensors) {
    uint64_t n = 1;
    for (auto s : shape) n *= static_cast<uint64_t>(s);
    header[k] = {{"dtype", "F32"}, {"shape", shape}, {"data_offsets", {off, off + 4 * n}}};
    begin[k] = off;
    off += 4 * n;
  }
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::string h = header.dump();
  h.append((8 - h.size() % 8) % 8, ' ');
  const uint64_t hl = h.size();
  int fd = ::open(path.c_str(), O_CREAT | O_TRUNC | O_WRONLY, 0644);
  EXPECT_GE(fd, 0);
  EXPECT_EQ(::write(fd, &hl, 8), 8);
  EXPECT_EQ(::write(fd, h.data(), h.size()), static_cast<ssize_t>(h.size()));
  EXPECT_EQ(::ftruncate(fd, static_cast<off_t>(8 + hl + off)), 0);
  const std::array<float, 3> std_{0.229f, 0.224f, 0.225f};
  EXPECT_EQ(::pwrite(fd, mean.data(), 12, static_cast<off_t>(8 + hl + begin.at("image_mean"))), 12);
  EXPECT_EQ(::pwrite(fd, std_.data(), 12, static_cast<off_t>(8 + hl + begin.at("image_std"))), 12);
  ::close(fd);
  return path;
}

TEST(Pi3ConfigResolution, ThePublishedLayoutNeedsNoConfigAndAnythingElseDoes) {
  test::TempDir d;
  const auto full = checkpoint_layout(Pi3Config::full());
  ASSERT_EQ(full.tensors.size(), 1210u);
  {
    auto f = io::SafetensorsFile::open(write_sparse_layout(d.str("pub.safetensors"), full));
    EXPECT_TRUE(has_published_layout(*f));
    auto r = resolve_config("", *f);
    EXPECT_EQ(r.source, "published pi3 layout");
    EXPECT_EQ(r.config.to_json(), Pi3Config::full().to_json());
    EXPECT_EQ(r.origins["encoder.num_heads"]["source"], "published layout");
    EXPECT_EQ(r.origins["decoder.depth"]["source"], "shapes");
    EXPECT_EQ(r.origins["image_std"]["source"], "checkpoint buffers");
  }
  {
    // A fine-tune that changed the normalisation: the buffers it holds are what runs, and what is recorded.
    auto f = io::SafetensorsFile::open(write_sparse_layout(d.str("ft.safetensors"), full, {}, {0.5f, 0.5f, 0.5f}));
    EXPECT_NEAR(resolve_config("", *f).config.image_mean[1], 0.5, 1e-7);
  }
  {
    // One decoder block fewer: not the published model, so no published value may be assumed.
    auto cut = full;
    cut.tensors.erase(std::remove_if(cut.tensors.begin(), cut.tensors.end(),
                                     [](const auto& kv) { return kv.first.rfind("decoder.35.", 0) == 0; }),
                      cut.tensors.end());
    auto f = io::SafetensorsFile::open(write_sparse_layout(d.str("cut.safetensors"), cut));
    EXPECT_FALSE(has_published_layout(*f));
    const auto msg = error_of([&] { resolve_config("", *f); });
    EXPECT_NE(msg.find("cannot run this pi3 checkpoint without a config"), std::string::npos) << msg;
    // the same file with its config in the metadata runs (and its shapes are checked against it)
    auto c = Pi3Config::full();
    c.decoder.depth = 35;
    auto g = io::SafetensorsFile::open(
        write_sparse_layout(d.str("cut_meta.safetensors"), cut, {{"airalign_config", c.to_json().dump()}}));
    EXPECT_EQ(resolve_config("", *g).source, "checkpoint metadata (airalign_config)");
    c.decoder.depth = 36;
    auto h = io::SafetensorsFile::open(
        write_sparse_layout(d.str("cut_lie.safetensors"), cut, {{"airalign_config", c.to_json().dump()}}));
    EXPECT_NE(error_of([&] { resolve_config("", *h); }).find("decoder.depth"), std::string::npos);
  }
}

TEST(Pi3ConfigResolution, InspectSaysWhereEachValueComesFrom) {
  test::TempDir d;
  auto tiny = shell_quote(data_path("pi3_tiny/weights.safetensors"));
  auto r = test::run_cli("inspect --json " + tiny);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto j = io::parse_json_strict(r.out, "inspect");
  EXPECT_EQ(j["pi3"]["runnable_without_config"], false);
  EXPECT_EQ(j["pi3"]["loadable"], false);
  EXPECT_EQ(j["pi3"]["config_origins"]["encoder.num_heads"]["source"], "unknown");
  EXPECT_EQ(j["pi3"]["config_origins"]["encoder.depth"]["source"], "shapes");
  r = test::run_cli("inspect " + tiny);
  EXPECT_NE(r.out.find("CANNOT RUN WITHOUT A CONFIG"), std::string::npos) << r.out;
  r = test::run_cli("inspect --json --config " + shell_quote(data_path("pi3_tiny/config.json")) + " " + tiny);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = io::parse_json_strict(r.out, "inspect");
  EXPECT_EQ(j["pi3"]["loadable"], true);
  EXPECT_EQ(j["pi3"]["config_origins"]["encoder.num_heads"]["source"], "config file");
  // make-weights output carries its config: runnable as it is
  auto w = d.str("mw.safetensors");
  ASSERT_EQ(test::run_cli("make-weights --config " + shell_quote(data_path("pi3_tiny/config.json")) + " --out " +
                          shell_quote(w))
                .exit_code,
            0);
  r = test::run_cli("inspect --json " + shell_quote(w));
  j = io::parse_json_strict(r.out, "inspect");
  EXPECT_EQ(j["pi3"]["runnable_without_config"], true);
  EXPECT_EQ(j["pi3"]["config_source"], "checkpoint metadata (airalign_config)");
  EXPECT_EQ(j["pi3"]["config_origins"]["encoder.num_heads"]["source"], "checkpoint metadata");
}

}  // namespace
}  // namespace airalign::pi3
