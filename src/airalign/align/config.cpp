#include "airalign/align/config.h"

#include <cmath>
#include <set>
#include <variant>

#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/types.h"

namespace airalign::align {

using nlohmann::json;

namespace {

// One table of fields drives reading, writing and the unknown-key check, so a new field cannot be forgotten in
// one of them. A field is reached through a path of member pointers (&TrainConfig::heads, &Heads::hidden), so the
// groups keep the flat key of their member.
using Ref = TrainFieldRef;
struct Field {
  const char* name;
  Ref (*ref)(TrainConfig&);
  Ref at(TrainConfig& c) const { return ref(c); }
  // Read-only use (to_json, the type of a key): nothing is written through the pointer.
  Ref at(const TrainConfig& c) const { return ref(const_cast<TrainConfig&>(c)); }
};

// &(obj.*m0.*m1...): the member at the end of a path of member pointers.
template <typename T, typename M, typename... Rest>
auto* follow_member_path(T& obj, M m, Rest... rest) {
  if constexpr (sizeof...(Rest) == 0)
    return &(obj.*m);
  else
    return follow_member_path(obj.*m, rest...);
}
template <auto... Path>
Ref member_ref(TrainConfig& c) {
  return follow_member_path(c, Path...);
}
template <auto... Path>
constexpr Field field(const char* name) {
  return {name, &member_ref<Path...>};
}

const std::vector<Field>& fields() {
  using C = TrainConfig;
  using H = TrainConfig::Heads;
  using L = TrainConfig::Loss;
  static const std::vector<Field> f = {
      field<&C::folds>("folds"),
      field<&C::epochs>("epochs"),
      field<&C::batch>("batch"),
      field<&C::lr>("lr"),
      field<&C::weight_decay>("weight_decay"),
      field<&C::adam_beta1>("adam_beta1"),
      field<&C::adam_beta2>("adam_beta2"),
      field<&C::adam_eps>("adam_eps"),
      field<&C::schedule>("schedule"),
      field<&C::lr_min>("lr_min"),
      field<&C::seed>("seed"),
      field<&C::heads, &H::hidden>("hidden"),
      field<&C::heads, &H::activation>("activation"),
      field<&C::heads, &H::heading_input>("heading_input"),
      field<&C::heads, &H::translation_input>("translation_input"),
      field<&C::heads, &H::standardize>("standardize"),
      field<&C::loss, &L::t_min>("t_min"),
      field<&C::loss, &L::t_max>("t_max"),
      field<&C::loss, &L::eps>("eps"),
      field<&C::loss, &L::lambda_ang>("lambda_ang"),
      field<&C::loss, &L::lambda_dist>("lambda_dist"),
      field<&C::loss, &L::smooth_l1_beta>("smooth_l1_beta"),
      field<&C::loss, &L::rel_ang_loss>("rel_ang_loss"),
      field<&C::loss, &L::rel_dist_loss>("rel_dist_loss"),
      field<&C::selection_rule>("selection_rule"),
      field<&C::device>("device"),
      field<&C::eval_batch>("eval_batch"),
      field<&C::fold_batched>("fold_batched"),
  };
  return f;
}

const Field* find_field(const std::string& key) {
  for (const auto& f : fields())
    if (key == f.name) return &f;
  return nullptr;
}

std::string known_keys() {
  std::string s;
  for (const auto& f : fields()) s += (s.empty() ? "" : ", ") + std::string(f.name);
  return s;
}

void read_field(TrainConfig& c, const Field& f, const json& j, const std::string& what) {
  const std::string w = what;
  std::visit(
      [&](auto* p) {
        using T = std::decay_t<decltype(*p)>;
        if constexpr (std::is_same_v<T, int64_t>) {
          *p = io::require_int(j, f.name, w);
        } else if constexpr (std::is_same_v<T, uint64_t>) {
          *p = io::require_uint(j, f.name, w);
        } else if constexpr (std::is_same_v<T, double>) {
          *p = io::require_number(j, f.name, w);
        } else if constexpr (std::is_same_v<T, bool>) {
          *p = io::require_bool(j, f.name, w);
        } else {
          *p = io::require_string(j, f.name, w);
        }
      },
      f.at(c));
}

void one_of(const std::string& v, std::initializer_list<const char*> allowed, const char* key,
            const std::string& what) {
  std::string list;
  for (const char* a : allowed) {
    if (v == a) return;
    list += (list.empty() ? "" : " | ") + std::string(a);
  }
  fail("{}: field \"{}\" must be one of {}, got \"{}\"", what, key, list, v);
}

void finite(double v, const char* key, const std::string& what) {
  if (!std::isfinite(v)) fail("{}: field \"{}\" must be finite", what, key);
}

void at_least_1(int64_t v, const char* key, const std::string& what) {
  if (v < 1) fail("{}: field \"{}\" must be at least 1, got {}", what, key, v);
}

// Bounds far above any sensible run (the paper: hidden 512, 550 epochs, batch 2048, 5 folds), so that a typo is a
// message before a 40 GB allocation or per-epoch bookkeeping for 10^12 epochs.
void at_most(int64_t v, int64_t limit, const char* key, const std::string& what) {
  if (v > limit) fail("{}: field \"{}\" must be at most {}, got {}", what, key, limit, v);
}

}  // namespace

const std::vector<std::string>& train_config_keys() {
  static const std::vector<std::string> k = [] {
    std::vector<std::string> v;
    for (const auto& f : fields()) v.push_back(f.name);
    return v;
  }();
  return k;
}

void TrainConfig::Heads::validate(const std::string& what) const {
  at_least_1(hidden, "hidden", what);
  at_most(hidden, 16384, "hidden", what);
  one_of(activation, {"gelu", "gelu_tanh", "relu", "silu"}, "activation", what);
  one_of(heading_input, {"cam", "cam+pts"}, "heading_input", what);
  one_of(translation_input, {"cam+pts", "cam", "pts"}, "translation_input", what);
}

void TrainConfig::Loss::validate(const std::string& what) const {
  for (auto [v, k] : {std::pair{t_min, "t_min"}, std::pair{t_max, "t_max"}, std::pair{eps, "eps"},
                      std::pair{lambda_ang, "lambda_ang"}, std::pair{lambda_dist, "lambda_dist"},
                      std::pair{smooth_l1_beta, "smooth_l1_beta"}})
    finite(v, k, what);
  if (!(t_max > t_min)) fail("{}: field \"t_max\" must be greater than t_min ({}), got {}", what, t_min, t_max);
  if (eps < 0) fail("{}: field \"eps\" must be >= 0, got {}", what, eps);
  if (lambda_ang < 0) fail("{}: field \"lambda_ang\" must be >= 0, got {}", what, lambda_ang);
  if (lambda_dist < 0) fail("{}: field \"lambda_dist\" must be >= 0, got {}", what, lambda_dist);
  if (!(smooth_l1_beta > 0)) fail("{}: field \"smooth_l1_beta\" must be positive, got {}", what, smooth_l1_beta);
}

void TrainConfig::validate(const std::string& what) const {
  if (folds < 2) fail("{}: field \"folds\" must be at least 2 (K-fold cross-validation), got {}", what, folds);
  at_most(folds, 1000, "folds", what);
  at_least_1(epochs, "epochs", what);
  at_most(epochs, 1000000, "epochs", what);
  at_least_1(batch, "batch", what);
  at_most(batch, int64_t{1} << 24, "batch", what);
  at_least_1(eval_batch, "eval_batch", what);
  at_most(eval_batch, int64_t{1} << 24, "eval_batch", what);
  for (auto [v, k] :
       {std::pair{lr, "lr"}, std::pair{weight_decay, "weight_decay"}, std::pair{adam_beta1, "adam_beta1"},
        std::pair{adam_beta2, "adam_beta2"}, std::pair{adam_eps, "adam_eps"}, std::pair{lr_min, "lr_min"}})
    finite(v, k, what);
  if (!(lr > 0)) fail("{}: field \"lr\" must be positive, got {}", what, lr);
  if (weight_decay < 0) fail("{}: field \"weight_decay\" must be >= 0, got {}", what, weight_decay);
  if (!(adam_beta1 >= 0 && adam_beta1 < 1))
    fail("{}: field \"adam_beta1\" must be in [0, 1), got {}", what, adam_beta1);
  if (!(adam_beta2 >= 0 && adam_beta2 < 1))
    fail("{}: field \"adam_beta2\" must be in [0, 1), got {}", what, adam_beta2);
  if (adam_eps < 0) fail("{}: field \"adam_eps\" must be >= 0, got {}", what, adam_eps);
  if (lr_min < 0 || lr_min > lr) fail("{}: field \"lr_min\" must be in [0, lr], got {}", what, lr_min);
  heads.validate(what);
  loss.validate(what);
  one_of(schedule, {"constant", "cosine"}, "schedule", what);
  one_of(selection_rule, {"default", "lamp", "clamp1"}, "selection_rule", what);
  if (device.empty()) fail("{}: field \"device\" must not be empty", what);
  // A --set value is taken verbatim; the config is written back as JSON (run folders, checkpoints), which needs
  // valid text: device names are printable ASCII (cpu, cuda, cuda:N).
  for (unsigned char ch : device)
    if (ch < 0x20 || ch >= 0x7f)
      fail("{}: field \"device\" must be printable ASCII (cpu, cuda or cuda:N), got byte 0x{:02X}", what, ch);
  try {
    (void)Device::parse(device);  // the spelling here, naming the file; whether the machine has it, when training
  } catch (const UsageError&) {
    fail("{}: field \"device\" \"{}\": expected cpu, cuda or cuda:N", what, device);
  }
}

json TrainConfig::to_json() const {
  json j = json::object();
  for (const auto& f : fields()) std::visit([&](auto* p) { j[f.name] = *p; }, f.at(*this));
  return j;
}

json TrainConfig::identity_json() const {
  json j = to_json();
  // The kind of device changes the numbers (other kernels, other summation orders); which GPU does not.
  j["device"] = device.rfind("cuda", 0) == 0 ? "cuda" : device;
  if (!fold_batched) j.erase("fold_batched");  // the identity of the runs made before the key existed
  return j;
}

TrainConfig TrainConfig::from_json(const json& j, const std::string& what) {
  if (!j.is_object()) fail("{}: a training config must be a JSON object", what);
  TrainConfig c;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const Field* f = find_field(it.key());
    if (!f) fail("{}: unknown key \"{}\" (known keys: {})", what, it.key(), known_keys());
    read_field(c, *f, j, what);
  }
  c.validate(what);
  return c;
}

