// The training configuration: every hyperparameter of AirAlign's heads, losses, folds and optimiser in one place
// (docs/method.md §3–§5), with the paper's values as defaults and its ablations as switches (§7). Each default is
// written here and nowhere else: HeadsSpec and LossConfig are built from the `heads` and `loss` groups, and the
// CLI's help prints these values.
// Read from a flat JSON object whose keys are the field names below (the groups do not nest the keys); a key this
// struct does not know is an error naming the key, and so is a value of the wrong type or out of range. Pure C++:
// no torch.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

namespace airalign::align {

struct TrainConfig {
  // ---- folds and schedule (docs/method.md §5) ----
  int64_t folds = 5;     // K scene-disjoint folds (paper: 5; ablations 3 and 7)
  int64_t epochs = 550;  // per round
  int64_t batch = 2048;
  double lr = 2e-3;
  double weight_decay = 0.01;                                    // not given by the paper: PyTorch's AdamW default
  double adam_beta1 = 0.9, adam_beta2 = 0.999, adam_eps = 1e-8;  // PyTorch's AdamW defaults
  std::string schedule = "constant";  // constant | cosine (per epoch, from lr down to lr_min at the last epoch)
  double lr_min = 0.0;                // cosine floor
  uint64_t seed = 0;                  // folds, initialisation and batch order derive from it

  // ---- heads (docs/method.md §3) ----
  struct Heads {
    int64_t hidden = 1024;                      // h: not given by the paper
    std::string activation = "gelu";            // gelu (exact erf) | gelu_tanh | relu | silu
    std::string heading_input = "cam";          // cam | cam+pts (ablation "heading head with point features")
    std::string translation_input = "cam+pts";  // cam+pts | cam | pts (ablations "w/o camera/point features")
    // Per-feature standardisation (x - mean) / std with mean/std from the training rows of each round, stored with
    // the model. The paper describes none, so it is off by default; π³ features are O(1) already.
    bool standardize = false;

    // Fails (naming the key) on a width below 1 or a value not in its vocabulary. Shared with the reader of a
    // fold's config.json (HeadsSpec::from_json), so both accept the same heads.
    void validate(const std::string& what) const;
  } heads;

  // ---- losses (docs/method.md §4) ----
  struct Loss {
    double t_min = -132.0, t_max = 132.0;  // translation normalisation range
    double eps = 1e-6;                     // ε of the relative terms
    double lambda_ang = 0.4, lambda_dist = 0.6;
    double smooth_l1_beta = 1.0;  // β of both smooth-L1 terms (PyTorch default)
    bool rel_ang_loss = true;     // ablation "w/o rel-ang"
    bool rel_dist_loss = true;    // ablation "w/o rel-dist"

    void validate(const std::string& what) const;
  } loss;

  // ---- model selection and run time ----
  std::string selection_rule =
      "default";               // metric rule for the best epoch: default | lamp | clamp1 (docs/method.md §6)
  std::string device = "cpu";  // cpu | cuda[:N]
  int64_t eval_batch = 16384;  // rows per forward pass when scoring the held-out fold
  // Train the K rounds as one batched model (align/fold_batch_training.h, docs/method.md §5): the same per-fold
  // initialisation, batch order, loss, AdamW and selection as the rounds one after another, equal within float
  // rounding (not bit for bit: other kernels and summation orders), so it is part of a run's identity. Off by
  // default: its speed-up is measured by bench/bench_train, not assumed.
  bool fold_batched = false;

  // Fails (naming the key) on any value out of range or not in its vocabulary.
  void validate(const std::string& what) const;
  nlohmann::json to_json() const;
  // Starts from the defaults and applies the keys of `j` (a partial config is fine); unknown keys are errors.
  static TrainConfig from_json(const nlohmann::json& j, const std::string& what);
  // Applies one "key=value" override: the value is read as JSON when it parses (2e-3, true, 7), else as a string
  // (cam+pts), then type-checked like a config file entry.
  void set(const std::string& key_equals_value);
  // Every key, with the device reduced to its kind (cpu, cuda): what a resumed run must agree on. The device and
  // eval_batch change the numbers too (kernels and summation orders), so a run started on the CPU resumes on the
  // CPU; any CUDA GPU may take over from another. fold_batched is left out at its default (false), so runs started
  // before the key existed keep their identity; a run with the other setting is another run.
  nlohmann::json identity_json() const;
};

// A field of a config, typed, as the field table holds it (what reading, writing and the named flags go through).
using TrainFieldRef = std::variant<int64_t*, uint64_t*, double*, bool*, std::string*>;
// The field `key` of `cfg`; an unknown key is a UsageError naming it and the known keys.
TrainFieldRef train_field(TrainConfig& cfg, const std::string& key);
// Copies the field `key` from `from` into `to` (its typed value: no text in between), then checks `to`, naming
// `what` (the flag or option that gave the value) in the message of a value out of range: a UsageError.
void copy_train_field(const TrainConfig& from, TrainConfig& to, const std::string& key, const std::string& what);

// The keys users vary most, as `airalign train`'s named flags (cli/train_flags.h binds each to its field through
// train_field, typed, with this help text) and the public train() take them.
struct NamedTrainFlag {
  const char* key;   // the config key
  const char* flag;  // its flag
  const char* help;
};
const std::vector<NamedTrainFlag>& named_train_flags();

// Those keys as the public train() gives them: each one set is copied into the config as its flag is.
struct TrainOverrides {
  std::optional<int64_t> folds, epochs;
  std::optional<double> lr;
  std::optional<int64_t> batch;
  std::optional<uint64_t> seed;
  std::optional<std::string> device;
  std::optional<int64_t> hidden;
  std::optional<bool> fold_batched;

  void apply_to(TrainConfig& cfg) const;
};

// The known keys, in declaration order (for messages and docs).
const std::vector<std::string>& train_config_keys();

// Reads a config file (strict JSON object, partial allowed) on top of the defaults.
TrainConfig read_train_config(const std::string& path);

}  // namespace airalign::align
