// The bad-input matrix (docs/errors.md): one test per row, each running the real CLI on hostile input as a user
// would, under a virtual-memory limit (ulimit -v; not in the ASan build, whose shadow memory needs terabytes). Each
// asserts the documented exit code (1..127, never a signal), that stderr names the file (and tensor, line or
// field) and the problem by a stable fragment of the message, that no output or temp file is left behind (or an
// existing output is untouched), and, for inspect and eval, a generous wall-time bound as a hang guard (the real
// figures are printed at the end of the run).
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "airalign/data/synth.h"
#include "airalign/features/store.h"
#include "airalign/io/safetensors.h"
#include "align/synthetic_store.h"
#include "pairuav_tree.h"
#include "test_util.h"

namespace airalign::test {
namespace {

namespace fs = std::filesystem;

// Address-space limit of every CLI run. inspect and eval run in the front binary, which links no libtorch (a few
// tens of MB of address space); the torch commands here (a tiny pi3 forward, extraction, a short training) peak at
// 1.0-1.1 GB, most of it reserved by libtorch, OpenBLAS and OpenCV at start-up. 3 GiB leaves room for that and is
// far below what a lying header asks for (a 1e12-element tensor: 4 TB).
// A CUDA build maps libtorch_cuda, cuDNN, cuBLAS and NCCL at start-up: `airalign-torch info` there peaks at 3.19 GB
// of address space before it does anything (1.01 GB without CUDA), so the limit is 3 GiB more there.
constexpr long kVmLimitKB = (AIRALIGN_HAVE_CUDA ? 6L : 3L) * 1024 * 1024;
// inspect/eval on small files answer in milliseconds (no libtorch to load: FrontBinary.LinksNoLibtorch). The CPU
// bound catches a regression that loads or builds a model again (that costs a second and more); sanitizers slow
// everything several times, hence their wider bound. Wall time gets a hang guard only (the machine may be loaded).
// Real figures are printed.
constexpr double kCpuGuardSeconds = AIRALIGN_SANITIZED ? 5.0 : 0.5;
constexpr double kWallGuardSeconds = 30.0;

struct Cli {
  int code = -1;
  std::string out, err;
  double seconds = 0;      // wall
  double cpu_seconds = 0;  // user + system of the shell and the CLI
  std::string all() const { return out + err; }
};

struct Timing {
  double wall = 0, cpu = 0;
};
std::map<std::string, Timing>& timings() {
  static std::map<std::string, Timing> t;
  return t;
}

double children_cpu_seconds() {
  struct rusage u {};
  ::getrusage(RUSAGE_CHILDREN, &u);
  auto sec = [](const timeval& t) { return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec); };
  return sec(u.ru_utime) + sec(u.ru_stime);
}

// Runs `airalign <args>` through /bin/sh with `prefix` (ulimit, trap, setpriv) in front; a signal shows as
// 128 + n, as a shell reports it.
Cli run(const std::string& args, const std::string& prefix = "") {
  TempDir tmp;
  std::string o = tmp.str("stdout"), e = tmp.str("stderr");
  std::string cmd = "(";
#if !AIRALIGN_SANITIZED
  cmd += "ulimit -v " + std::to_string(kVmLimitKB) + "; ";
#endif
  // timeout: a hang ends as exit 124 (137 if it ignores SIGTERM) and fails the row instead of stalling the suite
  cmd += prefix + " timeout -k 5 120 " + std::string(AIRALIGN_CLI) + " " + args + ") >" + o + " 2>" + e;
  auto t0 = std::chrono::steady_clock::now();
  const double c0 = children_cpu_seconds();
  int rc = std::system(cmd.c_str());
  Cli r;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.cpu_seconds = children_cpu_seconds() - c0;
  r.code = WIFEXITED(rc) ? WEXITSTATUS(rc) : 128 + (WIFSIGNALED(rc) ? WTERMSIG(rc) : 0);
  r.out = slurp(o);
  r.err = slurp(e);
  return r;
}

// inspect/eval: record the wall time under the test's name and guard against a hang.
Cli timed(const std::string& args) {
  Cli r = run(args);
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  auto& t = timings()[info ? std::string(info->test_suite_name()) + "." + info->name() : "?"];
  t.wall = std::max(t.wall, r.seconds);
  t.cpu = std::max(t.cpu, r.cpu_seconds);
  EXPECT_LT(r.cpu_seconds, kCpuGuardSeconds) << args;
  EXPECT_LT(r.seconds, kWallGuardSeconds) << args;
  return r;
}

std::string q(const std::string& s) {
  return shell_quote(s);
}

// The documented outcome: exit code, and every fragment in stderr (or in stdout + stderr for the commands whose
// report lists its problems on stdout: data check, features check).
void expect_refused(const Cli& r, int code, const std::vector<std::string>& fragments, bool in_report = false) {
  EXPECT_EQ(r.code, code) << "stderr:\n" << r.err;
  EXPECT_GE(r.code, 1);
  EXPECT_LT(r.code, 128) << "killed by a signal";
  const std::string& hay = in_report ? r.all() : r.err;
  for (const auto& f : fragments) EXPECT_NE(hay.find(f), std::string::npos) << "missing \"" << f << "\" in:\n" << hay;
  EXPECT_EQ(r.err.find("std::bad_alloc"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("Traceback"), std::string::npos) << r.err;
}

std::string le64(uint64_t v) {
  std::string s(8, '\0');
  for (int i = 0; i < 8; ++i) s[i] = static_cast<char>((v >> (8 * i)) & 0xFF);
  return s;
}
// A safetensors file with a hand-written header (no validation: that is the point).
std::string craft(const std::string& header, const std::string& data) {
  return le64(header.size()) + header + data;
}

std::string tiny_weights() {
  return data_path("pi3_tiny/weights.safetensors");
}
std::string tiny_config() {
  return data_path("pi3_tiny/config.json");
}

std::string random_bytes(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string s(n, '\0');
  for (auto& c : s) c = static_cast<char>(rng() & 0xFF);
  return s;
}

// Prints the measured figures once, after every suite.
class TimingReport : public ::testing::Environment {
 public:
  void TearDown() override {
    double wall = 0, cpu = 0;
    for (const auto& [name, t] : timings()) {
      std::cout << "[matrix] " << name << ": slowest inspect/eval call " << t.wall << " s wall, " << t.cpu
                << " s CPU\n";
      wall = std::max(wall, t.wall);
      cpu = std::max(cpu, t.cpu);
    }
    std::cout << "[matrix] slowest inspect/eval call overall: " << wall << " s wall, " << cpu << " s CPU";
    std::cout << "\n[matrix] ulimit -v "
              << (AIRALIGN_SANITIZED ? std::string("off (sanitized build)") : std::to_string(kVmLimitKB) + " KB")
              << "\n";
  }
};
const auto* const kTimingReport = ::testing::AddGlobalTestEnvironment(new TimingReport);

class Matrix : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    suite_ = new TempDir();
    // A labelled synthetic store (2 scenes x 20 pairs, 2 shards per scene), the reference for the tamper rows.
    SynthOptions o;
    o.scenes = 2;
    o.pairs_per_scene = 20;
    o.self_per_scene = 2;
    write_synth_store(suite_->str("store"), o);
    // A small PairUAV tree made by `synth` (2 train scenes x 3 frames, 1 test scene), for extract.
    data::generate_synth(small_synth_options(suite_->path() / "data", 2, 1, 3, 48, 5));
  }
  static void TearDownTestSuite() {
    delete suite_;
    suite_ = nullptr;
  }
  // A fresh copy of the reference store.
  std::string store_copy(const std::string& name = "store") {
    auto dst = tmp_.path() / name;
    fs::copy(suite_->path() / "store", dst, fs::copy_options::recursive);
    return dst.string();
  }
  static std::string first_shard(const std::string& store) {
    return (fs::path(store) / "shards" / list_names(fs::path(store) / "shards").front()).string();
  }
  // Rewrites a shard with one tensor replaced, keeping its metadata (fingerprint): written behind the writer's
  // back, as a tool or a hand edit would.
  static void rewrite_shard(const std::string& path, const std::string& key, const at::Tensor& value) {
    auto f = io::SafetensorsFile::open(path);
    io::NamedTensors ts;
    for (const auto& e : f->tensors()) ts.emplace_back(e.name, e.name == key ? value : io::tensor(*f, e.name).clone());
    auto meta = f->metadata();
    f.reset();
    io::write_safetensors(path, ts, meta);
  }
  std::string file(const std::string& name, const std::string& bytes) {
    auto p = tmp_.path() / name;
    write_file(p, bytes);
    return p.string();
  }
  std::string inspect(const std::string& name, const std::string& bytes) { return file(name, bytes); }
  std::string data_root() const { return suite_->str("data"); }
  std::string extract_args(const std::string& weights, const std::string& out) const {
    return "extract --data " + q(data_root()) + " --split test --weights " + q(weights) + " --config " +
           q(tiny_config()) + " --out " + q(out) + " --image-size 28 --batch 2";
  }

