// airalign synth: labels against the cameras written in synth.json, the closed form of docs/pairuav.md §3.2, the
// PairUAV layout (docs/pairuav.md §2), the official row order of test_truth.txt (docs/pairuav.md §5), determinism,
// decoding, and bad arguments.
#include <gtest/gtest.h>

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include "airalign/common/circular.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/data/check.h"
#include "airalign/data/labels.h"
#include "airalign/data/pairuav.h"
#include "airalign/data/synth.h"
#include "airalign/data/synth_approach.h"
#include "airalign/data/synth_render.h"
#include "airalign/eval/result_txt.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"
#include "airalign/io/video.h"
#include "pairuav_tree.h"
#include "test_util.h"

namespace airalign {
namespace {

namespace fs = std::filesystem;
using io::json;
using test::list_names;
using test::snapshot_files;
// The closed form, written out from docs/pairuav.md §3.2 independently of the code under test.
using test::spec_step;

// Difference of two angles in degrees, wrapped to [-180, 180).
double angle_diff(double a, double b) {
  double d = std::fmod(a - b + 180.0, 360.0);
  if (d < 0) d += 360.0;
  return d - 180.0;
}

struct Cam {
  double pos[3];
  double R[9];  // row-major rotation block of cam_to_world
  double K[9];
};

struct SceneRec {
  std::string split, id;
  double target[3];
  std::map<int, Cam> cams;              // frame -> camera
  std::map<std::string, int> frame_of;  // file (relative to out) -> frame
};

std::vector<SceneRec> read_scenes(const fs::path& out) {
  json meta = io::read_json_file((out / "synth.json").string());
  std::vector<SceneRec> v;
  for (const auto& s : meta.at("scenes")) {
    SceneRec r;
    r.split = s.at("split").get<std::string>();
    r.id = s.at("id").get<std::string>();
    for (int k = 0; k < 3; ++k) r.target[k] = s.at("target")[k].get<double>();
    for (const auto& f : s.at("frames")) {
      Cam c;
      for (int i = 0; i < 3; ++i) {
        c.pos[i] = f.at("cam_to_world")[i][3].get<double>();
        for (int j = 0; j < 3; ++j) {
          c.R[i * 3 + j] = f.at("cam_to_world")[i][j].get<double>();
          c.K[i * 3 + j] = f.at("K")[i][j].get<double>();
        }
      }
      int fr = f.at("frame").get<int>();
      r.cams[fr] = c;
      r.frame_of[f.at("file").get<std::string>()] = fr;
    }
    v.push_back(r);
  }
  return v;
}

double cam_azimuth(const Cam& c, const double* t) {
  return std::atan2(c.pos[1] - t[1], c.pos[0] - t[0]) * 180.0 / M_PI;
}
double cam_distance(const Cam& c, const double* t) {
  return std::sqrt(std::pow(c.pos[0] - t[0], 2) + std::pow(c.pos[1] - t[1], 2) + std::pow(c.pos[2] - t[2], 2));
}

std::string synth_args(const fs::path& out, int seed, const std::string& extra = "") {
  return "synth --out " + test::shell_quote(out.string()) +
         " --train-scenes 2 --test-scenes 1 --frames 6 --image-size 64 --seed " + std::to_string(seed) + " " + extra;
}

// The same settings as synth_args, for in-process runs (no CLI start-up cost).
data::SynthOptions tiny(const fs::path& out, uint64_t seed, int threads = 0) {
  auto o = test::small_synth_options(out, 2, 1, 6, 64, seed);
  o.threads = threads;
  return o;
}

using test::error_of;

// One tiny data set shared by the layout/label tests, rendered once per test process.
class SynthRun : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new test::TempDir();
    out_ = tmp_->path() / "ds";
    result_ = data::generate_synth(tiny(out_, 7, 2));
  }
  static void TearDownTestSuite() {
    delete tmp_;
    tmp_ = nullptr;
  }
  static test::TempDir* tmp_;
  static fs::path out_;
  static data::SynthResult result_;
};
test::TempDir* SynthRun::tmp_ = nullptr;
fs::path SynthRun::out_;
data::SynthResult SynthRun::result_;

constexpr int kF = 6;

