// airalign synth: synthetic PairUAV-style orbit scenes in the PairUAV layout (see data/synth.h).
#include <spdlog/spdlog.h>

#include <filesystem>
#include <iostream>
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/error.h"
#include "airalign/data/synth.h"
#include "airalign/data/synth_approach.h"
#include "airalign/io/json.h"

namespace airalign::cli {

namespace fs = std::filesystem;

void setup_synth(CLI::App& app) {
  auto* c = app.add_subcommand(
      "synth",
      "Render synthetic PairUAV-style scenes (a drone spiralling around a procedural building) with train labels, "
      "masked test pairs and the test truth");
  auto o = std::make_shared<data::SynthOptions>();
  auto out = std::make_shared<std::string>();
  c->add_option("--out", *out, "output folder (new, empty, or a previous synth run with the same settings)")
      ->required();
  c->add_option("--train-scenes", o->train_scenes, "train scenes (buildings 0839, 0840, ...)")->capture_default_str();
  c->add_option("--test-scenes", o->test_scenes, "test scenes (groups 0000, 0001, ...)")->capture_default_str();
  c->add_option("--frames", o->frames, "frames per scene, 2..54 (image-01 ... image-F)")->capture_default_str();
  c->add_option("--image-size", o->image_size, "square image size in pixels (>= 16)")->capture_default_str();
  c->add_option("--seed", o->seed, "random seed (same seed and settings: byte-identical output)")
      ->capture_default_str();
  add_threads_flag(c, o->threads);
  c->add_option("--supersample", o->supersample, "anti-aliasing samples per pixel along each axis")
      ->capture_default_str();
  c->add_option("--image-format", o->image_format,
                "pairuav (.jpeg train and .webp test images, as PairUAV) or ppm (lossless, read by every build)")
      ->capture_default_str();
  auto ap = std::make_shared<data::ApproachOptions>();
  ap->frames = 0;
  ap->goal_frame = 0;
  c->add_option("--approach-frames", ap->frames,
                "also an approach flight of this many frames into OUT/approach: video, frames, goal image, truth "
                "(0: none)")
      ->capture_default_str();
  c->add_option("--approach-start", ap->start_frame, "orbit frame of the flight's start pose")->capture_default_str();
  c->add_option("--approach-goal", ap->goal_frame, "orbit frame of the goal pose (0: the last, --frames)")
      ->capture_default_str();
  c->add_option("--approach-fps", ap->fps, "frame rate of the approach video")->capture_default_str();
  c->callback([o, out, ap] {
    o->out_dir = *out;
    if (ap->frames < 0) usage_fail("synth: --approach-frames {} must be >= 0", ap->frames);
    data::ApproachOptions a = *ap;
    if (a.frames > 0) {
      // The flight goes around the first test scene (the first train scene when there is none), at synth's size.
      a.out_dir = fs::path(*out) / "approach";
      a.seed = o->seed;
      a.split = o->test_scenes > 0 ? "test" : "train";
      a.scene = 0;
      if (a.goal_frame == 0) a.goal_frame = o->frames;
      a.image_size = o->image_size;
      a.supersample = o->supersample;
      a.image_format = o->image_format;
      a.validate();
    }
    auto r = data::generate_synth(*o);
    io::json j = {{"out", r.out_dir.string()},
                  {"synth_json", r.synth_json.string()},
                  {"test_truth", r.test_truth.string()},
                  {"train_scenes", o->train_scenes},
                  {"test_scenes", o->test_scenes},
                  {"frames", o->frames},
                  {"images", r.images},
                  {"train_pairs", r.train_pairs},
                  {"test_pairs", r.test_pairs},
                  {"seconds", r.seconds},
                  {"images_per_second", r.images_per_second}};
    if (a.frames > 0) {
      auto f = data::generate_approach(a);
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
