#include "airalign/cli/options.h"

namespace airalign::cli {

namespace {

const char* const kDeviceHelp =
    "cpu | cuda | cuda:N (plain cuda: the first GPU; `extract` under a cluster launcher: the worker's local GPU by "
    "LOCAL_RANK, SLURM_LOCALID or OMPI_COMM_WORLD_LOCAL_RANK, docs/cluster.md)";
const char* const kDtypeHelp =
    "pi3 compute dtype: auto (bf16 where the device runs it natively, else f32) | f32 | bf16 | f16 | f64";

}  // namespace

CLI::Option* add_device_flag(CLI::App* c, Device& device) {
  return add_typed_flag(
      c, "--device", device, Device::parse, [](const Device& d) { return d.str(); }, kDeviceHelp);
}

CLI::Option* add_device_flag(CLI::App* c, std::string& device) {
  return add_typed_flag(
      c, "--device", device, [](const std::string& text) { return Device::parse(text).str(); },
      [](const std::string& d) { return d; }, kDeviceHelp);
}

CLI::Option* add_dtype_flag(CLI::App* c, ComputeDtype& dtype) {
  return add_typed_flag(
      c, "--dtype", dtype, parse_compute_dtype, [](ComputeDtype d) { return to_string(d); }, kDtypeHelp);
}

CLI::Option* add_dtype_flag(CLI::App* c, std::optional<ComputeDtype>& dtype) {
  return add_typed_flag(
      c, "--dtype", dtype, [](const std::string& text) { return std::optional(parse_compute_dtype(text)); },
      [](const std::optional<ComputeDtype>& d) { return d ? to_string(*d) : std::string("the training store's"); },
      kDtypeHelp);
}

CLI::Option* add_resize_flag(CLI::App* c, Resize& resize) {
  return add_typed_flag(
      c, "--resize", resize, parse_resize, [](Resize r) { return to_string(r); }, "area | bicubic-aa");
}

CLI::Option* add_weights_flag(CLI::App* c, std::string& weights) {
  return c->add_option("--weights", weights,
                       "pi3 checkpoint (.safetensors as published, e.g. the official model.safetensors); with a "
                       "trained run, the one its heads were trained on");
}

CLI::Option* add_pi3_config_flag(CLI::App* c, std::string& config) {
  // resolve_config's order (pi3/config_resolve.h)
  return c->add_option("--config", config,
                       "pi3 config JSON (default: the checkpoint's airalign_config metadata, or the published pi3's "
                       "for a checkpoint with exactly its layout; any other checkpoint needs one: docs/pi3.md §9)");
}

CLI::Option* add_model_flag(CLI::App* c, std::string& model) {
  return c->add_option("--model", model, "training run folder (the --out of `airalign train`)");
}

CLI::Option* add_verify_weights_flag(CLI::App* c, bool& verify) {
  return c->add_flag("--verify-weights", verify,
                     "hash the whole checkpoint even when the hash cache knows it unchanged (size, times, inode, "
                     "device)");
}

CLI::Option* add_seed_flag(CLI::App* c, uint64_t& seed, const std::string& help, const std::string& name) {
  const CLI::Validator non_negative(
      [](std::string& text) {
        return text.find('-') == std::string::npos ? std::string() : "must be >= 0, got " + text;
      },
      "0..2^64-1");
  return c->add_option(name, seed, help)->check(non_negative)->capture_default_str();
}

CLI::Option* add_threads_flag(CLI::App* c, int& threads) {
  return c
      ->add_option("--threads", threads,
                   "worker threads (0: one per core, at most 16); the output does not depend on the count")
      ->capture_default_str();
}

}  // namespace airalign::cli
