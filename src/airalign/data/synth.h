// Synthetic PairUAV-style orbit scenes: procedural buildings rendered on the CPU by our own ray
// caster, written in the PairUAV layout (docs/pairuav.md §2) with labels from the frame-number closed form (§3.2) that
// the rendered cameras reproduce exactly, and the test split's truth in the official row order (§5).
//
// Camera model, shared by every scene (so that labels depend only on the frame pair, docs/pairuav.md §3.2):
//   world x = east, y = north, z = up (metres); the building centre (target) is at (0, 0, z_target);
//   trajectory step s(f): s(1) = 0, s(f) = 4 + 5 (f - 2);
//   azimuth  phi(f) = kSynthAzimuth0Deg + 4 s(f)  (degrees, counter-clockwise from east, seen from above);
//   slant distance rho(f) = 256 - 0.5 s(f); elevation 45 deg; the camera looks at the target, no roll.
//   heading_num = wrap(phi_b - phi_a) into (-180, 180], range_num = rho_b - rho_a (= wrap(4 D), -0.5 D).
// Cameras are OpenCV-style (x right, y down, z forward); pixel (row i, column j) has its centre at
// (u, v) = (j + 0.5, i + 0.5); K = [[f, 0, W/2], [0, f, H/2], [0, 0, 1]], f = (W/2) / tan(fov/2).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace airalign::data {

inline constexpr double kSynthRho0 = 256.0;          // slant distance of frame 1 (m), docs/pairuav.md §3.2
inline constexpr double kSynthRhoStep = 0.5;         // m per trajectory step
inline constexpr double kSynthAzimuthStepDeg = 4.0;  // degrees per trajectory step
inline constexpr double kSynthElevationDeg = 45.0;
// Frame 1 looks north from the south side of the building, in every scene (scene-independent viewpoint).
inline constexpr double kSynthAzimuth0Deg = -90.0;
// Square field of view: a 50 m wide building spans ~75 % of the frame width at rho = 124 m (frame 54) and ~37 %
// at rho = 256 m (frame 1), so it stays whole and prominent over the descent; the grounds fill the rest.
inline constexpr double kSynthFovDeg = 30.0;
inline constexpr double kSynthMaxAbsRange = 132.0;  // PairUAV's range bound (docs/pairuav.md §3.2, t_min/t_max)
inline constexpr double kSynthMinRho = 64.0;        // closest slant distance we accept (keeps the building in view)
inline constexpr int kSynthFirstTrainId = 839;      // train building ids start at 0839 like University-1652
inline constexpr int kSynthVersion = 1;             // bump when the renderer or the layout changes

struct SynthOptions {
  std::filesystem::path out_dir;
  int train_scenes = 8;
  int test_scenes = 2;
  int frames = 54;
  int image_size = 512;
  uint64_t seed = 1;
  int threads = 0;      // 0: the pool's default (common/parallel.h); the output does not depend on it
  int supersample = 2;  // samples per pixel along each axis (2 = 2x2 anti-aliasing)
  int jpeg_quality = 92;
  int webp_quality = 90;
  // "pairuav": train images .jpeg and test images .webp, as PairUAV has them (needs OpenCV). "ppm": lossless binary
  // PPM for both, named .ppm (every build reads and writes it: the image source of builds without OpenCV).
  std::string image_format = "pairuav";
  bool progress = true;  // progress bar / log lines on stderr

  // Throws airalign::UsageError naming the option when a value is out of range (frames < 2, a spiral whose range
  // would exceed +-132 m, image size < 16, ...).
  void validate() const;
};

struct SynthCamera {
  std::array<double, 16> cam_to_world{};  // row-major 4x4
  std::array<double, 9> K{};              // row-major 3x3, pixels
  int width = 0, height = 0;
  std::array<double, 3> position() const { return {cam_to_world[3], cam_to_world[7], cam_to_world[11]}; }
};

struct SynthFrame {
  int frame = 0;  // 1-based
  int step = 0;   // trajectory step s(frame)
  double azimuth_deg = 0, distance = 0;
  SynthCamera camera;
  std::string file;  // relative to out_dir, e.g. "train_tour/0839/image-01.jpeg" or "test_tour/k3f9a0c1b2d4.webp"
};

struct SynthSceneInfo {
  std::string split;  // "train" or "test"
  std::string id;     // train: building id ("0839"); test: group folder ("0000")
  int index = 0;      // 0-based within its split
  std::array<double, 3> target{};
  std::vector<SynthFrame> frames;
};

struct SynthResult {
  std::filesystem::path out_dir, synth_json, test_truth;
  std::vector<SynthSceneInfo> scenes;  // train scenes first, then test scenes
  int64_t images = 0, train_pairs = 0, test_pairs = 0;
  double seconds = 0, render_seconds = 0;
  double images_per_second = 0;  // rendering + encoding, over the whole run
};

// Renders and writes the whole data set under o.out_dir (see the .cpp for the layout). The folder must be new,
// empty, or a previous synth output with the same settings (then it is rewritten, byte-identically). Same seed and
// settings give byte-identical files, whatever the thread count.
SynthResult generate_synth(const SynthOptions& o);

// The closed form (docs/pairuav.md §3.2).
int synth_trajectory_step(int frame);
struct SynthLabel {
  double heading_num = 0, range_num = 0;
};
SynthLabel synth_closed_form(int frame_a, int frame_b);

// The camera of a frame (1-based) for a square image of `image_size` pixels, looking at `target`.
SynthFrame synth_frame_camera(int frame, int image_size, const std::array<double, 3>& target);
// The same spiral at any real trajectory step (an approach flight between frames): azimuth
// kSynthAzimuth0Deg + 4 step, distance 256 − 0.5 step. `frame` and `step` of the result are 0.
SynthFrame synth_step_camera(double step, int image_size, const std::array<double, 3>& target);

// "image-07" style stem for frame f of a run with `frames` frames (two digits while frames <= 99).
std::string synth_frame_stem(int frame, int frames);

}  // namespace airalign::data