void TrainConfig::set(const std::string& kv) {
  auto eq = kv.find('=');
  if (eq == std::string::npos || eq == 0)
    usage_fail("--set \"{}\": expected key=value (known keys: {})", kv, known_keys());
  std::string key = kv.substr(0, eq), text = kv.substr(eq + 1);
  const Field* f = find_field(key);
  if (!f) usage_fail("--set {}: unknown key \"{}\" (known keys: {})", kv, key, known_keys());
  json value;
  bool is_string_field = std::holds_alternative<std::string*>(f->at(*this));
  if (is_string_field) {
    value = text;  // strings are taken verbatim, so "cam+pts" or "1" need no quoting
  } else {
    try {
      value = io::parse_json_strict(text, "--set " + kv);
    } catch (const Error&) {
      value = text;  // reported as a type error below
    }
  }
  json j = to_json();
  j[key] = value;
  try {
    *this = from_json(j, "--set " + kv);
  } catch (const UsageError&) {
    throw;
  } catch (const Error& e) {
    throw UsageError(e.what());  // a bad flag value is a usage error (exit 2), as an unknown key is
  }
}

TrainConfig read_train_config(const std::string& path) {
  return TrainConfig::from_json(io::read_json_file(path), path);
}

TrainFieldRef train_field(TrainConfig& cfg, const std::string& key) {
  const Field* f = find_field(key);
  if (!f) usage_fail("unknown training config key \"{}\" (known keys: {})", key, known_keys());
  return f->at(cfg);
}