  static TempDir* suite_;
  TempDir tmp_;
};
TempDir* Matrix::suite_ = nullptr;

// A valid two-tensor file: "a" F32 [2, 3] (24 bytes) then "b" I64 [2] (16 bytes); data section 40 bytes.
const std::string kData40 = std::string(40, '\x01');
const std::string kGoodHeader =
    R"({"a":{"dtype":"F32","shape":[2,3],"data_offsets":[0,24]},"b":{"dtype":"I64","shape":[2],"data_offsets":[24,40]}})";

// ---- checkpoints and any file given to inspect ------------------------------------------------------------------

TEST_F(Matrix, CheckpointControlIsValid) {
  auto r = timed("inspect " + q(inspect("ok.safetensors", craft(kGoodHeader, kData40))));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("valid safetensors"), std::string::npos);
  auto t = timed("inspect " + q(tiny_weights()) + " --limit 1");
  EXPECT_EQ(t.code, 0) << t.err;
  EXPECT_NE(t.out.find("pi3"), std::string::npos);
}

TEST_F(Matrix, CheckpointShorterThanItsLengthField) {
  auto p = inspect("short.safetensors", "\x10\x00\x00");
  expect_refused(timed("inspect " + q(p)), 1, {p, "too short for the 8-byte safetensors header length"});
}

TEST_F(Matrix, CheckpointTruncatedMidHeader) {
  auto whole = craft(kGoodHeader, kData40);
  auto p = inspect("cut_header.safetensors", whole.substr(0, 8 + kGoodHeader.size() / 2));
  expect_refused(timed("inspect " + q(p)), 1, {p, "runs past the end of the file", "truncated?"});
}

TEST_F(Matrix, CheckpointTruncatedMidData) {
  auto whole = craft(kGoodHeader, kData40);
  auto p = inspect("cut_data.safetensors", whole.substr(0, whole.size() - 10));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"b\"", "run past the end of the data section"});
}

TEST_F(Matrix, CheckpointHeaderLengthOverTheBound) {
  auto p = inspect("huge_len.safetensors", le64(200'000'000) + std::string(64, '{'));
  expect_refused(timed("inspect " + q(p)), 1, {p, "exceeds the 100000000 byte bound"});
}

TEST_F(Matrix, CheckpointHeaderLengthPastEof) {
  auto p = inspect("len_past_eof.safetensors", le64(5000) + kGoodHeader + kData40);
  expect_refused(timed("inspect " + q(p)), 1, {p, "header length 5000 runs past the end of the file"});
}

TEST_F(Matrix, CheckpointHeaderNotJson) {
  auto p = inspect("not_json.safetensors", craft(R"({"a": {"dtype": "F32", "shape": [2, }     )", ""));
  expect_refused(timed("inspect " + q(p)), 1, {p, "safetensors header", "invalid JSON"});
}

TEST_F(Matrix, CheckpointHeaderNotAnObject) {
  auto p = inspect("array.safetensors", craft("[1, 2, 3]", ""));
  expect_refused(timed("inspect " + q(p)), 1, {p, "safetensors header must start with '{'"});
  auto e = inspect("entry.safetensors", craft(R"({"a": 7})", ""));
  expect_refused(timed("inspect " + q(e)), 1, {e, "tensor \"a\"", "header entry must be an object"});
}

TEST_F(Matrix, CheckpointHeaderTooDeep) {
  std::string deep = R"({"__metadata__": )" + std::string(100, '[') + std::string(100, ']') + "}";
  auto p = inspect("deep.safetensors", craft(deep, ""));
  expect_refused(timed("inspect " + q(p)), 1, {p, "nesting deeper than"});
}

// A header of 20,000 one-byte tensors (0.7 MB, well under its bound): valid, so inspect describes it, within the
// hang guard: in time linear in its size (nlohmann's callback parser walked the whole header object at each
// tensor's end: 2.8 s for these, 13 s for 40,000, about 20 minutes for 400,000).
TEST_F(Matrix, CheckpointWithVeryManyTensorsIsReadInLinearTime) {
  const int n = 20000;
  std::string h = "{";
  for (int i = 0; i < n; ++i)
    h +=
        fmt::format("{}\"t{}\":{{\"dtype\":\"U8\",\"shape\":[1],\"data_offsets\":[{},{}]}}", i ? "," : "", i, i, i + 1);
  h += "}";
  auto p = inspect("many.safetensors", craft(h, std::string(n, '\0')));
  auto r = timed("inspect " + q(p));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("20000"), std::string::npos) << r.out.substr(0, 2000);
}

TEST_F(Matrix, CheckpointDuplicateTensorName) {
  auto p = inspect("dup.safetensors", craft(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                                            R"("a":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})",
                                            std::string(16, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "duplicate key \"a\""});
}

TEST_F(Matrix, CheckpointOverlappingOffsets) {
  auto p = inspect("overlap.safetensors", craft(R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]},)"
                                                R"("b":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})",
                                                std::string(16, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"b\"", "overlap tensor \"a\""});
}

TEST_F(Matrix, CheckpointOffsetsOutOfRange) {
  auto p = inspect("range.safetensors",
                   craft(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[4096,4104]}})", std::string(8, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"a\"", "run past the end of the data section"});
}