TEST(SynthClosedForm, StepsAndRealLabels) {
  EXPECT_EQ(data::synth_trajectory_step(1), 0);
  EXPECT_EQ(data::synth_trajectory_step(2), 4);
  EXPECT_EQ(data::synth_trajectory_step(54), 264);
  for (int f = 1; f <= 54; ++f) EXPECT_EQ(data::synth_trajectory_step(f), spec_step(f)) << f;
  // Real PairUAV labels quoted in docs/pairuav.md §3.1/§3.2 (heading, range).
  struct Case {
    int a, b;
    double h, r;
  };
  for (const Case& c : {Case{20, 14, -120, 15}, Case{1, 30, -144, -72}, Case{13, 1, 124, 29.5}, Case{2, 1, -16, 2},
                        Case{44, 8, 0, 90}, Case{18, 31, -100, -32.5}}) {
    auto l = data::synth_closed_form(c.a, c.b);
    EXPECT_NEAR(angle_diff(l.heading_num, c.h), 0.0, 1e-9) << c.a << "_" << c.b;
    EXPECT_NEAR(l.range_num, c.r, 1e-12) << c.a << "_" << c.b;
  }
  // Headings lie in (-180, 180]; |D| = 45 steps gives 180 from both sides.
  EXPECT_EQ(angles::wrap_heading(-180.0), 180.0);
  EXPECT_EQ(angles::wrap_heading(180.0), 180.0);
  EXPECT_EQ(angles::wrap_heading(-179.0), -179.0);
  EXPECT_EQ(angles::wrap_heading(540.0), 180.0);
  EXPECT_EQ(angles::wrap_heading(-720.0), 0.0);
  for (int a = 1; a <= 54; ++a)
    for (int b = 1; b <= 54; ++b) {
      auto l = data::synth_closed_form(a, b);
      EXPECT_GT(l.heading_num, -180.0);
      EXPECT_LE(l.heading_num, 180.0);
      EXPECT_LE(std::abs(l.range_num), 132.0);
      EXPECT_FALSE(std::signbit(l.range_num) && l.range_num == 0) << "negative zero for " << a << "_" << b;
    }
}

TEST(SynthCamera, SpiralOfPairuavSection32) {
  const std::array<double, 3> target{1.5, -2.0, 9.0};
  for (int f = 1; f <= 54; ++f) {
    auto fr = data::synth_frame_camera(f, 100, target);
    const auto& M = fr.camera.cam_to_world;
    const double d[3] = {M[3] - target[0], M[7] - target[1], M[11] - target[2]};
    const double rho = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    EXPECT_NEAR(rho, 256.0 - 0.5 * spec_step(f), 1e-9);
    EXPECT_NEAR(std::asin(d[2] / rho) * 180 / M_PI, 45.0, 1e-9);  // 45 degree elevation
    EXPECT_NEAR(angle_diff(std::atan2(d[1], d[0]) * 180 / M_PI, data::kSynthAzimuth0Deg + 4.0 * spec_step(f)), 0.0,
                1e-9);
    // Rotation is orthonormal, z (forward) points at the target, x (right) is horizontal, y (down) points down.
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        double s = 0;
        for (int k = 0; k < 3; ++k) s += M[k * 4 + i] * M[k * 4 + j];
        EXPECT_NEAR(s, i == j ? 1.0 : 0.0, 1e-12);
      }
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(M[k * 4 + 2], -d[k] / rho, 1e-12);
    EXPECT_NEAR(M[8], 0.0, 1e-12);
    EXPECT_LT(M[9], 0.0);
    // Intrinsics: square pixels, centred principal point, the documented field of view.
    EXPECT_NEAR(fr.camera.K[2], 50.0, 1e-12);
    EXPECT_NEAR(2 * std::atan(50.0 / fr.camera.K[0]) * 180 / M_PI, data::kSynthFovDeg, 1e-9);
  }
}

// The renderer uses the camera model written to synth.json: the hit point of the ray through (u, v) projects back
// to (u, v) through K and the inverse of cam_to_world.
TEST(SynthRender, RaysFollowTheRecordedCamera) {
  auto scene = data::synth_detail::make_scene(3, "train", 0, "0839");
  ASSERT_FALSE(scene.convexes.empty());
  int hits_building = 0;
  for (int f : {1, 17, 40, 54}) {
    auto fr = data::synth_frame_camera(f, 64, {scene.target.x, scene.target.y, scene.target.z});
    const auto& M = fr.camera.cam_to_world;
    const auto& K = fr.camera.K;
    for (double u : {0.5, 13.25, 32.0, 50.5, 63.5})
      for (double v : {0.5, 20.75, 32.0, 63.5}) {
        data::synth_detail::Vec3 o, d;
        data::synth_detail::camera_ray(fr.camera, u, v, o, d);
        auto h = data::synth_detail::trace(scene, o, d);
        ASSERT_TRUE(h.hit) << "frame " << f << " (" << u << ", " << v << ") sees the sky";
        if (h.ref >= 0) ++hits_building;
        const double w[3] = {h.p.x - M[3], h.p.y - M[7], h.p.z - M[11]};
        double c[3];
        for (int i = 0; i < 3; ++i) c[i] = M[0 * 4 + i] * w[0] + M[1 * 4 + i] * w[1] + M[2 * 4 + i] * w[2];
        ASSERT_GT(c[2], 0);
        EXPECT_NEAR(K[0] * c[0] / c[2] + K[2], u, 1e-6);
        EXPECT_NEAR(K[4] * c[1] / c[2] + K[5], v, 1e-6);
        if (h.ref == -1) {
          EXPECT_NEAR(h.p.z, 0.0, 1e-9);  // the ground is z = 0
        }
      }
  }
  EXPECT_GT(hits_building, 0);
}

