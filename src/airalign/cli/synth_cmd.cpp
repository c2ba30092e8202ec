// airalign synth: synthetic PairUAV-style orbit scenes in the PairUAV layout (see data/synth.h).
#include <spdlog/spdlog.h>

#include <iostream>
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/data/synth.h"
#include "airalign/io/json.h"

namespace airalign::cli {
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
  c->add_option("--threads", o->threads, "render threads, 0 = all cores (the output does not depend on it)")
      ->capture_default_str();
  c->add_option("--supersample", o->supersample, "anti-aliasing samples per pixel along each axis")
      ->capture_default_str();
  c->add_option("--image-format", o->image_format,
                "pairuav (.jpeg train and .webp test images, as PairUAV) or ppm (lossless, read by every build)")
      ->capture_default_str();
  c->callback([o, out] {
    o->out_dir = *out;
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
    std::cout << j.dump() << std::endl;
  });
}

}  // namespace airalign::cli