TEST_F(Matrix, CheckpointHoleOrTrailingBytes) {
  auto p = inspect("hole.safetensors",
                   craft(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})", std::string(16, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"a\"", "belong to no tensor"});
  auto t = inspect("trailing.safetensors",
                   craft(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", std::string(24, '\0')));
  expect_refused(timed("inspect " + q(t)), 1, {t, "trailing bytes belong to no tensor"});
}

TEST_F(Matrix, CheckpointUnknownDtype) {
  auto p = inspect("dtype.safetensors",
                   craft(R"({"w":{"dtype":"F99","shape":[2],"data_offsets":[0,8]}})", std::string(8, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"w\"", "unknown dtype \"F99\""});
}

TEST_F(Matrix, CheckpointShapeDisagreesWithByteRange) {
  auto p = inspect("shape.safetensors",
                   craft(R"({"w":{"dtype":"F32","shape":[3,3],"data_offsets":[0,32]}})", std::string(32, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"w\"", "needs 36 bytes", "wrong shape or offsets"});
}

TEST_F(Matrix, CheckpointElementCountOverflow) {
  auto p = inspect(
      "overflow.safetensors",
      craft(R"({"w":{"dtype":"F32","shape":[4294967296,4294967296,16],"data_offsets":[0,8]}})", std::string(8, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"w\"", "overflows the element count"});
}

TEST_F(Matrix, CheckpointLyingTrillionElementTensor) {
  // Shape and offsets agree (4e12 bytes) but the file holds 8: refused from the header, nothing allocated (the
  // run is under ulimit -v, so an allocation of that size would show as an out-of-memory error).
  auto p = inspect("liar.safetensors",
                   craft(R"({"w":{"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,4000000000000]}})",
                         std::string(8, '\0')));
  expect_refused(timed("inspect " + q(p)), 1, {p, "tensor \"w\"", "run past the end of the data section"});
  expect_refused(timed("inspect --json " + q(p)), 1, {p, "run past the end of the data section"});
}

TEST_F(Matrix, InspectAnyFile) {
  // what a user may point inspect at by mistake: random bytes, an image, text, an empty file, a folder, a device,
  // a missing path
  auto rnd = inspect("random.bin", random_bytes(4096, 1));
  expect_refused(timed("inspect " + q(rnd)), 1, {rnd});
  auto png = inspect("image.png", std::string("\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR", 16) + random_bytes(200, 2));
  expect_refused(timed("inspect " + q(png)), 1, {png, "exceeds the 100000000 byte bound"});
  auto txt = inspect("notes.txt", "heading range\n1 2\n3 4\n");
  expect_refused(timed("inspect " + q(txt)), 1, {txt});
  auto empty = inspect("empty.safetensors", "");
  expect_refused(timed("inspect " + q(empty)), 1, {empty, "too short"});
  fs::create_directories(tmp_.path() / "folder.safetensors");
  expect_refused(timed("inspect " + q(tmp_.str("folder.safetensors"))), 1,
                 {"folder.safetensors", "not a regular file"});
  expect_refused(timed("inspect /dev/zero"), 1, {"/dev/zero", "not a regular file"});
  auto fifo = tmp_.str("pipe.safetensors");  // no writer will ever come: must not hang in open()
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  expect_refused(timed("inspect " + q(fifo)), 1, {fifo, "not a regular file"});
  expect_refused(timed("inspect " + q(tmp_.str("nothere.safetensors"))), 1,
                 {"nothere.safetensors", "cannot open", "No such file"});
}

// ---- wrong layout: a valid file that is not the model the command needs -----------------------------------------

class MatrixLayout : public Matrix {
 protected:
  // The tiny fixture weights with one edit; `pi3` on a valid [1, 2, 3, 28, 28] input must refuse to load them.
  std::string edited_weights(const std::string& what) {
    auto f = io::SafetensorsFile::open(tiny_weights());
    io::NamedTensors ts;
    for (const auto& e : f->tensors()) {
      auto t = io::tensor(*f, e.name).clone();
      if (what == "missing" && e.name == "encoder.norm.weight") continue;
      if (what == "mismatched" && e.name == "encoder.norm.bias") t = at::zeros({t.numel() + 1}, t.options());
      ts.emplace_back(e.name, t);
    }
    if (what == "unexpected") ts.emplace_back("encoder.extra_head.weight", at::zeros({2}));
    auto meta = f->metadata();
    auto p = tmp_.str(what + ".safetensors");
    io::write_safetensors(p, ts, meta);
    return p;
  }
  std::string input() {
    auto p = tmp_.str("images.safetensors");
    io::write_safetensors(p, {{"images", at::rand({1, 2, 3, 28, 28})}});
    return p;
  }
  void expect_pi3_refuses(const std::string& weights, const std::vector<std::string>& fragments) {
    auto dump = tmp_.str("out/dump.safetensors");
    fs::create_directories(tmp_.path() / "out");
    auto r = run("pi3 --weights " + q(weights) + " --config " + q(tiny_config()) + " --input " + q(input()) +
                 " --dump " + q(dump));
    expect_refused(r, 1, fragments);
    EXPECT_TRUE(snapshot_files(tmp_.path() / "out").empty()) << "pi3 left an output";
  }
};

TEST_F(MatrixLayout, Pi3WeightsMissingKey) {
  auto w = edited_weights("missing");
  expect_pi3_refuses(w, {w, "missing keys (1)", "encoder.norm.weight"});
}

TEST_F(MatrixLayout, Pi3WeightsUnexpectedKey) {
  auto w = edited_weights("unexpected");
  expect_pi3_refuses(w, {w, "unexpected keys (1)", "encoder.extra_head.weight"});
}

TEST_F(MatrixLayout, Pi3WeightsMismatchedShape) {
  auto w = edited_weights("mismatched");
  expect_pi3_refuses(w, {w, "mismatched keys (1)", "encoder.norm.bias"});
}

TEST_F(MatrixLayout, ExtractRefusesWrongLayoutAndWritesNoStore) {
  auto w = edited_weights("missing");
  auto out = tmp_.str("feats");
  auto r = run(extract_args(w, out));
  expect_refused(r, 1, {w, "missing keys (1)", "encoder.norm.weight"});
  EXPECT_TRUE(snapshot_files(out).empty()) << "extract left files in " << out;
}

