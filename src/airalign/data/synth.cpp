// `airalign synth`: the layout written under out_dir (docs/pairuav.md §2):
//   train_tour/<bid>/image-XX.jpeg         F images per train scene, bid = 0839, 0840, ...
//   train/<bid>/<fa>_<fb>.json             all F^2 ordered pairs, self-pairs included, with heading_num, range_num
//   test_tour/<id12>.webp                  F images per test scene, masked names (12 random [a-z0-9], unique)
//   test/<group>/<NNNN>.json               F^2 pairs per test scene (group 0000, 0001, ...), image_a/image_b only,
//                                          in a seeded shuffle of the pair order
//   test_truth.txt                         "heading range" (%.6f %.6f) per test JSON, in the official order
//   (docs/pairuav.md §5) synth.json                             settings, camera model, per-scene parameters, every
//   frame's camera and
//                                          file (test frames: which masked name is which scene/frame)
#include "airalign/data/synth.h"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <exception>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "airalign/common/circular.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/parallel.h"
#include "airalign/common/progress.h"
#include "airalign/data/labels.h"
#include "airalign/data/synth_render.h"
#include "airalign/io/image.h"
#include "airalign/io/json.h"

namespace airalign::data {

using synth_detail::Scene;
using ojson = nlohmann::ordered_json;

int synth_trajectory_step(int frame) {
  return static_cast<int>(trajectory_step(frame));
}

// The labels come from the one closed form of data/labels.h; the renderer's cameras realise it (tests check that
// labels derived from the cameras equal these).
SynthLabel synth_closed_form(int frame_a, int frame_b) {
  const int64_t D = frame_offset(frame_a, frame_b);
  return {closed_form_heading(D), closed_form_range(D)};
}

std::string synth_frame_stem(int frame, int frames) {
  int width = std::max(2, static_cast<int>(std::to_string(frames).size()));
  return fmt::format("image-{:0{}d}", frame, width);
}

SynthFrame synth_frame_camera(int frame, int image_size, const std::array<double, 3>& target) {
  const int step = synth_trajectory_step(frame);
  SynthFrame f = synth_step_camera(step, image_size, target);
  f.frame = frame;
  f.step = step;
  return f;
}

SynthFrame synth_step_camera(double step, int image_size, const std::array<double, 3>& target) {
  SynthFrame f;
  f.azimuth_deg = kSynthAzimuth0Deg + kSynthAzimuthStepDeg * step;
  f.distance = kSynthRho0 - kSynthRhoStep * step;
  const double az = f.azimuth_deg * M_PI / 180.0, el = kSynthElevationDeg * M_PI / 180.0;
  const double C[3] = {target[0] + f.distance * std::cos(el) * std::cos(az),
                       target[1] + f.distance * std::cos(el) * std::sin(az), target[2] + f.distance * std::sin(el)};
  // OpenCV camera axes: z forward (to the target), x right, y down; no roll (x stays horizontal).
  double fw[3] = {target[0] - C[0], target[1] - C[1], target[2] - C[2]};
  double n = std::sqrt(fw[0] * fw[0] + fw[1] * fw[1] + fw[2] * fw[2]);
  for (double& v : fw) v /= n;
  double rt[3] = {fw[1], -fw[0], 0.0};  // forward x up(0,0,1)
  n = std::sqrt(rt[0] * rt[0] + rt[1] * rt[1]);
  rt[0] /= n, rt[1] /= n;
  const double dn[3] = {fw[1] * rt[2] - fw[2] * rt[1], fw[2] * rt[0] - fw[0] * rt[2], fw[0] * rt[1] - fw[1] * rt[0]};
  auto& M = f.camera.cam_to_world;
  M = {rt[0], dn[0], fw[0], C[0], rt[1], dn[1], fw[1], C[1], rt[2], dn[2], fw[2], C[2], 0, 0, 0, 1};
  const double focal = (image_size / 2.0) / std::tan(kSynthFovDeg * M_PI / 360.0);
  f.camera.K = {focal, 0, image_size / 2.0, 0, focal, image_size / 2.0, 0, 0, 1};
  f.camera.width = f.camera.height = image_size;
  return f;
}

void SynthOptions::validate() const {
  const SynthOptions& o = *this;
  if (o.out_dir.empty()) usage_fail("synth: --out is required");
  if (o.frames < 2) usage_fail("synth: --frames {}: need at least 2 frames per scene", o.frames);
  // The spiral's last frame bounds |range_num| (docs/pairuav.md §3.2: ranges lie in [-132, 132]); nothing is clamped.
  const double max_range = kSynthRhoStep * synth_trajectory_step(o.frames);
  if (max_range > kSynthMaxAbsRange)
    usage_fail(
        "synth: --frames {}: the spiral would give |range_num| up to {} m, beyond PairUAV's +-{} m; use at most "
        "54 frames",
        o.frames, max_range, kSynthMaxAbsRange);
  const double rho_last = kSynthRho0 - max_range;
  if (rho_last < kSynthMinRho)
    usage_fail("synth: --frames {}: the last frame would be {} m from the building (minimum {} m)", o.frames, rho_last,
               kSynthMinRho);
  if (o.train_scenes < 0) usage_fail("synth: --train-scenes {}: must be >= 0", o.train_scenes);
  if (o.test_scenes < 0) usage_fail("synth: --test-scenes {}: must be >= 0", o.test_scenes);
  if (o.train_scenes + o.test_scenes < 1) usage_fail("synth: need at least one train or test scene");
  if (o.train_scenes > 10000 - kSynthFirstTrainId)
    usage_fail("synth: --train-scenes {}: at most {} (building ids are 4 digits from {:04d})", o.train_scenes,
               10000 - kSynthFirstTrainId, kSynthFirstTrainId);
  if (o.test_scenes > 10000) usage_fail("synth: --test-scenes {}: at most 10000 (4-digit groups)", o.test_scenes);
  if (o.image_size < 16 || o.image_size > 4096)
    usage_fail("synth: --image-size {}: must be between 16 and 4096 pixels", o.image_size);
  if (o.supersample < 1 || o.supersample > 8) usage_fail("synth: supersample {}: must be 1..8", o.supersample);
  if (o.jpeg_quality < 1 || o.jpeg_quality > 100 || o.webp_quality < 1 || o.webp_quality > 100)
    usage_fail("synth: image quality must be 1..100 (jpeg {}, webp {})", o.jpeg_quality, o.webp_quality);
  if (o.image_format != "pairuav" && o.image_format != "ppm")
    usage_fail("synth: --image-format \"{}\": use pairuav (.jpeg train, .webp test images) or ppm", o.image_format);
  if (o.threads < 0 || o.threads > 4096) usage_fail("synth: --threads {}: must be 0 (all cores) .. 4096", o.threads);
}

namespace {

ojson settings_json(const SynthOptions& o) {
  ojson j = {{"version", kSynthVersion},
             {"seed", o.seed},
             {"train_scenes", o.train_scenes},
             {"test_scenes", o.test_scenes},
             {"frames", o.frames},
             {"image_size", o.image_size},
             {"supersample", o.supersample},
             {"jpeg_quality", o.jpeg_quality},
             {"webp_quality", o.webp_quality}};
  if (o.image_format != "pairuav") j["image_format"] = o.image_format;  // (absent: PairUAV's, as before)
  return j;
}

std::string train_extension(const SynthOptions& o) {
  return o.image_format == "ppm" ? ".ppm" : ".jpeg";
}
std::string test_extension(const SynthOptions& o) {
  return o.image_format == "ppm" ? ".ppm" : ".webp";
}

bool is_temp_name(const std::string& name) {
  return !name.empty() && name[0] == '.' && name.find(".tmp.") != std::string::npos;
}

// The folder must be new, empty, or a previous synth output with the same settings (rewritten identically).
// Leftover temp files of an interrupted earlier run are removed so that the result equals a fresh run.
void prepare_out_dir(const SynthOptions& o) {
  const fs::path& dir = o.out_dir;
  std::error_code ec;
  auto st = fs::status(dir, ec);
  if (fs::exists(st)) {
    if (!fs::is_directory(st)) fail("{}: --out exists and is not a folder", dir.string());
    bool empty = fs::is_empty(dir, ec);
    if (ec) fail("{}: cannot list --out: {}", dir.string(), ec.message());
    if (!empty) {
      const fs::path meta = dir / "synth.json";
      if (!fs::exists(meta))
        fail(
            "{}: --out is not empty and holds no synth.json: refusing to write a synthetic data set over other files "
            "(use a new or empty folder)",
            dir.string());
      io::json prev = io::read_json_file(meta.string());
      const ojson want = settings_json(o);
      if (!prev.is_object() || prev.value("format", "") != "airalign-synth" || !prev.contains("settings") ||
          !prev["settings"].is_object())
        fail("{}: not a synth.json written by airalign synth: refusing to overwrite {}", meta.string(), dir.string());
      std::string diffs;
      for (const auto& [k, v] : want.items()) {
        const auto& p = prev["settings"];
        if (!p.contains(k) || io::json(v) != p[k])
          diffs += fmt::format("{}{} {} (have {})", diffs.empty() ? "" : ", ", k, v.dump(),
                               p.contains(k) ? p[k].dump() : "none");
      }
      if (!diffs.empty())
        fail("{}: --out holds a synth data set made with other settings ({}); use a new or empty folder", dir.string(),
             diffs);
      spdlog::info("synth: {} holds a previous run with the same settings: rewriting it", dir.string());
      for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator();
           it.increment(ec)) {
        if (it->is_regular_file() && is_temp_name(it->path().filename().string())) fs::remove(it->path(), ec);
      }
    }
  } else {
    fs::create_directories(dir, ec);
    if (ec) fail("{}: cannot create --out: {}", dir.string(), ec.message());
  }
  // Fail now, not after rendering, when the folder is not writable.
  const fs::path probe = temp_path_for(dir / "write-probe");
  {
    std::ofstream out(probe, std::ios::binary);
    if (!out) fail("{}: --out is not writable: {}", dir.string(), std::strerror(errno));
  }
  fs::remove(probe, ec);
}

void make_dir(const fs::path& p) {
  std::error_code ec;
  fs::create_directories(p, ec);
  if (ec) fail("{}: cannot create folder: {}", p.string(), ec.message());
}

// Label files are written atomically (temp + rename, so no reader ever sees a partial file) but without one fsync
// each: 2 x 54^2 x scenes fsyncs cost minutes (~4 ms each here). Durability comes from one syncfs() at the end,
// before synth.json is marked complete.
void write_small_file(const fs::path& path, std::string_view bytes) {
  const fs::path tmp = temp_path_for(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) fail("{}: cannot create temp file: {}", path.string(), std::strerror(errno));
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) {
      std::error_code ec;
      fs::remove(tmp, ec);
      fail("{}: write failed (disk full?)", path.string());
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    std::error_code ec2;
    fs::remove(tmp, ec2);
    fail("{}: cannot move temp file into place: {}", path.string(), ec.message());
  }
}

