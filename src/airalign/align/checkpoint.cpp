#include "airalign/align/checkpoint.h"

#include <c10/util/string_utils.h>
#include <fmt/format.h>
#include <torch/version.h>

#include <memory>

#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"

namespace airalign::align {

using nlohmann::json;
namespace fs = std::filesystem;

namespace {

constexpr const char* kCheckpointFormat = "airalign-train-checkpoint";

// The key libtorch's optimizers file a parameter's state under: its TensorImpl address, as a string in 1.13, the
// pointer itself in 2.x.
#if TORCH_VERSION_MAJOR >= 2
void* adam_key(const at::Tensor& p) {
  return p.unsafeGetTensorImpl();
}
#else
std::string adam_key(const at::Tensor& p) {
  return c10::guts::to_string(p.unsafeGetTensorImpl());
}
#endif

}  // namespace

FoldCheckpoint::FoldCheckpoint(fs::path path, std::string identity, HeadsSpec heads, int64_t epochs)
    : path_(std::move(path)), identity_(std::move(identity)), heads_(std::move(heads)), epochs_(epochs) {}

void FoldCheckpoint::save(int fold, const AirAlignHeads& model, const torch::optim::AdamW& opt,
                          const FoldState& st) const {
  AdamStates adam;
  for (const auto& p : model->named_parameters(true)) {
    auto it = opt.state().find(adam_key(p.value()));
    if (it == opt.state().end()) continue;
    const auto& s = static_cast<const torch::optim::AdamWParamState&>(*it->second);
    adam.emplace_back(p.key(), AdamState{s.exp_avg(), s.exp_avg_sq(), s.step()});
  }
  save(fold, model, adam, st);
}

void FoldCheckpoint::save(int fold, const AirAlignHeads& model, const AdamStates& adam, const FoldState& st) const {
  io::NamedTensors ts;
  for (const auto& [n, t] : named_state(model)) ts.emplace_back("model." + n, t.detach());
  for (const auto& [n, t] : st.best) ts.emplace_back("best." + n, t);
  json steps = json::object();
  for (const auto& [name, s] : adam) {
    ts.emplace_back("adam." + name + ".exp_avg", s.exp_avg);
    ts.emplace_back("adam." + name + ".exp_avg_sq", s.exp_avg_sq);
    steps[name] = s.step;
  }
  json hist = json::array();
  for (const auto& r : st.history) hist.push_back(r.to_json());
  io::write_safetensors(path_.string(), ts,
                        {{"format", kCheckpointFormat},
                         {"identity", identity_},
                         {"fold", std::to_string(fold)},
                         {"epochs_done", std::to_string(st.epochs_done)},
                         {"best_epoch", std::to_string(st.best_epoch)},
                         {"best_score", fmt::format("{:.17g}", st.best_score)},
                         {"best_metrics", st.best_metrics.dump()},
                         {"adam_steps", steps.dump()},
                         {"history", hist.dump()}});
}

bool FoldCheckpoint::read(FoldState& st) const {
  return load(st, nullptr, nullptr, c10::Device(c10::kCPU));
}

bool FoldCheckpoint::resume(FoldState& st, AirAlignHeads& model, torch::optim::AdamW& opt, c10::Device device) const {
  AdamStates adam;
  if (!load(st, &model, &adam, device)) return false;
  auto params = model->named_parameters(true);
  for (const auto& [name, a] : adam) {
    auto s = std::make_unique<torch::optim::AdamWParamState>();
    s->step(a.step);
    s->exp_avg(a.exp_avg);
    s->exp_avg_sq(a.exp_avg_sq);
    opt.state()[adam_key(*params.find(name))] = std::move(s);
  }
  return true;
}

bool FoldCheckpoint::resume(FoldState& st, AirAlignHeads& model, AdamStates& adam, c10::Device device) const {
  return load(st, &model, &adam, device);
}

bool FoldCheckpoint::load(FoldState& st, AirAlignHeads* model, AdamStates* adam, c10::Device device) const {
  const auto path = path_.string();
  if (!fs::exists(path)) return false;
  auto f = io::SafetensorsFile::open(path);
  const auto& meta = f->metadata();
  auto get = [&](const char* k) {
    auto it = meta.find(k);
    if (it == meta.end()) fail("{}: checkpoint metadata \"{}\" is missing", path, k);
    return it->second;
  };
  if (get("format") != kCheckpointFormat) fail("{}: not an airalign training checkpoint", path);
  if (get("identity") != identity_)
    fail("{}: the checkpoint belongs to another run (config or store differ); remove it or use another --out", path);
  try {
    st.epochs_done = std::stoll(get("epochs_done"));
    st.best_epoch = std::stoll(get("best_epoch"));
    st.best_score = std::stod(get("best_score"));
  } catch (const std::exception&) {
    fail("{}: checkpoint metadata is malformed", path);
  }
  if (st.epochs_done < 1 || st.epochs_done > epochs_ || st.best_epoch < 1 || st.best_epoch > st.epochs_done)
    fail("{}: checkpoint says {} epochs done, best epoch {}: inconsistent with epochs = {}", path, st.epochs_done,
         st.best_epoch, epochs_);
  st.best_metrics = io::parse_json_strict(get("best_metrics"), path + " best_metrics");
  st.history.clear();
  for (const auto& r : io::parse_json_strict(get("history"), path + " history"))
    st.history.push_back(EpochRecord::from_json(r, path + " history"));
  if (static_cast<int64_t>(st.history.size()) != st.epochs_done)
    fail("{}: checkpoint history has {} epochs, expected {}", path, st.history.size(), st.epochs_done);
  std::vector<std::pair<std::string, at::Tensor>> cur, best;
  for (const auto& e : f->tensors()) {
    if (e.name.rfind("model.", 0) == 0) cur.emplace_back(e.name.substr(6), io::tensor(*f, e.name));
    if (e.name.rfind("best.", 0) == 0) best.emplace_back(e.name.substr(5), io::tensor(*f, e.name).clone());
  }
  {
    AirAlignHeads probe(heads_);
    load_named_state(probe, best, path + " (best model)");  // shape and name check
  }
  st.best = std::move(best);
  if (!model) return true;
  load_named_state(*model, cur, path);
  auto steps = io::parse_json_strict(get("adam_steps"), path + " adam_steps");
  adam->clear();
  for (const auto& p : (*model)->named_parameters(true)) {
    if (!steps.contains(p.key())) fail("{}: no AdamW state for {}", path, p.key());
    auto ea = io::tensor(*f, "adam." + p.key() + ".exp_avg"), eq = io::tensor(*f, "adam." + p.key() + ".exp_avg_sq");
    if (ea.sizes() != p.value().sizes() || eq.sizes() != p.value().sizes())
      fail("{}: AdamW state of {} has the wrong shape", path, p.key());
    adam->emplace_back(p.key(), AdamState{ea.to(device, at::kFloat, false, true),
                                          eq.to(device, at::kFloat, false, true), steps[p.key()].get<int64_t>()});
  }
  return true;
}

}  // namespace airalign::align