// A checkpoint that is neither the published pi3 nor carries its config (the tiny fixture's weights: their shapes
// do not tell the head counts of the encoder and the transformer decoders) is refused by every command that loads
// pi3 weights, before it writes anything, and each runs once the config is given (docs/pi3.md §9).
TEST_F(MatrixLayout, EveryCommandThatLoadsPi3RefusesAConfigItWouldHaveToGuess) {
  const auto w = tiny_weights();
  std::vector<std::string> images;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(data_root()) / "train_tour"))
    if (e.is_regular_file()) images.push_back(e.path().string());
  std::sort(images.begin(), images.end());
  ASSERT_GE(images.size(), 2u);
  const auto out = tmp_.path() / "out";
  const std::string in = input(), o = out.string();
  struct Row {
    const char* command;
    std::string args;
  };
  const std::vector<Row> rows = {
      {"pi3", "pi3 --weights " + q(w) + " --input " + q(in) + " --dump " + q(o + "/dump.safetensors")},
      {"reconstruct", "reconstruct --weights " + q(w) + " --image-size 28 --out " + q(o + "/rec") + " --images " +
                          q(images[0]) + " " + q(images[1])},
      {"extract", "extract --data " + q(data_root()) + " --split test --weights " + q(w) + " --out " + q(o + "/feats") +
                      " --image-size 28"},
      {"align", "align --weights " + q(w) + " --model " + q(o + "/no-run") + " " + q(images[0]) + " " + q(images[1])},
      {"demo", "demo --quick --weights " + q(w) + " --out " + q(o + "/demo")},
  };
  for (const auto& row : rows) {
    SCOPED_TRACE(row.command);
    auto r = run(row.args);
    expect_refused(r, 1, {w, "cannot run this pi3 checkpoint without a config", "encoder.num_heads", "--config"});
    EXPECT_TRUE(snapshot_files(out).empty()) << row.command << " left files in " << out;
    EXPECT_FALSE(fs::exists(out)) << row.command << " made " << out;
  }
  // With the config the same pi3 and extract runs go through.
  fs::create_directories(out);
  ASSERT_EQ(run(rows[0].args + " --config " + q(tiny_config())).code, 0);
  EXPECT_TRUE(fs::exists(out / "dump.safetensors"));
  ASSERT_EQ(run(rows[2].args + " --config " + q(tiny_config()) + " --batch 2").code, 0);
  EXPECT_TRUE(fs::exists(out / "feats" / "manifest.json"));
}

TEST_F(MatrixLayout, InspectReportsTheLayoutWithoutLoadingAModel) {
  auto w = edited_weights("missing");
  auto r = timed("inspect --json --config " + q(data_path("pi3_tiny/config.json")) + " " + q(w));
  EXPECT_EQ(r.code, 0) << r.err;  // a valid file: inspect describes it, the layout problem is in the report
  EXPECT_NE(r.out.find("\"loadable\": false"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("encoder.norm.weight"), std::string::npos);
}

// ---- images ---------------------------------------------------------------------------------------------------

class MatrixImages : public MatrixLayout {
 protected:
  void expect_image_refused(const std::string& bad, const std::vector<std::string>& fragments) {
    auto good = (fs::path(data_root()) / "train_tour").string();
    std::string some;
    for (const auto& e : fs::recursive_directory_iterator(good))
      if (e.is_regular_file()) some = e.path().string();
    ASSERT_FALSE(some.empty());
    fs::create_directories(tmp_.path() / "out");
    auto r = run("pi3 --weights " + q(tiny_weights()) + " --config " + q(tiny_config()) + " --image-size 28 --images " +
                 q(some) + " " + q(bad) + " --dump " + q(tmp_.str("out/dump.safetensors")));
    expect_refused(r, 1, fragments);
    EXPECT_TRUE(snapshot_files(tmp_.path() / "out").empty());
  }
};

TEST_F(MatrixImages, MissingImage) {
  auto p = tmp_.str("gone.jpg");
  expect_image_refused(p, {p, "image not found"});
  // a link says it is one: dangling, or looping (which read as a plain "image not found")
  fs::create_symlink("nowhere.jpg", tmp_.path() / "dangling.jpg");
  expect_image_refused(tmp_.str("dangling.jpg"),
                       {"dangling.jpg: image not found: a symbolic link whose target is missing"});
  fs::create_symlink("loop_b.jpg", tmp_.path() / "loop_a.jpg");
  fs::create_symlink("loop_a.jpg", tmp_.path() / "loop_b.jpg");
  expect_image_refused(tmp_.str("loop_a.jpg"),
                       {"loop_a.jpg: image not found: a symbolic link whose target cannot be reached"});
}

TEST_F(MatrixImages, CorruptImage) {
  auto p = file("noise.jpg", random_bytes(3000, 3));
  expect_image_refused(p, {p, "cannot decode image"});
  auto t = file("cut.jpg", std::string("\xff\xd8\xff\xe0\x00\x10JFIF", 10));
  expect_image_refused(t, {t, "JPEG data truncated or corrupt"});
  auto e = file("empty.png", "");
  expect_image_refused(e, {e, "image file is empty"});
}

// CRC-32 (ISO-HDLC, as PNG chunks use), bit by bit: test data only.
uint32_t crc32(const std::string& s) {
  uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : s) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return c ^ 0xFFFFFFFFu;
}
std::string be32(uint32_t v) {
  return {static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8), static_cast<char>(v)};
}
// A PNG signature and a well-formed IHDR chunk (correct CRC) claiming width x height RGB8, then junk: a decoder
// trusts the header and allocates the image before it finds the data missing.
std::string png_claiming(uint32_t width, uint32_t height) {
  std::string body = "IHDR" + be32(width) + be32(height) + std::string("\x08\x02\x00\x00\x00", 5);
  return std::string("\x89PNG\r\n\x1a\n", 8) + be32(13) + body + be32(crc32(body)) + random_bytes(512, 4);
}

