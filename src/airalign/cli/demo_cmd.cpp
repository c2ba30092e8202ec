// airalign demo (pipeline/demo.h): AirAlign end to end on data it makes itself. Synthesises PairUAV-style orbit scenes,
// uses the official checkpoint if given (else a small π³ of the real architecture with seeded random weights: the
// same code path), extracts features, trains the K folds on a short schedule, predicts the test split, scores the
// written result.txt against the written truth with the function `airalign eval` uses, compares with a trivial
// baseline (the training mean), prints a table, and writes a report and OUT/summary.json.
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/pipeline/demo.h"

namespace airalign::cli {

using pipeline::DemoOptions;

void setup_demo(CLI::App& app) {
  auto* c = app.add_subcommand("demo", "Run AirAlign end to end on synthetic PairUAV-style scenes it makes itself");
  auto o = std::make_shared<DemoOptions>();
  c->add_option("--out", o->out, "output folder")->capture_default_str();
  add_weights_flag(c, o->weights)->default_str("none: a small pi3 of the real architecture with random weights");
  add_pi3_config_flag(c, o->config);
  c->add_flag("--quick", o->quick, "a smaller run (under 2 minutes on 2 cores; what the test suite runs)");
  add_seed_flag(c, o->seed, "seed of scenes, random weights and training");
  add_device_flag(c, o->device);
  add_dtype_flag(c, o->dtype);
  c->add_option("--train-scenes", o->train_scenes, "override the preset");
  c->add_option("--test-scenes", o->test_scenes, "override the preset");
  c->add_option("--frames", o->frames, "override the preset");
  c->add_option("--synth-size", o->synth_size, "rendered image size (override the preset)");
  c->add_option("--image-size", o->image_size, "pi3 input size (override the preset)");
  c->add_option("--epochs", o->epochs, "training epochs per fold (override the preset)");
  c->add_flag("--ablate", o->ablate,
              "also train the paper's 8 ablation rows on the demo's features and score them on its test split "
              "(OUT/ablation, like `airalign ablate`)");
  c->add_option("--ablate-seeds", o->ablate_seeds, "seeds per ablation row (mean ± sd); with --ablate")
      ->capture_default_str();
  c->callback([o] { pipeline::run_demo(*o); });
}

}  // namespace airalign::cli