void sync_tree(const fs::path& dir) {
  int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) fail("{}: cannot open to sync: {}", dir.string(), std::strerror(errno));
  int rc = ::syncfs(fd);
  int err = errno;
  ::close(fd);
  if (rc != 0) fail("{}: syncfs failed: {}", dir.string(), std::strerror(err));
}

ojson camera_json(const SynthCamera& c) {
  ojson m = ojson::array(), k = ojson::array();
  for (int r = 0; r < 4; ++r)
    m.push_back(
        {c.cam_to_world[r * 4], c.cam_to_world[r * 4 + 1], c.cam_to_world[r * 4 + 2], c.cam_to_world[r * 4 + 3]});
  for (int r = 0; r < 3; ++r) k.push_back({c.K[r * 3], c.K[r * 3 + 1], c.K[r * 3 + 2]});
  return {{"cam_to_world", m}, {"K", k}, {"width", c.width}, {"height", c.height}};
}

// 12 lowercase alphanumerics, like the masked test ids (docs/pairuav.md §2).
std::string masked_name(uint64_t& state) {
  static const char kAlphabet[] = "abcdefghijklmnopqrstuvwxyz0123456789";
  std::string s(12, 'a');
  for (char& c : s) {
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    c = kAlphabet[z % 36];
  }
  return s;
}