TEST_F(MatrixImages, OversizedImageIsRefusedBeforeDecoding) {
  // 100000 x 100000 (3e10 bytes decoded) and 20000 x 20000 (1.2 GB, under OpenCV's own 2^30-pixel limit): refused
  // by the pixel bound, from the header, under ulimit -v
  auto p = file("bomb.png", png_claiming(100000, 100000));
  expect_image_refused(p, {p, "100000x100000", "pixel bound", "refused before decoding"});
  auto m = file("bomb20k.png", png_claiming(20000, 20000));
  expect_image_refused(m, {m, "20000x20000", "pixel bound", "refused before decoding"});
  // the same claim in a JPEG frame header (SOF0: precision 8, height 60000, width 60000)
  std::string jpg = std::string("\xff\xd8\xff\xc0\x00\x11\x08\xea\x60\xea\x60\x03", 12) + random_bytes(64, 5);
  auto j = file("bomb.jpg", jpg);
  expect_image_refused(j, {j, "60000x60000", "pixel bound"});
  // TIFF (a 164 KB one declaring 30000 x 30000 went to a 10.8 GB allocation: OpenCV's own bound is 2^30) and BMP,
  // whose headers are read too: little- and big-endian TIFF, BigTIFF, a BMP info header
  auto le16 = [](uint32_t v) { return std::string{char(v & 0xff), char(v >> 8)}; };
  auto le32 = [&](uint32_t v) { return le16(v & 0xffff) + le16(v >> 16); };
  auto be16 = [](uint32_t v) { return std::string{char(v >> 8), char(v & 0xff)}; };
  auto be32 = [&](uint32_t v) { return be16(v >> 16) + be16(v & 0xffff); };
  const std::string tiff_le = "II" + le16(42) + le32(8) + le16(2) + le16(256) + le16(4) + le32(1) + le32(30000) +
                              le16(257) + le16(4) + le32(1) + le32(30000) + le32(0) + random_bytes(64, 6);
  auto t1 = file("bomb.tif", tiff_le);
  expect_image_refused(t1, {t1, "30000x30000", "pixel bound", "refused before decoding"});
  const std::string tiff_be = "MM" + be16(42) + be32(8) + be16(2) + be16(256) + be16(3) + be32(1) + be16(20000) +
                              be16(0) + be16(257) + be16(3) + be32(1) + be16(20000) + be16(0) + be32(0);
  auto t2 = file("bomb_be.jpg", tiff_be);  // decoded by content, whatever the name
  expect_image_refused(t2, {t2, "20000x20000", "pixel bound"});
  auto le64 = [&](uint32_t v) { return le32(v) + le32(0); };
  const std::string big = "II" + le16(43) + le16(8) + le16(0) + le64(16) + le64(2) + le16(256) + le16(16) + le64(1) +
                          le64(20000) + le16(257) + le16(16) + le64(1) + le64(20000) + le64(0);
  auto t3 = file("bomb_big.tif", big);
  expect_image_refused(t3, {t3, "20000x20000", "pixel bound"});
  const std::string no_size = "II" + le16(42) + le32(8) + le16(1) + le16(258) + le16(3) + le32(1) + le16(8) + le16(0) +
                              le32(0) + random_bytes(32, 8);
  auto t4 = file("nosize.tif", no_size);
  expect_image_refused(t4, {t4, "TIFF whose first image declares no readable width and height"});
  const std::string bmp = "BM" + le32(54) + le32(0) + le32(54) + le32(40) + le32(20000) +
                          le32(static_cast<uint32_t>(-20000)) + le16(1) + le16(24) + std::string(24, '\0');
  auto b = file("bomb.bmp", bmp);
  expect_image_refused(b, {b, "20000x20000", "pixel bound"});
  // sizes whose product overflows 64 bits (a PNG's 32-bit fields, a BigTIFF's 2^32 x 2^32): the product wrapped
  // and the bound let them through to the decoder (found by reading the code after a static analysis)
  auto huge = file("huge.png", png_claiming(0xFFFFFFFFu, 0xFFFFFFFFu));
  expect_image_refused(huge, {huge, "4294967295x4294967295", "pixel bound", "refused before decoding"});
  const std::string wrap = "II" + le16(43) + le16(8) + le16(0) + le64(16) + le64(2) + le16(256) + le16(16) + le64(1) +
                           le32(0) + le32(1) + le16(257) + le16(16) + le64(1) + le32(0) + le32(1) + le64(0);
  auto t5 = file("wrap_big.tif", wrap);
  expect_image_refused(t5, {t5, "4294967296x4294967296", "pixel bound"});
  // a classic TIFF's entry typed LONG8 (BigTIFF's alone) as the file's last 12 bytes: its 8-byte value was read past
  // the entry and the file (ASan: heap-buffer-overflow); it gives no size
  const std::string long8 = "II" + le16(42) + le32(8) + le16(1) + le16(256) + le16(16) + le32(1) + le32(30000);
  auto t6 = file("long8.tif", long8);
  expect_image_refused(t6, {t6, "TIFF whose first image declares no readable width and height"});
  // a format whose size is not read before decoding (OpenEXR's magic) is not decoded at all
  auto x = file("frame.exr", std::string("\x76\x2f\x31\x01", 4) + random_bytes(64, 7));
  expect_image_refused(x, {x, "cannot decode image: not a JPEG, PNG, WebP, PNM, TIFF or BMP file"});
}

// A progressive JPEG repeating its scans costs libjpeg a pass over the whole image per scan (a 171 KB file of 2000
// scans at 16384 x 16384 took 78 s and exit 0): more than 500 scans are refused from the marker stream.
TEST_F(MatrixImages, AJpegWithThousandsOfScansIsRefusedBeforeDecoding) {
  std::string head = std::string("\xff\xd8\xff\xc0\x00\x0b\x08\x00\x10\x00\x10\x01\x01\x11\x00", 15);
  std::string scan = std::string("\xff\xda\x00\x08\x01\x01\x00\x00\x3f\x00", 10) + std::string(8, '\x55');
  std::string jpg = head;
  for (int k = 0; k < 501; ++k) jpg += scan;
  jpg += "\xff\xd9";
  auto p = file("scans.jpg", jpg);
  expect_image_refused(p, {p, "JPEG with 501 scans, more than the 500"});
}

// ---- data check on a tree with broken label files ----------------------------------------------------------------

// A scene folder whose name is not UTF-8 (a Latin-1 name copied from another machine): `data check` reports it as an
// error and `extract` refuses it before anything is written (it failed with the JSON library's "invalid UTF-8 byte"
// naming nothing, after writing a pairs.tsv that blocked the rerun).
TEST_F(Matrix, ASceneFolderNameThatIsNotUtf8IsNamed) {
  Tree t;
  t.train_scene("0001", 3);
  t.train_scene("0002", 3);
  fs::rename(t.path("train/0002"), t.path("train/00\xe9"
                                          "2"));
  auto r = run("data check --split train " + q(t.root()));
  expect_refused(r, 1, {"data check: 1 error(s) in " + t.root()});
  EXPECT_NE(r.all().find("scene folder name is not valid UTF-8"), std::string::npos) << r.all();
  const auto out = tmp_.path() / "feats";
  r = run("extract --data " + q(t.root()) + " --split train --weights " + q(tiny_weights()) + " --config " +
          q(tiny_config()) + " --out " + q(out.string()) + " --image-size 28");
  expect_refused(r, 1,
                 {"/train/00\xef\xbf\xbd"
                  "2: scene folder name is not valid UTF-8",
                  "rename it"});
  EXPECT_FALSE(fs::exists(out)) << "extract left " << out;
}

TEST_F(Matrix, DataCheckMalformedLabelJson) {
  Tree t;
  t.train_scene("0001", 3);
  t.write("train/0001/01_02.json", R"({"image_a": "0001/image-01.jpeg", "image_b": )");
  auto r = run("data check --split train " + q(t.root()));
  expect_refused(r, 1, {"data check: 1 error(s) in " + t.root()});
  EXPECT_NE(r.all().find(t.path("train/0001/01_02.json").string()), std::string::npos) << r.all();
  EXPECT_NE(r.all().find("invalid JSON"), std::string::npos) << r.all();
}

TEST_F(Matrix, DataCheckReportsEveryBrokenLabelFile) {
  Tree t;
  t.train_scene("0001", 3);
  t.write("train/0001/01_02.json", "{ not json");
  t.write("train/0001/01_03.json", "[1, 2]");
  t.write(
      "train/0001/02_03.json",
      R"({"image_a": "0001/image-02.jpeg", "image_b": "0001/image-03.jpeg", "heading_num": "east", "range_num": 1})");
  t.write(
      "train/0001/03_01.json",
      R"({"image_a": "0001/image-03.jpeg", "image_b": "0001/image-01.jpeg", "heading_num": 1e999, "range_num": 1})");
  t.write("train/0001/03_02.json", std::string("{\"image_a\": \"0001/\0\", \"image_b\": 1}", 35));
  auto r = run("data check --split train --max-problems 100 " + q(t.root()));
  expect_refused(r, 1, {"error(s) in " + t.root()});
  for (const char* f : {"01_02.json", "01_03.json", "02_03.json", "03_01.json", "03_02.json"})
    EXPECT_NE(r.all().find(t.path(std::string("train/0001/") + f).string()), std::string::npos)
        << f << " not reported:\n"
        << r.all();
  auto j = run("data check --json --split train " + q(t.root()));
  EXPECT_EQ(j.code, 1);
  EXPECT_NE(j.out.find("\"ok\": false"), std::string::npos) << j.out;
}

