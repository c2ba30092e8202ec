// A synthetic approach flight (docs/synth.md, "Approach flights"): the drone flies along the spiral of one `synth` scene from a start
// frame's pose to a goal frame's pose, continuously (real trajectory steps between the orbit's frames), and the
// flight is written as frames, a video and per-frame truth, for `airalign follow` to align against the goal image.
//
// Frame i of n (0-based) sits at trajectory step s_i = s_start + (s_goal − s_start) i / (n − 1), so frame n − 1 is
// the goal pose itself. Its truth is the label of the pair (frame i → goal), by the labels' own rule (docs/synth.md):
//   heading = wrap(4 (s_goal − s_i)) into (−180, 180],  range = −0.5 (s_goal − s_i) metres.
//
// DIR layout:
//   goal<ext>                 the goal image (the scene's orbit frame `goal_frame`, as `synth` renders it)
//   frames/frame-0001<ext>    the flight, one image per frame (what `follow DIR/frames` reads in any build)
//   approach.avi              the same frames as a Motion-JPEG video at `fps` (builds with OpenCV's video I/O)
//   truth.csv                 frame,timestamp_s,step,azimuth_deg,distance_m,heading,range
//   approach.json             settings, scene, cameras and files; written last ("complete": true)
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace airalign::data {

struct ApproachOptions {
  std::filesystem::path out_dir;
  uint64_t seed = 1;            // the `synth` seed: the scene is the one `synth --seed` renders
  std::string split = "test";  // which scene: "test" (group 0000, ...) or "train" (building 0839, ...)
  int scene = 0;                // its index within the split
  int start_frame = 1;          // orbit frame numbers (1..54) of the start and goal poses
  int goal_frame = 14;
  int frames = 40;              // flight frames from start to goal, both included (>= 2)
  double fps = 10;              // frame rate of the video and of the timestamps
  int image_size = 256;
  int supersample = 2;
  std::string image_format = "pairuav";  // "pairuav": .jpeg frames and goal; "ppm": lossless .ppm (every build)
  bool video = true;            // also approach.avi, where the build has OpenCV's video I/O

  void validate() const;  // UsageError naming the option
};

struct ApproachFrame {
  int index = 0;  // 0-based
  double timestamp = 0, step = 0, azimuth_deg = 0, distance = 0;
  double heading = 0, range = 0;  // truth: this frame -> the goal
  std::string file;               // relative to out_dir
};

struct ApproachResult {
  std::filesystem::path out_dir, goal, frames_dir, video, truth_csv, json;  // video empty when none was written
  std::vector<ApproachFrame> frames;
};

ApproachResult generate_approach(const ApproachOptions& options);

}  // namespace airalign::data
