// airalign synth: synthetic PairUAV-style orbit scenes in the PairUAV layout (see data/synth.h). The flags bind to
// the controller in pipeline/synth.h.
#include <spdlog/spdlog.h>

#include <iostream>
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/pipeline/synth.h"

namespace airalign::cli {

void setup_synth(CLI::App& app) {
  auto* c = app.add_subcommand(
      "synth",
      "Render synthetic PairUAV-style scenes (a drone spiralling around a procedural building) with train labels, "
      "masked test pairs and the test truth");
  auto run = std::make_shared<pipeline::SynthRunOptions>();
  auto* o = &run->scenes;
  auto out = std::make_shared<std::string>();
  c->add_option("--out", *out, "output folder (new, empty, or a previous synth run with the same settings)")
      ->required();
  c->add_option("--train-scenes", o->train_scenes, "train scenes (buildings 0839, 0840, ...)")->capture_default_str();
  c->add_option("--test-scenes", o->test_scenes, "test scenes (groups 0000, 0001, ...)")->capture_default_str();
  c->add_option("--frames", o->frames, "frames per scene, 2..54 (image-01 ... image-F)")->capture_default_str();
  c->add_option("--image-size", o->image_size, "square image size in pixels (>= 16)")->capture_default_str();
  add_seed_flag(c, o->seed, "random seed (same seed and settings: byte-identical output)");
  add_threads_flag(c, o->threads);
  c->add_option("--supersample", o->supersample, "anti-aliasing samples per pixel along each axis")
      ->capture_default_str();
  c->add_option("--image-format", o->image_format,
                "pairuav (.jpeg train and .webp test images, as PairUAV) or ppm (lossless, read by every build)")
      ->capture_default_str();
  auto* ap = &run->approach;
  c->add_option("--approach-frames", ap->frames,
                "also an approach flight of this many frames into OUT/approach: video, frames, goal image, truth "
                "(0: none)")
      ->capture_default_str();
  c->add_option("--approach-start", ap->start_frame, "orbit frame of the flight's start pose")->capture_default_str();
  c->add_option("--approach-goal", ap->goal_frame, "orbit frame of the goal pose (0: the last, --frames)")
      ->capture_default_str();
  c->add_option("--approach-fps", ap->fps, "frame rate of the approach video")->capture_default_str();
  c->callback([run, out] {
    run->scenes.out_dir = *out;
    const auto& sc = run->scenes;
    const auto [r, approach] = pipeline::run_synth(*run);
    io::json j = {{"out", r.out_dir.string()},
                  {"synth_json", r.synth_json.string()},
                  {"test_truth", r.test_truth.string()},
                  {"train_scenes", sc.train_scenes},
                  {"test_scenes", sc.test_scenes},
                  {"frames", sc.frames},
                  {"images", r.images},
                  {"train_pairs", r.train_pairs},
                  {"test_pairs", r.test_pairs},
                  {"seconds", r.seconds},
                  {"images_per_second", r.images_per_second}};
    if (approach) {
      const auto& f = *approach;
      j["approach"] = {{"dir", f.out_dir.string()},
                       {"frames", f.frames.size()},
                       {"goal", f.goal.string()},
                       {"video", f.video.empty() ? io::json(nullptr) : io::json(f.video.string())},
                       {"truth", f.truth_csv.string()}};
    }
    std::cout << j.dump() << std::endl;
  });
}

}  // namespace airalign::cli