// ---- NaN / inf and wrong dims in features and result files -------------------------------------------------------

TEST_F(Matrix, StoreNanFeaturesAreRefused) {
  auto s = store_copy();
  auto shard = first_shard(s);
  auto f = io::SafetensorsFile::open(shard);
  auto x = io::tensor(*f, "f_pts").clone();
  f.reset();
  x[0][1] = NAN;
  rewrite_shard(shard, "f_pts", x);
  auto c = run("features check " + q(s));
  expect_refused(c, 1, {"problem(s) found"});
  EXPECT_NE(c.all().find(shard + ": f_pts holds NaN or infinite values"), std::string::npos) << c.all();
  auto out = tmp_.str("run");
  auto t = run("train --features " + q(s) + " --out " + q(out));
  expect_refused(t, 1, {shard, "f_pts holds NaN or infinite values"});
  EXPECT_TRUE(snapshot_files(out).empty()) << "train left files behind";
}

TEST_F(Matrix, StoreInfiniteLabelsAreRefusedByEval) {
  auto s = store_copy();
  auto shard = first_shard(s);
  auto f = io::SafetensorsFile::open(shard);
  auto h = io::tensor(*f, "heading").clone();
  f.reset();
  h[0] = INFINITY;
  rewrite_shard(shard, "heading", h);
  auto pred = file("pred.txt", "1 1\n");
  expect_refused(timed("eval --pred " + q(pred) + " --truth " + q(s)), 1, {shard, "heading holds NaN or infinite"});
}

TEST_F(Matrix, NanOrInfInResultFiles) {
  auto good = file("good.txt", "1 2\n3 4\n");
  auto nan = file("nan.txt", "1 2\n3 nan\n");
  expect_refused(timed("eval --pred " + q(nan) + " --truth " + q(good)), 1, {nan + ":2: field 2"});
  auto inf = file("inf.txt", "inf 2\n3 4\n");
  expect_refused(timed("eval --pred " + q(good) + " --truth " + q(inf)), 1, {inf + ":1: field 1"});
  auto csv = file("pred.csv", "pair_index,heading,range,heading_spread_deg,range_std\n0,1,1,0,0\n1,NaN,1,0,0\n");
  expect_refused(timed("eval --pred " + q(csv) + " --truth " + q(good)), 1, {csv + ":3", "heading"});
}

TEST_F(Matrix, StoreFeaturesOfTheWrongWidth) {
  auto s = store_copy();
  auto shard = first_shard(s);
  auto f = io::SafetensorsFile::open(shard);
  auto x = io::tensor(*f, "f_cam");
  auto wide = at::zeros({x.size(0), x.size(1) + 3}, x.options());
  f.reset();
  rewrite_shard(shard, "f_cam", wide);
  auto c = run("features check " + q(s));
  expect_refused(c, 1, {"problem(s) found"});
  EXPECT_NE(c.all().find(shard + ": f_cam has shape"), std::string::npos) << c.all();
  EXPECT_NE(c.all().find("mismatched dims"), std::string::npos);
  auto pred = file("pred.txt", "1 1\n");
  expect_refused(timed("eval --pred " + q(pred) + " --truth " + q(s)), 1, {shard, "mismatched dims"});
}

TEST_F(Matrix, ResultTxtWithWrongColumnsOrRows) {
  auto good = file("good.txt", "1 2\n3 4\n");
  auto three = file("three.txt", "1 2\n3 4 5\n");
  expect_refused(timed("eval --pred " + q(three) + " --truth " + q(good)), 1, {three + ":2: a third field"});
  auto one = file("one.txt", "1 2\n3\n");
  expect_refused(timed("eval --pred " + q(one) + " --truth " + q(good)), 1, {one + ":2: missing second field"});
  auto rows = file("rows.txt", "1 2\n3 4\n5 6\n");
  expect_refused(timed("eval --pred " + q(rows) + " --truth " + q(good)), 1,
                 {rows + " (result.txt) has 3 rows", good + " (result.txt) has 2 rows"});
}

// ---- eval on any pair of files -----------------------------------------------------------------------------------

TEST_F(Matrix, EvalOnAnyPairOfFiles) {
  auto good = file("good.txt", "1 2\n3 4\n");
  auto garbage = file("garbage.bin", std::string("\x7f"
                                                 "ELF\x02\x01\x01\0",
                                                 8) +
                                         random_bytes(4096, 6));
  expect_refused(timed("eval --pred " + q(garbage) + " --truth " + q(good)), 1, {garbage + ":1:"});
  auto ckpt = tiny_weights();
  expect_refused(timed("eval --pred " + q(good) + " --truth " + q(ckpt)), 1, {ckpt + ":1:"});
  auto empty = file("empty.txt", "");
  expect_refused(timed("eval --pred " + q(empty) + " --truth " + q(good)), 1, {empty, "has 0 rows"});
  fs::create_directories(tmp_.path() / "folder");
  expect_refused(timed("eval --pred " + q(tmp_.str("folder")) + " --truth " + q(good)), 1,
                 {tmp_.str("folder"), "not a feature store (no manifest.json)"});
  expect_refused(timed("eval --pred " + q(good) + " --truth " + q(tmp_.str("missing.txt"))), 1,
                 {tmp_.str("missing.txt"), "cannot open for reading", "No such file"});
  expect_refused(timed("eval --pred /dev/zero --truth " + q(good)), 1, {"/dev/zero", "not a regular file"});
  auto fifo = tmp_.str("pipe.txt");
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  expect_refused(timed("eval --pred " + q(good) + " --truth " + q(fifo)), 1, {fifo, "not a regular file"});
  auto huge = file("huge_line.txt", std::string(20'000'000, '7') + " 1\n");
  expect_refused(timed("eval --pred " + q(huge) + " --truth " + q(good)), 1, {huge + ":1: field 1"});
  auto wide = file("wide_line.txt", "1 " + std::string(20'000'000, ' ') + "2\n3 4\n");
  auto w = timed("eval --pred " + q(wide) + " --truth " + q(good));
  // Either outcome is fine (scored, or refused naming the file), but not a crash.
  if (w.code == 0) {
    EXPECT_NE(w.out.find("score"), std::string::npos) << w.out;
  } else {
    expect_refused(w, 1, {wide});
  }
}

// ---- a tampered feature store ------------------------------------------------------------------------------------

class MatrixStore : public Matrix {
 protected:
  // features check, eval (labels only) and train (everything) must all refuse, naming `where` and `what`.
  void expect_store_refused(const std::string& s, const std::vector<std::string>& fragments) {
    auto c = run("features check " + q(s));
    expect_refused(c, 1, {"problem(s) found"});
    for (const auto& f : fragments) EXPECT_NE(c.all().find(f), std::string::npos) << f << " in:\n" << c.all();
    auto pred = file("pred.txt", "1 1\n");
    expect_refused(timed("eval --pred " + q(pred) + " --truth " + q(s)), 1, fragments);
    auto out = tmp_.str("run");
    expect_refused(run("train --features " + q(s) + " --out " + q(out)), 1, fragments);
    EXPECT_TRUE(snapshot_files(out).empty()) << "train left files behind";
  }
};

