// `airalign synth`: the controller that renders the synthetic scenes (data/synth.h) and, when asked, an approach
// flight around one of them (data/synth_approach.h, docs/synth.md).
#pragma once

#include <optional>

#include "airalign/data/synth.h"
#include "airalign/data/synth_approach.h"

namespace airalign::pipeline {

struct SynthRunOptions {
  data::SynthOptions scenes;  // out_dir is OUT
  // The approach flight into OUT/approach: `frames` 0 means none. Its scene, seed, image size, supersampling and
  // image format are the scenes' own (the first test scene, the first train scene when there is none); goal_frame 0
  // means the last orbit frame. Its out_dir, seed, split, scene and image settings are set by run_synth.
  data::ApproachOptions approach = no_approach();

  static data::ApproachOptions no_approach();
  // The approach options run_synth uses (the fields above filled in from the scenes').
  data::ApproachOptions resolved_approach() const;
  void validate() const;  // UsageError naming the option; nothing is written before it passes
};

struct SynthRunResult {
  data::SynthResult scenes;
  std::optional<data::ApproachResult> approach;
};

SynthRunResult run_synth(const SynthRunOptions& o);

}  // namespace airalign::pipeline