TEST_F(SynthRun, LayoutAndCounts) {
  EXPECT_EQ(result_.images, 3 * kF);
  EXPECT_EQ(result_.train_pairs, 2 * kF * kF);
  EXPECT_EQ(result_.test_pairs, kF * kF);
  ASSERT_EQ(result_.scenes.size(), 3u);
  EXPECT_EQ(result_.scenes[0].id, "0839");
  json meta = io::read_json_file((out_ / "synth.json").string());
  EXPECT_EQ(meta.at("complete"), true);
  EXPECT_EQ(meta.at("settings").at("frames"), kF);
  EXPECT_EQ(meta.at("camera_model").at("fov_deg"), data::kSynthFovDeg);
  EXPECT_EQ(result_.scenes[2].id, "0000");

  EXPECT_EQ(list_names(out_),
            (std::vector<std::string>{"synth.json", "test", "test_tour", "test_truth.txt", "train", "train_tour"}));
  EXPECT_EQ(list_names(out_ / "train_tour"), (std::vector<std::string>{"0839", "0840"}));
  EXPECT_EQ(list_names(out_ / "train"), (std::vector<std::string>{"0839", "0840"}));
  EXPECT_EQ(list_names(out_ / "test"), (std::vector<std::string>{"0000"}));
  std::vector<std::string> frames;
  for (int f = 1; f <= kF; ++f) frames.push_back("image-0" + std::to_string(f) + ".jpeg");
  for (const char* bid : {"0839", "0840"}) {
    EXPECT_EQ(list_names(out_ / "train_tour" / bid), frames);
    std::vector<std::string> want;
    for (int a = 1; a <= kF; ++a)
      for (int b = 1; b <= kF; ++b) want.push_back("0" + std::to_string(a) + "_0" + std::to_string(b) + ".json");
    std::sort(want.begin(), want.end());
    EXPECT_EQ(list_names(out_ / "train" / bid), want);
  }
  auto test_images = list_names(out_ / "test_tour");
  ASSERT_EQ(test_images.size(), static_cast<size_t>(kF));
  std::set<std::string> stems;
  for (const auto& n : test_images) {
    EXPECT_TRUE(std::regex_match(n, std::regex("[a-z0-9]{12}\\.webp"))) << n;
    stems.insert(n.substr(0, 12));
  }
  EXPECT_EQ(stems.size(), static_cast<size_t>(kF));
  auto tests = list_names(out_ / "test" / "0000");
  ASSERT_EQ(tests.size(), static_cast<size_t>(kF * kF));
  std::set<std::pair<std::string, std::string>> pairs;
  bool shuffled = false;
  auto scenes = read_scenes(out_);
  const SceneRec& ts = scenes.at(2);
  ASSERT_EQ(ts.split, "test");
  for (int k = 0; k < kF * kF; ++k) {
    char name[16];
    std::snprintf(name, sizeof name, "%04d.json", k);
    EXPECT_EQ(tests[static_cast<size_t>(k)], name);
    std::string path = (out_ / "test" / "0000" / name).string();
    json j = io::read_json_file(path);
    EXPECT_EQ(j.size(), 2u) << path << ": test JSONs carry only image_a and image_b";
    std::string a = j.at("image_a").get<std::string>(), b = j.at("image_b").get<std::string>();
    EXPECT_TRUE(fs::is_regular_file(out_ / "test_tour" / a)) << path << " names " << a;
    EXPECT_TRUE(fs::is_regular_file(out_ / "test_tour" / b)) << path << " names " << b;
    pairs.insert({a, b});
    int fa = ts.frame_of.at("test_tour/" + a), fb = ts.frame_of.at("test_tour/" + b);
    if (fa != k / kF + 1 || fb != k % kF + 1) shuffled = true;
  }
  EXPECT_EQ(pairs.size(), static_cast<size_t>(kF * kF)) << "every ordered pair once";
  EXPECT_TRUE(shuffled) << "test JSON order is the plain frame order";
}