TEST_F(MatrixStore, ControlStoreIsComplete) {
  auto s = store_copy();
  auto c = run("features check " + q(s));
  EXPECT_EQ(c.code, 0) << c.all();
  EXPECT_NE(c.out.find("store is complete and consistent"), std::string::npos) << c.all();
}

TEST_F(MatrixStore, ShardTruncated) {
  auto s = store_copy();
  auto shard = first_shard(s);
  auto bytes = read_file(shard);
  write_file(shard, bytes.substr(0, bytes.size() - 100));
  expect_store_refused(s, {shard, "run past the end of the data section"});
}

TEST_F(MatrixStore, ShardByteFlippedInData) {
  auto s = store_copy();
  auto shard = first_shard(s);
  auto bytes = read_file(shard);
  bytes[bytes.size() - 20] ^= 0x10;  // inside the last tensor's data: structurally still a valid file
  write_file(shard, bytes);
  expect_store_refused(s, {shard, "content checksum mismatch"});
}

TEST_F(MatrixStore, ShardByteFlippedInHeader) {
  auto s = store_copy();
  auto shard = first_shard(s);
  auto bytes = read_file(shard);
  auto at = bytes.find("\"F64\"");
  ASSERT_NE(at, std::string::npos);
  bytes[at + 3] = '5';  // "F64" -> "F65"
  write_file(shard, bytes);
  expect_store_refused(s, {shard, "unknown dtype \"F65\""});
}

TEST_F(MatrixStore, ShardMissing) {
  auto s = store_copy();
  auto shard = first_shard(s);
  fs::remove(shard);
  expect_store_refused(s, {shard, "is missing"});
}

TEST_F(MatrixStore, ManifestEdited) {
  auto s = store_copy();
  auto mp = (fs::path(s) / "manifest.json").string();
  auto m = read_file(mp);
  const std::string original = m;
  auto at = m.find("\"split\": \"train\"");
  ASSERT_NE(at, std::string::npos) << m.substr(0, 400);
  m.replace(at, 16, "\"split\": \"test\"");
  write_file(mp, m);
  expect_store_refused(s, {mp, "fingerprint mismatch"});
  // A typed field holding what no airalign writes is named before the fingerprint is looked at.
  std::string unknown = original;
  unknown.replace(at, 16, "\"split\": \"val\"");
  write_file(mp, unknown);
  expect_store_refused(s, {mp, "field \"split\" holds \"val\", which this airalign does not know"});
  write_file(mp, m.substr(0, m.size() / 2));
  expect_store_refused(s, {mp, "invalid JSON"});
}

TEST_F(MatrixStore, PairsTsvEdited) {
  auto s = store_copy();
  auto tp = (fs::path(s) / "pairs.tsv").string();
  auto t = read_file(tp);
  auto at = t.find("image-");
  ASSERT_NE(at, std::string::npos);
  t[at + 6] = t[at + 6] == '9' ? '8' : '9';
  write_file(tp, t);
  expect_store_refused(s, {"manifest.json", "fingerprint mismatch"});
  write_file(tp, t + "garbage line without tabs\n");
  expect_store_refused(s, {tp, "expected 6 tab-separated fields"});
}

// ---- disk full, permission denied, interrupted writes ------------------------------------------------------------

// RLIMIT_FSIZE with SIGXFSZ ignored: a write past 64 blocks fails with EFBIG, as on a full disk.
const std::string kDiskFull = "trap '' XFSZ; ulimit -f 64;";

TEST_F(Matrix, DiskFullLeavesNoPartialOutput) {
  auto dir = tmp_.path() / "out";
  fs::create_directories(dir);
  auto w = (dir / "w.safetensors").string();
  auto r = run("make-weights --config " + q(tiny_config()) + " --out " + q(w), kDiskFull);
  expect_refused(r, 1, {w, "write failed"});
  EXPECT_TRUE(snapshot_files(dir).empty()) << "a partial or temp file was left";
  // an existing output stays as it was
  write_file(w, "previous output");
  r = run("make-weights --config " + q(tiny_config()) + " --out " + q(w), kDiskFull);
  expect_refused(r, 1, {w, "write failed"});
  auto after = snapshot_files(dir);
  ASSERT_EQ(after.size(), 1u);
  EXPECT_EQ(after.begin()->second, "previous output");
  // and without the limit the same command succeeds (the failure was the limit)
  auto ok = run("make-weights --config " + q(tiny_config()) + " --out " + q(w));
  EXPECT_EQ(ok.code, 0) << ok.err;
  EXPECT_NE(read_file(w), "previous output");
  EXPECT_NO_THROW(io::SafetensorsFile::open(w)) << "make-weights wrote no valid file";
}

TEST_F(Matrix, DiskFullDuringExtractionLeavesNoPartialShard) {
  // A store whose manifest and pairs.tsv exist (a first run) and whose shard is to be written: with the disk full
  // (1 KB left; the shard is about 3 KB), extract fails, leaves no partial shard and no temp file, and leaves
  // the rest of the store as it was; once there is room, a rerun completes the store.
  auto out = tmp_.str("feats");
  ASSERT_EQ(run(extract_args(tiny_weights(), out)).code, 0);
  ASSERT_TRUE(fs::exists(fs::path(out) / "manifest.json")) << "extract wrote no store";
  auto shard = first_shard(out);
  fs::remove(shard);
  auto before = snapshot_files(out);
  auto r = run(extract_args(tiny_weights(), out), "trap '' XFSZ; ulimit -f 2;");
  expect_refused(r, 1, {shard, "write failed"});
  EXPECT_EQ(snapshot_files(out), before) << "extract left a partial shard or a temp file";
  ASSERT_EQ(run(extract_args(tiny_weights(), out)).code, 0);
  auto c = run("features check " + q(out));
  EXPECT_EQ(c.code, 0) << c.all();
  EXPECT_NE(c.out.find("store is complete and consistent"), std::string::npos) << c.all();
}

// Tests run as root (here and in CI), where permission bits do not apply: drop to nobody for the command.
bool can_drop_root() {
  return ::geteuid() == 0 && std::system("setpriv --reuid=65534 --regid=65534 --clear-groups true") == 0;
}
const std::string kAsNobody = "setpriv --reuid=65534 --regid=65534 --clear-groups";