void copy_train_field(const TrainConfig& from, TrainConfig& to, const std::string& key, const std::string& what) {
  const TrainFieldRef src = train_field(const_cast<TrainConfig&>(from), key);  // read only
  std::visit(
      [&](auto* dst) {
        using T = std::decay_t<decltype(*dst)>;
        *dst = *std::get<T*>(src);
      },
      train_field(to, key));
  try {
    to.validate(what);
  } catch (const UsageError&) {
    throw;
  } catch (const Error& e) {
    throw UsageError(e.what());  // a flag's value out of range is bad usage (exit 2), as the same through --set is
  }
}

const std::vector<NamedTrainFlag>& named_train_flags() {
  static const std::vector<NamedTrainFlag> flags = {
      {"folds", "--folds", "K, number of scene-disjoint folds"},
      {"epochs", "--epochs", "epochs per fold"},
      {"lr", "--lr", "AdamW learning rate"},
      {"batch", "--batch", "batch size"},
      {"seed", "--seed", "seed of folds, initialisation and batch order"},
      {"device", "--device", ""},  // the shared --device flag (cli/options.h) and its help
      {"hidden", "--hidden", "hidden width h of both heads"},
      {"fold_batched", "--fold-batched",
       "train the K folds as one batched model (same results within float rounding; config key fold_batched)"},
  };
  return flags;
}

void TrainOverrides::apply_to(TrainConfig& cfg) const {
  TrainConfig given = cfg;
  auto take = [&](const char* key, const auto& v) {
    if (!v) return;
    std::visit(
        [&](auto* dst) {
          using T = std::decay_t<decltype(*dst)>;
          if constexpr (std::is_same_v<T, std::decay_t<decltype(*v)>>)
            *dst = *v;
          else
            throw std::logic_error(std::string("TrainOverrides: the type of ") + key + " is not its field's");
        },
        train_field(given, key));
    copy_train_field(given, cfg, key, fmt::format("{} {}", key, io::json(*v).dump()));
  };
  take("folds", folds);
  take("epochs", epochs);
  take("lr", lr);
  take("batch", batch);
  take("seed", seed);
  take("device", device);
  take("hidden", hidden);
  take("fold_batched", fold_batched);
}

}  // namespace airalign::align
