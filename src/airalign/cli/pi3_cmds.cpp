// airalign pi3 | make-weights | reconstruct: the frozen backbone on its own (inspect: inspect_cmd.cpp). The flags
// bind to the controllers in pipeline/pi3_tools.h.
#include <spdlog/spdlog.h>

#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/pipeline/pi3_tools.h"

namespace airalign::cli {
namespace {

void add_model_options(CLI::App* c, pipeline::Pi3RunOptions& a) {
  add_weights_flag(c, a.weights)->required();
  add_pi3_config_flag(c, a.config);
  add_dtype_flag(c, a.dtype);
  add_device_flag(c, a.device);
}

}  // namespace

// ---- pi3 ----------------------------------------------------------------------------------------------------------

void setup_pi3(CLI::App& app) {
  auto* c = app.add_subcommand("pi3", "Run pi3 on images or an image tensor and dump its intermediates");
  auto o = std::make_shared<pipeline::Pi3DumpOptions>();
  add_model_options(c, o->model);
  auto* in = c->add_option("--input", o->input, "safetensors with key `images` [B, N, 3, H, W] in [0, 1]");
  auto* im = c->add_option("--images", o->images, "image files, one view each (one view-set)");
  in->excludes(im);
  // --image-size and --resize act on --images: a tensor given by --input runs at its own size (both were ignored)
  c->add_option("--image-size", o->image_size, "square size images are resized to (a multiple of the patch size)")
      ->capture_default_str()
      ->excludes(in);
  add_resize_flag(c, o->resize)->excludes(in);
  c->add_option("--dump", o->dump, "output safetensors of intermediates and outputs")->required();
  c->callback([o] {
    const auto s = pipeline::run_pi3_dump(*o);
    spdlog::info("pi3: forward of {} view(s) took {:.3f}s; wrote {} tensors to {}", s.views, s.seconds, s.tensors,
                 o->dump);
  });
}

// ---- make-weights -------------------------------------------------------------------------------------------------

void setup_make_weights(CLI::App& app) {
  auto* c = app.add_subcommand(
      "make-weights", "Write seeded random pi3 weights in the real checkpoint layout (tests, benchmarks, demo)");
  auto o = std::make_shared<pipeline::MakeWeightsOptions>();
  auto* co = c->add_option("--config", o->config, "pi3 config JSON");
  c->add_option("--preset", o->preset,
                "full (the published size, 959M parameters: 3.8 GB in f32; the default when --config is not given) "
                "or small (the demo's: the real architecture at encoder 64-d x 2 blocks, 0.66M parameters) instead of "
                "--config")
      ->excludes(co);
  c->add_option("--out", o->out, "output .safetensors")->required();
  add_seed_flag(c, o->seed, "random seed");
  c->add_option("--dtype", o->dtype, "stored dtype: f32 | bf16 | f16 | f64")->capture_default_str();
  c->callback([o] {
    const auto s = pipeline::run_make_weights(*o);
    spdlog::info("make-weights: wrote {} ({} tensors, {} parameters, seed {})", o->out, s.tensors, s.parameters,
                 o->seed);
  });
}

// ---- reconstruct --------------------------------------------------------------------------------------------------

void setup_reconstruct(CLI::App& app) {
  auto* c = app.add_subcommand("reconstruct", "pi3's own job: coloured point cloud (PLY) and camera poses (JSON)");
  auto o = std::make_shared<pipeline::ReconstructOptions>();
  add_model_options(c, o->model);
  c->add_option("--images", o->images, "views of one scene (one gives a single-view point map)")->required();
  c->add_option("--out", o->out, "output folder (points.ply, cameras.json)")->required();
  c->add_option("--image-size", o->image_size, "square size images are resized to (a multiple of the patch size)")
      ->capture_default_str();
  add_resize_flag(c, o->resize);
  c->add_option("--conf-threshold", o->conf_threshold, "keep points with sigmoid(conf) above this, in [0, 1)")
      ->capture_default_str();
  c->callback([o] {
    const auto s = pipeline::run_reconstruct(*o);
    spdlog::info("reconstruct: {} views in {:.2f}s; kept {} of {} points (sigmoid(conf) > {}); wrote {} and {}",
                 s.views, s.seconds, s.kept, s.total, o->conf_threshold, s.ply, s.cameras);
  });
}

}  // namespace airalign::cli