uint64_t stream_seed(uint64_t seed, uint64_t tag) {
  uint64_t z = seed * 0x9E3779B97F4A7C15ull + tag * 0xD1B54A32D192ED03ull + 0x2545F4914F6CDD1Dull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::array<double, 3> arr(const synth_detail::Vec3& v) {
  return {v.x, v.y, v.z};
}

using TestOrder = std::vector<std::vector<std::pair<int, int>>>;  // per test scene, its (frame a, frame b) rows

// Scenes, cameras and file names (cheap; everything the workers need is decided here, in a fixed order).
std::vector<Scene> plan_scenes(const SynthOptions& o, SynthResult& res) {
  const int F = o.frames;
  std::vector<Scene> scenes;
  uint64_t name_state = stream_seed(o.seed, 1);
  std::set<std::string> used_names;
  for (int split = 0; split < 2; ++split) {
    const bool train = split == 0;
    const int count = train ? o.train_scenes : o.test_scenes;
    for (int i = 0; i < count; ++i) {
      const std::string id = train ? fmt::format("{:04d}", kSynthFirstTrainId + i) : fmt::format("{:04d}", i);
      scenes.push_back(synth_detail::make_scene(o.seed, train ? "train" : "test", i, id));
      SynthSceneInfo info;
      info.split = train ? "train" : "test";
      info.id = id;
      info.index = i;
      info.target = arr(scenes.back().target);
      for (int f = 1; f <= F; ++f) {
        SynthFrame fr = synth_frame_camera(f, o.image_size, info.target);
        if (train) {
          fr.file = fmt::format("train_tour/{}/{}{}", id, synth_frame_stem(f, F), train_extension(o));
        } else {
          std::string name;
          do name = masked_name(name_state);
          while (!used_names.insert(name).second);
          fr.file = fmt::format("test_tour/{}{}", name, test_extension(o));
        }
        info.frames.push_back(fr);
      }
      res.scenes.push_back(std::move(info));
    }
  }
  return scenes;
}

// Test pair order inside each group: a seeded shuffle, so that file order is not the frame order.
TestOrder test_pair_order(const SynthOptions& o, const SynthResult& res) {
  const int F = o.frames;
  std::vector<std::vector<std::pair<int, int>>> test_order;
  for (const auto& sc : res.scenes) {
    if (sc.split != "test") continue;
    std::vector<std::pair<int, int>> pairs;
    for (int a = 1; a <= F; ++a)
      for (int b = 1; b <= F; ++b) pairs.emplace_back(a, b);
    uint64_t st = stream_seed(o.seed, 1000 + static_cast<uint64_t>(sc.index));
    for (size_t k = pairs.size() - 1; k > 0; --k) {
      uint64_t z = (st += 0x9E3779B97F4A7C15ull);
      z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
      z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
      z ^= z >> 31;
      std::swap(pairs[k], pairs[static_cast<size_t>(z % (k + 1))]);
    }
    test_order.push_back(std::move(pairs));
  }

  return test_order;
}

// Each scene's slot in the test order (0 for train scenes).
std::vector<size_t> test_slots(const SynthResult& res) {
  std::vector<size_t> test_slot(res.scenes.size(), 0);
  for (size_t s = 0, k = 0; s < res.scenes.size(); ++s)
    if (res.scenes[s].split == "test") test_slot[s] = k++;
  return test_slot;
}

// synth.json's content, marked incomplete.
ojson synth_metadata(const SynthOptions& o, const SynthResult& res, const std::vector<Scene>& scenes) {
  ojson meta;
  meta["format"] = "airalign-synth";
  meta["complete"] = false;
  meta["settings"] = settings_json(o);
  meta["camera_model"] = {
      {"world", "x east, y north, z up, metres; the building centre (target) is at (0, 0, target_z)"},
      {"camera", "OpenCV axes (x right, y down, z forward); cam_to_world maps camera to world coordinates"},
      {"pixel_centres", "pixel (row i, column j) is centred at (u, v) = (j + 0.5, i + 0.5)"},
      {"step", "s(1) = 0, s(f) = 4 + 5 (f - 2)"},
      {"azimuth_deg", "azimuth0_deg + 4 s(f), counter-clockwise from east, camera seen from the target"},
      {"distance_m", "rho0 - 0.5 s(f), slant distance camera-target"},
      {"labels", "heading_num = wrap(azimuth_b - azimuth_a) into (-180, 180], range_num = distance_b - distance_a"},
      {"fov_deg", kSynthFovDeg},
      {"rho0", kSynthRho0},
      {"rho_step", kSynthRhoStep},
      {"azimuth0_deg", kSynthAzimuth0Deg},
      {"azimuth_step_deg", kSynthAzimuthStepDeg},
      {"elevation_deg", kSynthElevationDeg}};
  meta["orientation_cues"] = {"sun at compass bearing 135 deg (south-east), 55 deg elevation, in every scene",
                              "a north-south road east of the building; an east-west road south of it ending there",
                              "entrance with a red canopy and a paved path on the main block's south side",
                              "terracotta bands at each floor slab on south-facing walls"};
  ojson scenes_json = ojson::array();
  for (size_t s = 0; s < res.scenes.size(); ++s) {
    const auto& sc = res.scenes[s];
    ojson frames = ojson::array();
    for (const auto& fr : sc.frames) {
      ojson j = {{"frame", fr.frame},
                 {"step", fr.step},
                 {"file", fr.file},
                 {"azimuth_deg", fr.azimuth_deg},
                 {"distance", fr.distance}};
      j.update(camera_json(fr.camera));
      frames.push_back(j);
    }
    ojson sj = {{"split", sc.split},          {"id", sc.id},     {"index", sc.index}, {"target", sc.target},
                {"params", scenes[s].params}, {"frames", frames}};
    scenes_json.push_back(sj);
  }
  meta["scenes"] = scenes_json;
  return meta;
}

void make_folders(const SynthOptions& o, const SynthResult& res) {
  const fs::path& out = o.out_dir;
  for (const auto& sc : res.scenes) {
    if (sc.split == "train") {
      make_dir(out / "train_tour" / sc.id);
      make_dir(out / "train" / sc.id);
    } else {
      make_dir(out / "test" / sc.id);
    }
  }
  if (o.test_scenes > 0) make_dir(out / "test_tour");
}

// Every image, then the label files per scene and first frame, on the worker pool; any thread count gives the same
// bytes. Returns the seconds it took.
double render_all(const SynthOptions& o, const SynthResult& res, const std::vector<Scene>& scenes,
                  const TestOrder& test_order, const std::vector<size_t>& test_slot) {
  const fs::path& out = o.out_dir;
  const int F = o.frames;
  struct Job {
    int scene, frame;  // frame >= 1: image of that frame; frame < 0: label files of row -frame
  };
  std::vector<Job> jobs;
  for (size_t s = 0; s < res.scenes.size(); ++s)
    for (int f = 1; f <= F; ++f) jobs.push_back({static_cast<int>(s), f});
  for (size_t s = 0; s < res.scenes.size(); ++s)
    for (int f = 1; f <= F; ++f) jobs.push_back({static_cast<int>(s), -f});
  const int n_images = static_cast<int>(res.scenes.size()) * F;

  auto run_job = [&](const Job& job) {
    const auto& sc = res.scenes[static_cast<size_t>(job.scene)];
    const bool train = sc.split == "train";
    if (job.frame > 0) {
      const SynthFrame& fr = sc.frames[static_cast<size_t>(job.frame - 1)];
      auto rgb = synth_detail::render(scenes[static_cast<size_t>(job.scene)], fr.camera, o.supersample);
      synth_detail::save_synth_image((out / fr.file).string(), rgb, fr.camera.width, fr.camera.height,
                                     train ? o.jpeg_quality : o.webp_quality);
      return;
    }
    const int row = -job.frame;
    const int width = std::max(2, static_cast<int>(std::to_string(F).size()));  // as in synth_frame_stem
    auto base = [](const std::string& file) { return file.substr(file.find('/') + 1); };
    if (train) {
      const int fa = row;
      for (int fb = 1; fb <= F; ++fb) {
        const SynthLabel l = synth_closed_form(fa, fb);
        ojson j = {{"image_a", sc.id + "/" + synth_frame_stem(fa, F) + train_extension(o)},
                   {"image_b", sc.id + "/" + synth_frame_stem(fb, F) + train_extension(o)},
                   {"heading_num", l.heading_num},
                   {"range_num", l.range_num}};
        const std::string name = fmt::format("{:0{}d}_{:0{}d}.json", fa, width, fb, width);
        write_small_file(out / "train" / sc.id / name, j.dump() + "\n");
      }
    } else {
      const auto& order = test_order[test_slot[static_cast<size_t>(job.scene)]];
      for (int k = (row - 1) * F; k < row * F; ++k) {
        const auto [fa, fb] = order[static_cast<size_t>(k)];
        ojson j = {{"image_a", base(sc.frames[static_cast<size_t>(fa - 1)].file)},
                   {"image_b", base(sc.frames[static_cast<size_t>(fb - 1)].file)}};
        write_small_file(out / "test" / sc.id / fmt::format("{:04d}.json", k), j.dump() + "\n");
      }
    }
  };

  const int threads = pool_threads(o.threads, jobs.size());
  spdlog::info("synth: {} train + {} test scenes x {} frames at {} px ({}x{} samples), FOV {} deg, {} threads -> {}",
               o.train_scenes, o.test_scenes, F, o.image_size, o.supersample, o.supersample, kSynthFovDeg, threads,
               out.string());
  const auto tr = std::chrono::steady_clock::now();
  // Progress counts images (a job with frame 0 writes a scene's labels, no image), advanced on this thread.
  std::atomic<int64_t> images_done{0};
  auto render = [&](size_t i) {
    run_job(jobs[i]);
    if (jobs[i].frame > 0) images_done.fetch_add(1);
  };
  if (o.progress) {
    Progress progress("synth", n_images, "images");
    int64_t shown = 0;
    parallel_for(jobs.size(), threads, render, [&](size_t) {
      const int64_t d = images_done.load();
      if (d > shown) progress.advance(d - shown);  // a progress hook may throw to stop the job (common/progress.h)
      shown = d;
    });
    progress.finish();
  } else {
    parallel_for(jobs.size(), threads, render);
  }
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - tr).count();
}