TEST_F(SynthRun, TrainLabelsMatchCamerasAndClosedForm) {
  auto scenes = read_scenes(out_);
  ASSERT_EQ(scenes.size(), 3u);
  int checked = 0;
  for (const auto& s : scenes) {
    if (s.split != "train") continue;
    ASSERT_EQ(s.cams.size(), static_cast<size_t>(kF));
    for (const auto& e : fs::directory_iterator(out_ / "train" / s.id)) {
      const std::string path = e.path().string();
      json j = io::read_json_file(path);
      ASSERT_EQ(j.size(), 4u) << path;
      const std::string ia = j.at("image_a").get<std::string>(), ib = j.at("image_b").get<std::string>();
      std::smatch ma, mb;
      ASSERT_TRUE(std::regex_match(ia, ma, std::regex(s.id + "/image-(\\d\\d)\\.jpeg"))) << path << ": " << ia;
      ASSERT_TRUE(std::regex_match(ib, mb, std::regex(s.id + "/image-(\\d\\d)\\.jpeg"))) << path << ": " << ib;
      const int fa = std::stoi(ma[1]), fb = std::stoi(mb[1]);
      EXPECT_EQ(e.path().filename().string(), ma[1].str() + "_" + mb[1].str() + ".json");
      EXPECT_TRUE(fs::is_regular_file(out_ / "train_tour" / ia));
      const double h = j.at("heading_num").get<double>(), r = j.at("range_num").get<double>();
      // What the cameras imply: change of azimuth about the target, change of camera-target distance.
      const Cam &ca = s.cams.at(fa), &cb = s.cams.at(fb);
      const double h_cam = cam_azimuth(cb, s.target) - cam_azimuth(ca, s.target);
      const double r_cam = cam_distance(cb, s.target) - cam_distance(ca, s.target);
      EXPECT_NEAR(angle_diff(h, h_cam), 0.0, 1e-9) << path;
      EXPECT_NEAR(r, r_cam, 1e-9) << path;
      // The closed form of docs/pairuav.md §3.2.
      const int64_t D = spec_step(fb) - spec_step(fa);
      EXPECT_NEAR(angle_diff(h, 4.0 * D), 0.0, 1e-9) << path;
      EXPECT_NEAR(r, -0.5 * D, 1e-12) << path;
      EXPECT_GT(h, -180.0);
      EXPECT_LE(h, 180.0);
      ++checked;
    }
  }
  EXPECT_EQ(checked, 2 * kF * kF);
}

// docs/pairuav.md §5: group by the numeric value of its first run of digits, then the string; file by numeric stem,
// then the string.
std::pair<long long, std::string> order_key(const std::string& s) {
  std::smatch m;
  long long v = std::regex_search(s, m, std::regex("\\d+")) ? std::stoll(m[0]) : -1;
  return {v, s};
}

TEST_F(SynthRun, TestTruthFollowsOfficialOrder) {
  struct Row {
    std::pair<long long, std::string> g, f;
    fs::path path;
  };
  std::vector<Row> rows;
  for (const auto& ge : fs::directory_iterator(out_ / "test"))
    for (const auto& fe : fs::directory_iterator(ge.path()))
      rows.push_back({order_key(ge.path().filename().string()), order_key(fe.path().stem().string()), fe.path()});
  std::sort(rows.begin(), rows.end(),
            [](const Row& a, const Row& b) { return std::tie(a.g, a.f) < std::tie(b.g, b.f); });

  auto scenes = read_scenes(out_);
  std::map<std::string, std::pair<const SceneRec*, int>> by_name;  // masked file -> (scene, frame)
  for (const auto& s : scenes)
    if (s.split == "test")
      for (const auto& [file, fr] : s.frame_of) by_name[fs::path(file).filename().string()] = {&s, fr};

  std::ifstream in(out_ / "test_truth.txt");
  std::string line;
  size_t i = 0;
  while (std::getline(in, line)) {
    ASSERT_LT(i, rows.size()) << "more truth lines than test JSONs";
    ASSERT_TRUE(std::regex_match(line, std::regex("-?\\d+\\.\\d{6} -?\\d+\\.\\d{6}")))
        << "line " << i + 1 << ": " << line;
    double h = 0, r = 0;
    std::istringstream(line) >> h >> r;
    json j = io::read_json_file(rows[i].path.string());
    auto [sa, fa] = by_name.at(j.at("image_a").get<std::string>());
    auto [sb, fb] = by_name.at(j.at("image_b").get<std::string>());
    EXPECT_EQ(sa, sb) << "pairs stay within one scene";
    EXPECT_EQ(sa->id, rows[i].path.parent_path().filename().string()) << "one group folder per test scene";
    const int64_t D = spec_step(fb) - spec_step(fa);
    EXPECT_NEAR(angle_diff(h, 4.0 * D), 0.0, 1e-6) << "line " << i + 1;
    EXPECT_NEAR(r, -0.5 * D, 1e-6) << "line " << i + 1;
    // ... and the test cameras agree with that truth too.
    const double h_cam = cam_azimuth(sa->cams.at(fb), sa->target) - cam_azimuth(sa->cams.at(fa), sa->target);
    EXPECT_NEAR(angle_diff(h, h_cam), 0.0, 1e-6);
    ++i;
  }
  EXPECT_EQ(i, rows.size());
  EXPECT_EQ(i, static_cast<size_t>(kF * kF));
}