// A choice flag with a value it does not take is a usage error (exit 2) naming the value, raised while the command
// line is read: before any input is opened (the inputs here exist, so an input check would say something else) and
// before any output exists. One parser per choice serves every command that has the flag.
TEST_F(Matrix, BadChoiceFlagIsRefusedWhileTheCommandLineIsRead) {
  const std::string data = q(suite_->str("data")), w = q(tiny_weights()), c = q(tiny_config());
  const auto out = tmp_.path() / "out";
  const std::string extract =
      "extract --data " + data + " --weights " + w + " --config " + c + " --out " + q(out.string());
  const std::vector<std::pair<std::string, std::string>> rows = {
      {extract + " --device gpu", "device \"gpu\": expected cpu, cuda or cuda:N"},
      {extract + " --dtype f8", "unknown dtype \"f8\": expected auto, f32, bf16, f16 or f64"},
      {extract + " --store-dtype bf16", "store dtype \"bf16\": expected f16 or f32"},
      {extract + " --resize nearest", "unknown resize method \"nearest\": expected area or bicubic-aa"},
      {extract + " --subsample random", "--subsample must be uniform or balanced, got \"random\""},
      {extract + " --on-bad-image ignore", "--on-bad-image \"ignore\": must be error or skip"},
      {extract + " --split val", "unknown split \"val\" (expected train or test)"},
      {"pi3 --weights " + w + " --config " + c + " --images " + data + " --dump " + q(out.string()) + " --dtype half8",
       "unknown dtype \"half8\""},
      {"reconstruct --weights " + w + " --images " + data + " --out " + q(out.string()) + " --resize box",
       "unknown resize method \"box\""},
      // --image-size resizes --images: with --input (a tensor at its own size) it was ignored
      {"pi3 --weights " + w + " --config " + c + " --input " + data + " --image-size 28 --dump " + q(out.string()),
       "--input excludes --image-size"},
      // sigmoid(conf) is in (0, 1): NaN kept nothing without a word, and so did 1 or more
      {"reconstruct --weights " + w + " --images " + data + " --out " + q(out.string()) + " --conf-threshold nan",
       "--conf-threshold nan: must be in [0, 1)"},
      {"reconstruct --weights " + w + " --images " + data + " --out " + q(out.string()) + " --conf-threshold 1",
       "--conf-threshold 1: must be in [0, 1)"},
      {"predict --features " + q(suite_->str("store")) + " --model " + data + " --out " + q(out.string()) +
           " --snap nearest",
       "--snap \"nearest\": the only snapping rule is pairuav"},
      {"predict --features " + q(suite_->str("store")) + " --model " + data + " --out " + q(out.string()) +
           " --device cuda:x",
       "device \"cuda:x\""},
      {"align --weights " + w + " --model " + data + " " + w + " " + w + " --dtype 16", "unknown dtype \"16\""},
      {"follow --weights " + w + " --model " + data + " --target " + w + " " + data + " --on-bad-frame retry",
       "--on-bad-frame 'retry' must be skip or stop"},
      {"train --features " + q(suite_->str("store")) + " --out " + q(out.string()) + " --device tpu", "device \"tpu\""},
      {"demo --out " + q(out.string()) + " --device gpu", "device \"gpu\""},
      // A negative seed: CLI11 alone would wrap it around into 2^64 - 3 and run.
      {"synth --out " + q(out.string()) + " --seed -3", "--seed: must be >= 0, got -3"},
      {extract + " --seed -1", "--seed: must be >= 0, got -1"},
      {"train --features " + q(suite_->str("store")) + " --out " + q(out.string()) + " --seed -3",
       "--seed: must be >= 0, got -3"},
      {"make-weights --config " + c + " --out " + q(out.string()) + " --seed -2", "--seed: must be >= 0"},
  };
  for (const auto& [args, fragment] : rows) {
    SCOPED_TRACE(args);
    expect_refused(run(args), 2, {fragment});
    EXPECT_FALSE(fs::exists(out)) << "an output was made";
  }
}

TEST_F(Matrix, PermissionDeniedOnTheOutputFolder) {
  if (!can_drop_root() && ::geteuid() == 0) GTEST_SKIP() << "root without setpriv: permission bits cannot be tested";
  const std::string prefix = ::geteuid() == 0 ? kAsNobody : "";
  auto dir = tmp_.path() / "locked";
  fs::create_directories(dir);
  fs::permissions(dir, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec | fs::perms::others_read |
                           fs::perms::others_exec);
  auto w = (dir / "w.safetensors").string();
  auto r = run("make-weights --config " + q(tiny_config()) + " --out " + q(w), prefix);
  expect_refused(r, 1, {w, "Permission denied"});
  EXPECT_TRUE(snapshot_files(dir).empty());
}

TEST_F(Matrix, PermissionDeniedOnAnInput) {
  if (!can_drop_root() && ::geteuid() == 0) GTEST_SKIP() << "root without setpriv: permission bits cannot be tested";
  const std::string prefix = ::geteuid() == 0 ? kAsNobody : "";
  auto ck = inspect("secret.safetensors", craft(kGoodHeader, kData40));
  auto txt = file("secret.txt", "1 2\n");
  for (const auto& p : {ck, txt}) fs::permissions(p, fs::perms::owner_read | fs::perms::owner_write);
  expect_refused(run("inspect " + q(ck), prefix), 1, {ck, "cannot open", "Permission denied"});
  expect_refused(run("eval --pred " + q(txt) + " --truth " + q(txt), prefix), 1,
                 {txt, "cannot open for reading", "Permission denied"});
}

TEST_F(Matrix, InterruptedWriteLeftoverIsNeitherReadNorKept) {
  // a killed writer's temp file (a dead pid) beside the output: never taken for the output, removed by the next
  // write of that output
  auto dir = tmp_.path() / "out";
  auto w = (dir / "w.safetensors").string();
  auto partial = craft(kGoodHeader, kData40).substr(0, 50);
  // pid 4194303 is the largest Linux allows (pid_max); the name follows common/fs.h's temp_path_for
  auto leftover = (dir / (".w.safetensors.tmp.4194303.0.123." + temp_host_tag())).string();
  write_file(leftover, partial);
  expect_refused(timed("inspect " + q(w)), 1, {w, "No such file"});
  ASSERT_EQ(run("make-weights --config " + q(tiny_config()) + " --out " + q(w)).code, 0);
  auto r = timed("inspect " + q(w));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find(w + ": valid safetensors"), std::string::npos) << r.out;
  EXPECT_FALSE(fs::exists(leftover)) << "the stale temp file was kept";
  EXPECT_EQ(snapshot_files(dir).size(), 1u);
}

TEST_F(Matrix, InterruptedShardWriteInAStore) {
  auto s = store_copy();
  auto shard = first_shard(s);
  auto name = fs::path(shard).filename().string();
  auto leftover = (fs::path(s) / "shards" / ("." + name + ".tmp.4194303.0.77." + temp_host_tag())).string();
  write_file(leftover, read_file(shard).substr(0, 100));
  auto c = run("features check " + q(s));
  expect_refused(c, 1, {"problem(s) found"});
  EXPECT_NE(c.all().find(leftover + ": not part of the plan (temp file of an interrupted run)"), std::string::npos)
      << c.all();
  // readers take the store's shards only: the leftover is not read as a result
  auto pred = file("pred.txt", "1 1\n");
  auto e = timed("eval --pred " + q(pred) + " --truth " + q(s));
  EXPECT_EQ(e.code, 1);
  EXPECT_NE(e.err.find("has 1 rows"), std::string::npos) << e.err;  // the store's 40 rows, not the leftover
}

}  // namespace
}  // namespace airalign::test