// The truth of the test split in the official row order (docs/pairuav.md §5): groups ascending, files ascending.
void write_test_truth(const SynthResult& res, const TestOrder& test_order, const std::vector<size_t>& test_slot) {
  AtomicFile tf(res.test_truth);
  for (size_t s = 0; s < res.scenes.size(); ++s) {
    if (res.scenes[s].split != "test") continue;
    for (const auto& [fa, fb] : test_order[test_slot[s]]) {
      const SynthLabel l = synth_closed_form(fa, fb);
      tf.stream() << fmt::format("{:.6f} {:.6f}\n", l.heading_num, l.range_num);
    }
  }
  tf.commit();
}

}  // namespace

SynthResult generate_synth(const SynthOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  o.validate();
  if (o.image_format == "pairuav" && !io::image_support_built())
    fail(
        "{}: airalign synth writes PairUAV's JPEG and WebP images through OpenCV, and this airalign was built "
        "without it; rebuild with -DAIRALIGN_WITH_OPENCV=ON, or write PPM images (--image-format ppm)",
        o.out_dir.string());
  prepare_out_dir(o);
  const fs::path& out = o.out_dir;
  const int F = o.frames;

  SynthResult res;
  res.out_dir = out;
  res.synth_json = out / "synth.json";
  res.test_truth = out / "test_truth.txt";
  const std::vector<Scene> scenes = plan_scenes(o, res);
  const TestOrder test_order = test_pair_order(o, res);
  const std::vector<size_t> test_slot = test_slots(res);

  // synth.json, first marked incomplete: a crash leaves a folder that a rerun with the same settings accepts.
  ojson meta = synth_metadata(o, res, scenes);
  write_file_atomic(res.synth_json, meta.dump(1) + "\n");
  make_folders(o, res);
  res.render_seconds = render_all(o, res, scenes, test_order, test_slot);
  write_test_truth(res, test_order, test_slot);

  sync_tree(out);
  meta["complete"] = true;
  write_file_atomic(res.synth_json, meta.dump(1) + "\n");

  const int n_images = static_cast<int>(res.scenes.size()) * F;
  res.images = n_images;
  res.train_pairs = static_cast<int64_t>(o.train_scenes) * F * F;
  res.test_pairs = static_cast<int64_t>(o.test_scenes) * F * F;
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  res.images_per_second = res.render_seconds > 0 ? n_images / res.render_seconds : 0;
  spdlog::info("synth: {} images, {} train + {} test pairs in {:.1f}s ({:.1f} images/s)", res.images, res.train_pairs,
               res.test_pairs, res.seconds, res.images_per_second);
  return res;
}

}  // namespace airalign::data