TEST_F(SynthRun, ImagesDecodeWithTheRightSize) {
  std::vector<fs::path> images;
  for (const auto& e : fs::recursive_directory_iterator(out_ / "train_tour")) images.push_back(e.path());
  for (const auto& e : fs::directory_iterator(out_ / "test_tour")) images.push_back(e.path());
  images.erase(std::remove_if(images.begin(), images.end(), [](const fs::path& p) { return fs::is_directory(p); }),
               images.end());
  ASSERT_EQ(images.size(), static_cast<size_t>(3 * kF));
  for (const auto& p : images) {
    auto img = io::load_image(p.string(), {0, 0});
    ASSERT_EQ(img.sizes(), (at::IntArrayRef{3, 64, 64})) << p;
    EXPECT_GT(img.std().item<double>(), 0.03) << p << " is nearly uniform";
  }
  // Scenes differ from each other, frames of one scene differ from each other.
  auto a = io::load_image((out_ / "train_tour/0839/image-01.jpeg").string(), {0, 0});
  auto b = io::load_image((out_ / "train_tour/0840/image-01.jpeg").string(), {0, 0});
  auto c = io::load_image((out_ / "train_tour/0839/image-04.jpeg").string(), {0, 0});
  EXPECT_GT((a - b).abs().mean().item<double>(), 0.02);
  EXPECT_GT((a - c).abs().mean().item<double>(), 0.02);
}

