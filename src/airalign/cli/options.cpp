#include "airalign/cli/options.h"

#include "airalign/pi3/config_resolve.h"

namespace airalign::cli {

CLI::Option* add_device_flag(CLI::App* c, std::string& device) {
  return c
      ->add_option("--device", device,
                   "cpu | cuda | cuda:N (plain cuda: the first GPU; `extract` under a cluster launcher: the worker's "
                   "local GPU by LOCAL_RANK, SLURM_LOCALID or OMPI_COMM_WORLD_LOCAL_RANK, docs/cluster.md)")
      ->capture_default_str();
}

CLI::Option* add_dtype_flag(CLI::App* c, std::string& dtype, bool store_default) {
  auto* o = c->add_option("--dtype", dtype,
                          "pi3 compute dtype: auto (bf16 where the device runs it natively, else f32) | f32 | bf16 | "
                          "f16 | f64");
  if (store_default) return o->default_str("the training store's");
  return o->capture_default_str();
}

CLI::Option* add_weights_flag(CLI::App* c, std::string& weights) {
  return c->add_option("--weights", weights,
                       "pi3 checkpoint (.safetensors as published, e.g. the official model.safetensors); with a "
                       "trained run, the one its heads were trained on");
}

CLI::Option* add_pi3_config_flag(CLI::App* c, std::string& config) {
  return c->add_option("--config", config, pi3::kConfigOptionHelp);
}

CLI::Option* add_model_flag(CLI::App* c, std::string& model) {
  return c->add_option("--model", model, "training run folder (the --out of `airalign train`)");
}

CLI::Option* add_verify_weights_flag(CLI::App* c, bool& verify) {
  return c->add_flag("--verify-weights", verify,
                     "hash the whole checkpoint even when the hash cache knows it unchanged (size, times, inode, "
                     "device)");
}

CLI::Option* add_threads_flag(CLI::App* c, int& threads) {
  return c
      ->add_option("--threads", threads,
                   "worker threads (0: one per core, at most 16); the output does not depend on the count")
      ->capture_default_str();
}

}  // namespace airalign::cli
