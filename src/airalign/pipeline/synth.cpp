#include "airalign/pipeline/synth.h"

#include "airalign/common/error.h"

namespace airalign::pipeline {

data::ApproachOptions SynthRunOptions::no_approach() {
  data::ApproachOptions a;
  a.frames = 0;
  a.goal_frame = 0;
  return a;
}

data::ApproachOptions SynthRunOptions::resolved_approach() const {
  data::ApproachOptions a = approach;
  a.out_dir = scenes.out_dir / "approach";
  a.seed = scenes.seed;
  a.split = scenes.test_scenes > 0 ? "test" : "train";
  a.scene = 0;
  if (a.goal_frame == 0) a.goal_frame = scenes.frames;
  a.image_size = scenes.image_size;
  a.supersample = scenes.supersample;
  a.image_format = scenes.image_format;
  return a;
}

void SynthRunOptions::validate() const {
  if (approach.frames < 0) usage_fail("synth: --approach-frames {} must be >= 0", approach.frames);
  if (approach.frames > 0) resolved_approach().validate();
}

SynthRunResult run_synth(const SynthRunOptions& o) {
  o.validate();
  SynthRunResult r;
  r.scenes = data::generate_synth(o.scenes);
  if (o.approach.frames > 0) r.approach = data::generate_approach(o.resolved_approach());
  return r;
}

}  // namespace airalign::pipeline