// The CLI writes exactly what the library writes, and reports it on stdout.
TEST_F(SynthRun, CliMatchesLibraryAndThreadCount) {
  test::TempDir tmp;
  auto r = test::run_cli(synth_args(tmp.path() / "cli", 7, "--threads 1"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  json summary = io::parse_json_strict(r.out, "stdout");
  EXPECT_EQ(summary.at("images").get<int>(), 3 * kF);
  EXPECT_EQ(summary.at("train_pairs").get<int>(), 2 * kF * kF);
  EXPECT_EQ(summary.at("test_pairs").get<int>(), kF * kF);
  EXPECT_EQ(fs::path(summary.at("test_truth").get<std::string>()), tmp.path() / "cli" / "test_truth.txt");
  auto ref = snapshot_files(out_), cli = snapshot_files(tmp.path() / "cli");
  ASSERT_EQ(ref.size(), cli.size());
  for (const auto& [k, v] : ref) {
    ASSERT_TRUE(cli.count(k)) << k;
    EXPECT_TRUE(cli[k] == v) << k << " differs between the library (2 threads) and the CLI (--threads 1)";
  }
}

TEST_F(SynthRun, DeterministicPerSeed) {
  test::TempDir tmp;
  data::generate_synth(tiny(tmp.path() / "same", 7, 1));
  EXPECT_TRUE(snapshot_files(out_) == snapshot_files(tmp.path() / "same"))
      << "same seed, other thread count: other bytes";
  auto res = data::generate_synth(tiny(tmp.path() / "other", 8));
  auto ref = snapshot_files(out_), other = snapshot_files(tmp.path() / "other");
  EXPECT_NE(other.at("train_tour/0839/image-01.jpeg"), ref.at("train_tour/0839/image-01.jpeg"));
  EXPECT_NE(other.at(res.scenes[2].frames[0].file), ref.at(result_.scenes[2].frames[0].file))
      << "test images depend on the seed";
  EXPECT_NE(res.scenes[2].frames[0].file, result_.scenes[2].frames[0].file) << "masked names depend on the seed";
  EXPECT_NE(other.at("synth.json"), ref.at("synth.json"));
  EXPECT_NE(other.at("test/0000/0000.json"), ref.at("test/0000/0000.json")) << "masked names depend on the seed";
}

TEST_F(SynthRun, RerunSameSettingsAcceptedOthersRefused) {
  test::TempDir tmp;
  const fs::path dir = tmp.path() / "ds";
  data::generate_synth(tiny(dir, 7));
  // A leftover temp file of an interrupted run is cleaned; the result equals a fresh run.
  write_file_atomic(dir / "train" / "0839" / ".01_01.json.tmp.1.2.3", "partial");
  EXPECT_NO_THROW(data::generate_synth(tiny(dir, 7)));
  auto ref = snapshot_files(out_);
  EXPECT_TRUE(snapshot_files(dir) == ref);

  std::string e = error_of([&] { data::generate_synth(tiny(dir, 9)); });
  EXPECT_NE(e.find("other settings"), std::string::npos) << e;
  EXPECT_NE(e.find("seed 9 (have 7)"), std::string::npos) << e;
  auto o = tiny(dir, 7);
  o.frames = 5;
  e = error_of([&] { data::generate_synth(o); });
  EXPECT_NE(e.find("frames 5 (have 6)"), std::string::npos) << e;
  EXPECT_TRUE(snapshot_files(dir) == ref) << "a refused run must not touch the folder";

  // A synth.json that is not ours, or broken, is refused too.
  const fs::path foreign = tmp.path() / "foreign";
  fs::create_directories(foreign);
  write_file_atomic(foreign / "synth.json", "{\"format\": \"something-else\"}");
  e = error_of([&] { data::generate_synth(tiny(foreign, 7)); });
  EXPECT_NE(e.find("not a synth.json written by airalign synth"), std::string::npos) << e;
  write_file_atomic(foreign / "synth.json", "{\"format\": ");
  e = error_of([&] { data::generate_synth(tiny(foreign, 7)); });
  EXPECT_NE(e.find("synth.json"), std::string::npos) << e;
  EXPECT_EQ(list_names(foreign), std::vector<std::string>{"synth.json"});
}

// An approach flight along the first train scene from orbit frame 1 to 6, in 5 frames (steps 0, 6, 12, 18, 24): its
// end poses render exactly the orbit frames `synth` wrote (same pixels, same encoder), its truth is the labels' rule.
TEST_F(SynthRun, ApproachFlightRendersTheOrbitsPosesAndCarriesTheLabelsTruth) {
  test::TempDir tmp;
  data::ApproachOptions a;
  a.out_dir = tmp.path() / "approach";
  a.seed = 7;
  a.split = "train";
  a.scene = 0;
  a.start_frame = 1;
  a.goal_frame = kF;
  a.frames = 5;
  a.image_size = 64;
  const auto r = data::generate_approach(a);
  ASSERT_EQ(r.frames.size(), 5u);
  const fs::path tour = out_ / "train_tour" / "0839";
  EXPECT_EQ(test::slurp(r.goal), test::slurp(tour / "image-06.jpeg"));
  EXPECT_EQ(test::slurp(r.out_dir / r.frames.front().file), test::slurp(tour / "image-01.jpeg"));
  EXPECT_EQ(test::slurp(r.out_dir / r.frames.back().file), test::slurp(tour / "image-06.jpeg"));
  const auto first = data::synth_closed_form(1, kF);
  EXPECT_NEAR(r.frames.front().heading, first.heading_num, 1e-12);
  EXPECT_NEAR(r.frames.front().range, first.range_num, 1e-12);
  EXPECT_EQ(r.frames.back().heading, 0.0);
  EXPECT_EQ(r.frames.back().range, 0.0);
  for (size_t i = 0; i < r.frames.size(); ++i) {
    const auto& f = r.frames[i];
    EXPECT_DOUBLE_EQ(f.step, 6.0 * static_cast<double>(i));
    EXPECT_NEAR(f.range, -0.5 * (24.0 - f.step), 1e-12);
    EXPECT_NEAR(f.heading, angles::wrap_heading(4.0 * (24.0 - f.step)), 1e-12);
    EXPECT_DOUBLE_EQ(f.timestamp, static_cast<double>(i) / a.fps);
    EXPECT_TRUE(fs::exists(r.out_dir / f.file)) << f.file;
  }
  const auto lines = test::slurp(r.truth_csv);
  EXPECT_EQ(std::count(lines.begin(), lines.end(), '\n'), 6);
  const auto j = io::read_json_file(r.json.string());
  EXPECT_TRUE(j.at("complete").get<bool>());
  EXPECT_EQ(j.at("flight").size(), 5u);
  // The video holds the same frames where the build can write one.
  if (io::video_available()) {
    ASSERT_FALSE(r.video.empty());
    io::VideoReader v(r.video.string());
    std::vector<uint8_t> bgr;
    int w = 0, h = 0, n = 0;
    double ts = 0;
    while (v.read(bgr, w, h, ts)) {
      EXPECT_EQ(w, 64);
      EXPECT_EQ(h, 64);
      ++n;
    }
    EXPECT_EQ(n, 5);
  } else {
    EXPECT_TRUE(r.video.empty());
  }
  // Bad options name themselves.
  a.goal_frame = 1;
  EXPECT_NE(error_of([&] { data::generate_approach(a); }).find("start and goal frames"), std::string::npos);
  a.goal_frame = 55;
  EXPECT_NE(error_of([&] { data::generate_approach(a); }).find("goal frame 55"), std::string::npos);
}

TEST(SynthArgs, BadOptionsFailClearly) {
  test::TempDir tmp;
  struct Case {
    std::function<void(data::SynthOptions&)> set;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {[](auto& o) { o.frames = 1; }, "--frames 1: need at least 2"},
      {[](auto& o) { o.frames = 55; }, "up to 134.5 m, beyond PairUAV's +-132 m"},
      {[](auto& o) { o.frames = 1000; }, "--frames 1000"},
      {[](auto& o) { o.image_size = 15; }, "--image-size 15"},
      {[](auto& o) { o.image_size = 100000; }, "--image-size 100000"},
      {[](auto& o) { o.train_scenes = 0, o.test_scenes = 0; }, "at least one train or test scene"},
      {[](auto& o) { o.train_scenes = -1; }, "--train-scenes -1"},
      {[](auto& o) { o.test_scenes = 10001; }, "--test-scenes 10001"},
      {[](auto& o) { o.train_scenes = 9162; }, "--train-scenes 9162"},
      {[](auto& o) { o.threads = -2; }, "--threads -2"},
      {[](auto& o) { o.image_format = "tiff"; }, "--image-format \"tiff\""},
      {[](auto& o) { o.out_dir.clear(); }, "--out is required"},
  };
  for (const auto& c : cases) {
    auto o = tiny(tmp.path() / "x", 1);
    c.set(o);
    bool usage = false;
    std::string msg;
    try {
      data::generate_synth(o);
    } catch (const UsageError& e) {
      usage = true;
      msg = e.what();
    } catch (const Error& e) {
      msg = e.what();
    }
    EXPECT_TRUE(usage) << c.needle << ": " << msg;
    EXPECT_NE(msg.find(c.needle), std::string::npos) << msg;
    EXPECT_FALSE(fs::exists(tmp.path() / "x")) << c.needle << ": no output on bad options";
  }
  tiny(tmp.path() / "x", 1).validate();  // and the tiny settings themselves are fine
  auto o = tiny(tmp.path() / "x", 1);
  o.frames = 54;
  o.validate();

  // Not writable: --out below a regular file.
  write_file_atomic(tmp.path() / "file", "x");
  std::string e = error_of([&] { data::generate_synth(tiny(tmp.path() / "file" / "sub", 1)); });
  EXPECT_NE(e.find("cannot create --out"), std::string::npos) << e;
  e = error_of([&] { data::generate_synth(tiny(tmp.path() / "file", 1)); });
  EXPECT_NE(e.find("exists and is not a folder"), std::string::npos) << e;
  // A folder holding other files is left alone.
  fs::create_directories(tmp.path() / "busy");
  write_file_atomic(tmp.path() / "busy" / "notes.txt", "mine");
  e = error_of([&] { data::generate_synth(tiny(tmp.path() / "busy", 1)); });
  EXPECT_NE(e.find("not empty"), std::string::npos) << e;
  EXPECT_EQ(list_names(tmp.path() / "busy"), std::vector<std::string>{"notes.txt"});
}

// The CLI turns bad values into a clear message and exit code 2 (usage), and folder problems into exit code 1.
TEST(SynthArgs, CliExitCodes) {
  test::TempDir tmp;
  auto r = test::run_cli("synth --out " + test::shell_quote(tmp.str("x")) + " --frames 55");
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("airalign: error: synth: --frames 55"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(tmp.path() / "x"));
  r = test::run_cli("synth --frames 6");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--out"), std::string::npos) << r.err;
  fs::create_directories(tmp.path() / "busy");
  write_file_atomic(tmp.path() / "busy" / "notes.txt", "mine");
  r = test::run_cli(synth_args(tmp.path() / "busy", 1));
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("not empty"), std::string::npos) << r.err;
}

// `synth --approach-frames N`: the flight goes around the first test scene at synth's own size and format, into
// OUT/approach, and is the one generate_approach makes for those settings; a bad flight value is refused before
// anything is written.
TEST(SynthArgs, CliApproachFlightUsesTheScenesSettings) {
  test::TempDir tmp;
  auto r = test::run_cli(synth_args(tmp.path() / "s", 3, "--image-format ppm --approach-frames 3 --approach-start 2"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_TRUE(j.contains("approach")) << r.out;
  EXPECT_EQ(j["approach"]["frames"], 3);
  EXPECT_EQ(j["approach"]["goal"], (tmp.path() / "s" / "approach" / "goal.ppm").string());
  data::ApproachOptions a;
  a.out_dir = tmp.path() / "direct";
  a.seed = 3;
  a.split = "test";
  a.start_frame = 2;
  a.goal_frame = 6;  // the last orbit frame (--frames 6)
  a.frames = 3;
  a.image_size = 64;
  a.image_format = "ppm";
  a.video = false;
  data::generate_approach(a);
  EXPECT_EQ(read_file(tmp.path() / "s" / "approach" / "truth.csv"), read_file(tmp.path() / "direct" / "truth.csv"));
  EXPECT_EQ(read_file(tmp.path() / "s" / "approach" / "goal.ppm"), read_file(tmp.path() / "direct" / "goal.ppm"));

  r = test::run_cli(synth_args(tmp.path() / "bad", 3, "--approach-frames -1"));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("--approach-frames -1"), std::string::npos) << r.err;
  r = test::run_cli(synth_args(tmp.path() / "bad", 3, "--approach-frames 3 --approach-goal 60"));
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("goal frame 60"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(tmp.path() / "bad"));
}

}  // namespace
}  // namespace airalign

