#include "airalign/data/synth_approach.h"

#include <spdlog/spdlog.h>

#include <cmath>

#include "airalign/common/circular.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/data/synth.h"
#include "airalign/data/synth_render.h"
#include "airalign/data/synth_scene.h"
#include "airalign/io/json.h"
#include "airalign/io/video.h"

namespace airalign::data {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

void ApproachOptions::validate() const {
  if (out_dir.empty()) usage_fail("approach: the output folder must not be empty");
  if (split != "test" && split != "train") usage_fail("approach: split '{}' must be test or train", split);
  if (scene < 0) usage_fail("approach: scene {} must be >= 0", scene);
  for (auto [v, name] : {std::pair{start_frame, "start frame"}, std::pair{goal_frame, "goal frame"}})
    if (v < 1 || v > 54) usage_fail("approach: {} {} must be an orbit frame, 1..54", name, v);
  if (start_frame == goal_frame) usage_fail("approach: the start and goal frames are both {}", goal_frame);
  if (frames < 2 || frames > 100000) usage_fail("approach: {} frames: expected 2..100000", frames);
  // OpenCV's Motion-JPEG writer takes at least 1 frame/s.
  if (!(fps >= 1) || !std::isfinite(fps) || fps > 1000)
    usage_fail("approach: --approach-fps {} must be between 1 and 1000 frames per second", fps);
  if (image_size < 16 || image_size > 8192) usage_fail("approach: image size {} must be 16..8192", image_size);
  if (supersample < 1 || supersample > 8) usage_fail("approach: supersample {} must be 1..8", supersample);
  if (image_format != "pairuav" && image_format != "ppm")
    usage_fail("approach: image format '{}' must be pairuav or ppm", image_format);
}

ApproachResult generate_approach(const ApproachOptions& o) {
  o.validate();
  const bool train = o.split == "train";
  const std::string id = fmt::format("{:04d}", train ? kSynthFirstTrainId + o.scene : o.scene);
  const auto scene = synth_detail::make_scene(o.seed, o.split, o.scene, id);
  const std::array<double, 3> target = {scene.target.x, scene.target.y, scene.target.z};
  const std::string ext = o.image_format == "ppm" ? ".ppm" : ".jpeg";
  const int quality = 92;
  const double s_start = synth_trajectory_step(o.start_frame), s_goal = synth_trajectory_step(o.goal_frame);

  ApproachResult res;
  res.out_dir = o.out_dir;
  res.frames_dir = o.out_dir / "frames";
  res.goal = o.out_dir / ("goal" + ext);
  res.truth_csv = o.out_dir / "truth.csv";
  res.json = o.out_dir / "approach.json";
  fs::create_directories(res.frames_dir);
  // approach.json marks a complete flight: a rerun rewrites everything, so it goes first.
  std::error_code ec;
  fs::remove(res.json, ec);

  const SynthFrame goal = synth_frame_camera(o.goal_frame, o.image_size, target);
  synth_detail::save_synth_image(res.goal.string(), synth_detail::render(scene, goal.camera, o.supersample),
                                 o.image_size, o.image_size, quality);
  std::unique_ptr<io::VideoWriter> video;
  if (o.video && io::video_available()) {
    res.video = o.out_dir / "approach.avi";
    video = std::make_unique<io::VideoWriter>(res.video.string(), o.image_size, o.image_size, o.fps);
  } else if (o.video) {
    spdlog::warn("approach: no video written: this build has no OpenCV video I/O (the frames are in {})",
                 res.frames_dir.string());
  }
  std::string csv = "frame,timestamp_s,step,azimuth_deg,distance_m,heading,range\n";
  ordered_json frames_json = ordered_json::array();
  const int width = std::max(4, static_cast<int>(std::to_string(o.frames).size()));
  for (int i = 0; i < o.frames; ++i) {
    ApproachFrame f;
    f.index = i;
    f.timestamp = i / o.fps;
    f.step = s_start + (s_goal - s_start) * i / (o.frames - 1);
    const SynthFrame cam = synth_step_camera(f.step, o.image_size, target);
    f.azimuth_deg = cam.azimuth_deg;
    f.distance = cam.distance;
    const double d = s_goal - f.step;
    f.heading = angles::wrap_heading(kSynthAzimuthStepDeg * d);
    f.range = -kSynthRhoStep * d;
    f.file = fmt::format("frames/frame-{:0{}d}{}", i + 1, width, ext);
    const auto rgb = synth_detail::render(scene, cam.camera, o.supersample);
    synth_detail::save_synth_image((o.out_dir / f.file).string(), rgb, o.image_size, o.image_size, quality);
    if (video) video->write_rgb(rgb);
    csv += fmt::format("{},{:.6f},{:.9g},{:.9g},{:.9g},{:.17g},{:.17g}\n", i, f.timestamp, f.step, f.azimuth_deg,
                       f.distance, f.heading, f.range);
    frames_json.push_back({{"frame", i},
                           {"timestamp_s", f.timestamp},
                           {"step", f.step},
                           {"azimuth_deg", f.azimuth_deg},
                           {"distance_m", f.distance},
                           {"heading", f.heading},
                           {"range", f.range},
                           {"file", f.file}});
    res.frames.push_back(f);
  }
  if (video) video->close();
  write_file_atomic(res.truth_csv, csv);
  ordered_json j = {{"format", "airalign-synth-approach"},
                    {"format_version", 1},
                    {"complete", true},
                    {"seed", o.seed},
                    {"split", o.split},
                    {"scene", o.scene},
                    {"scene_id", id},
                    {"start_frame", o.start_frame},
                    {"goal_frame", o.goal_frame},
                    {"frames", o.frames},
                    {"fps", o.fps},
                    {"image_size", o.image_size},
                    {"supersample", o.supersample},
                    {"goal", res.goal.filename().string()},
                    {"video", res.video.empty() ? ordered_json(nullptr) : ordered_json("approach.avi")},
                    {"truth", "truth.csv"},
                    {"truth_rule", "frame -> goal: heading = wrap(4 (s_goal - s)), range = -0.5 (s_goal - s)"},
                    {"flight", frames_json}};
  write_file_atomic(res.json, j.dump(2) + "\n");
  spdlog::info("approach: {} frames of scene {} {} from orbit frame {} to {}{} -> {}", o.frames, o.split, id,
               o.start_frame, o.goal_frame, res.video.empty() ? "" : " (and approach.avi)", o.out_dir.string());
  return res;
}

}  // namespace airalign::data
