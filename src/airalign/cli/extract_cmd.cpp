// airalign extract | features check: filling and verifying a feature store (pipeline/extract.h, store_tools.h).
#include <spdlog/spdlog.h>

#include <cstdlib>
#include <iostream>
#include <string>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/error.h"
#include "airalign/pipeline/extract.h"
#include "airalign/pipeline/store_tools.h"

namespace airalign::cli {

void setup_extract(CLI::App& app) {
  auto* c = app.add_subcommand("extract", "Extract pi3 geometry features of a PairUAV split into a feature store");
  auto o = std::make_shared<pipeline::ExtractOptions>();
  c->add_option("--data", o->data_root, "PairUAV root (holds train/, train_tour/, test/, test_tour/)")->required();
  add_typed_flag(c, "--split", o->split, data::parse_split, data::split_name, "train | test");
  add_weights_flag(c, o->weights)->required();
  add_verify_weights_flag(c, o->verify_weights);
  add_pi3_config_flag(c, o->config);
  c->add_option("--out", o->out, "feature store folder (created, or resumed)")->required();
  c->add_option("--image-size", o->image_size,
                "square input size (a multiple of the backbone's patch size: 14 for pi3)")
      ->capture_default_str();
  add_resize_flag(c, o->resize);
  add_dtype_flag(c, o->dtype);
  add_typed_flag(
      c, "--store-dtype", o->store_dtype, parse_store_dtype, [](StoreDtype d) { return to_string(d); }, "f16 | f32");
  c->add_option("--loader-threads", o->loader_threads,
                "threads decoding the next scene's images while the current one runs (0: 4 on CUDA, 1 on the CPU)")
      ->capture_default_str();
  c->add_flag_function(
      "--no-overlap", [o](int64_t) { o->overlap = false; },
      "decode each scene's images and write each shard in line with the backbone instead of on loader and writer "
      "threads beside it (same store; shows what the overlap saves)");
  c->add_option_function<std::string>(
       "--batch",
       [o](const std::string& v) {
         if (v == "auto") {
           o->batch = 0;
           return;
         }
         char* end = nullptr;
         const long long n = std::strtoll(v.c_str(), &end, 10);
         if (v.empty() || *end != '\0' || n < 1 || n > 4096)
           throw CLI::ValidationError("--batch", "\"" + v + "\" is neither a number of pairs (1..4096) nor auto");
         o->batch = n;
       },
       "unordered pairs per decoder batch, or auto (the largest that fits the GPU's free memory; 4 on the CPU)")
      ->default_str(std::to_string(o->batch));
  add_device_flag(c, o->device);
  c->add_option_function<std::string>(
      "--shard", [o](const std::string& text) { o->shard = pipeline::parse_shard(text); },
      "this worker's part i/N (default: SLURM_PROCID/SLURM_NTASKS, OMPI_COMM_WORLD_RANK/SIZE, PMI_RANK/SIZE, "
      "RANK/WORLD_SIZE (torchrun), SLURM_ARRAY_TASK_ID/COUNT, JOB_COMPLETION_INDEX/JOB_COMPLETIONS "
      "(Kubernetes Indexed Job))");
  c->add_option("--scenes", o->scenes, "only these scene folders");
  c->add_option("--pairs-per-scene", o->pairs_per_scene, "subsample K pairs per scene (0: all)")->capture_default_str();
  add_typed_flag(c, "--subsample", o->subsample, data::parse_subsample_mode, data::subsample_mode_name,
                 "uniform | balanced (over the frame offset)");
  add_seed_flag(c, o->seed, "subsampling seed");
  add_typed_flag(c, "--on-bad-image", o->on_bad_image, pipeline::parse_on_bad_image, pipeline::on_bad_image_name,
                 "error | skip (record the skipped pairs and go on)");
  c->add_option("--shard-pairs", o->shard_pairs, "ordered pairs per shard file at most")->capture_default_str();
  c->callback([o] {
    auto s = pipeline::run_extract(*o);
    spdlog::info(
        "extract: worker {}/{} done in {:.1f}s: {} shards written ({} were complete), {} pairs ({:.2f} pairs/s), {} "
        "skipped; {} encoder images, {} decoder runs in batches of {}",
        s.rank, s.world, s.seconds, s.shards_written, s.shards_already, s.pairs_written, s.pairs_per_second,
        s.pairs_skipped, s.encoder_images, s.decoder_runs, s.batch);
    spdlog::info(
        "extract: setup {:.1f}s, then the backbone {:.1f}s ({:.1f}% of the rest), idle {:.2f}s waiting for images and "
        "{:.2f}s for the store; decoding images took {:.2f}s and writing shards {:.2f}s{}",
        s.setup_seconds, s.compute_seconds,
        s.seconds > s.setup_seconds ? 100 * s.compute_seconds / (s.seconds - s.setup_seconds) : 0.0,
        s.image_wait_seconds, s.store_wait_seconds, s.decode_seconds, s.write_seconds,
        o->overlap ? " beside it (loader and writer threads)" : " in line with it (--no-overlap)");
  });
}

void setup_features(CLI::App& app) {
  auto* g = app.add_subcommand("features", "Feature-store tools");
  g->require_subcommand(1);
  auto* c = g->add_subcommand("check", "Verify that a feature store is complete and consistent");
  auto dir = std::make_shared<std::string>();
  auto json_out = std::make_shared<bool>(false);
  c->add_option("store", *dir, "feature store folder")->required();
  c->add_flag("--json", *json_out, "print one JSON object");
  c->callback([=] {
    const auto r = pipeline::check_features(*dir);
    std::cout << (*json_out ? r.json().dump(1) + "\n" : r.text());
    if (!r.complete()) throw Error(fmt::format("{}: {} problem(s) found", *dir, r.check.problems.size()));
  });
}

}  // namespace airalign::cli