namespace airalign {
namespace {

// The generated tree read by the PairUAV loader every later command uses (layout vs the loader).
TEST_F(SynthRun, LoaderReadsTheLayoutWithLabelsAndTruthInOrder) {
  auto train = data::load_pair_index(out_.string(), data::Split::Train, {});
  auto test = data::load_pair_index(out_.string(), data::Split::Test, {});
  const size_t n_train = result_.train_pairs, n_test = result_.test_pairs;
  ASSERT_EQ(train.pairs.size(), n_train);
  ASSERT_EQ(test.pairs.size(), n_test);
  for (const auto& p : train.pairs) {
    ASSERT_TRUE(p.has_label);
    auto d = p.offset();
    ASSERT_TRUE(d.has_value()) << p.json_path;
    EXPECT_NEAR(data::heading_distance(p.heading, data::closed_form_heading(*d)), 0.0, 1e-9) << p.json_path;
    EXPECT_DOUBLE_EQ(p.range, data::closed_form_range(*d)) << p.json_path;
    EXPECT_TRUE(fs::exists(train.path(p.image_a))) << p.image_a;
  }
  for (const auto& p : test.pairs) {
    EXPECT_FALSE(p.has_label);
    EXPECT_TRUE(fs::exists(test.path(p.image_b))) << p.image_b;
  }
  // test_truth.txt has one row per test pair, in the loader's official order
  auto truth = eval::read_result_txt(result_.test_truth);
  ASSERT_EQ(truth.size(), n_test);
  auto check = data::check_split(out_.string(), data::Split::Train, {});
  EXPECT_EQ(check.errors(), 0);
  auto check_test = data::check_split(out_.string(), data::Split::Test, {});
  EXPECT_EQ(check_test.errors(), 0);
}

// --image-format ppm: the same scenes as lossless PPM files (what a build without OpenCV writes and reads), named
// .ppm in the layout and the label files; the pixels are the renderer's bytes exactly, and the index and the checks
// read the tree as they read PairUAV's.
TEST_F(SynthRun, PpmFormatWritesTheRenderersPixelsLosslessly) {
  test::TempDir tmp;
  auto o = tiny(tmp.path() / "ppm", 7, 2);
  o.image_format = "ppm";
  auto r = data::generate_synth(o);
  EXPECT_EQ(r.train_pairs, result_.train_pairs);
  EXPECT_EQ(r.test_pairs, result_.test_pairs);
  auto settings = io::read_json_file((tmp.path() / "ppm" / "synth.json").string());
  EXPECT_EQ(settings.dump().find("\"image_format\":\"ppm\"") != std::string::npos, true) << settings.dump();
  EXPECT_EQ(io::read_json_file((out_ / "synth.json").string()).dump().find("image_format"), std::string::npos)
      << "the default format is not recorded: synth.json of PairUAV-format runs is as before";
  auto train = data::load_pair_index((tmp.path() / "ppm").string(), data::Split::Train, {});
  ASSERT_EQ(train.pairs.size(), r.train_pairs);
  for (const auto& p : train.pairs) ASSERT_EQ(fs::path(p.image_a).extension(), ".ppm") << p.image_a;
  auto test = data::load_pair_index((tmp.path() / "ppm").string(), data::Split::Test, {});
  for (const auto& p : test.pairs) ASSERT_EQ(fs::path(p.image_b).extension(), ".ppm") << p.image_b;
  EXPECT_EQ(data::check_split((tmp.path() / "ppm").string(), data::Split::Train, {}).errors(), 0);
  EXPECT_EQ(data::check_split((tmp.path() / "ppm").string(), data::Split::Test, {}).errors(), 0);
  // the PPM holds the rendered bytes; the JPEG of the default run is their lossy version
  auto ppm = io::load_image((tmp.path() / "ppm/train_tour/0839/image-01.ppm").string(), {0, 0});
  auto jpg = io::load_image((out_ / "train_tour/0839/image-01.jpeg").string(), {0, 0});
  ASSERT_EQ(ppm.sizes(), jpg.sizes());
  const double d = (ppm - jpg).abs().mean().item<double>();
  EXPECT_GT(d, 0.0);
  EXPECT_LT(d, 0.02) << "the same render";
}

}  // namespace
}  // namespace airalign
