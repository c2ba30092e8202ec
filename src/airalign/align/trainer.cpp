#include "airalign/align/trainer.h"

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>
#include <c10/util/string_utils.h>
#include <spdlog/spdlog.h>
#include <torch/optim/adamw.h>
#include <torch/version.h>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>

#include "airalign/align/folds.h"
#include "airalign/align/heads.h"
#include "airalign/align/losses.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/progress.h"
#include "airalign/common/runtime.h"
#include "airalign/config.h"
#include "airalign/eval/circular.h"
#include "airalign/eval/metric.h"
#include "airalign/eval/plot.h"
#include "airalign/eval/predictions_csv.h"
#include "airalign/eval/report.h"
#include "airalign/io/json.h"
#include "airalign/io/safetensors.h"

namespace airalign::align {

using nlohmann::json;
namespace fs = std::filesystem;

std::string fold_dir_name(int fold) {
  return fmt::format("fold_{}", fold);
}

namespace {

constexpr const char* kRunFormat = "airalign-run";
constexpr const char* kCheckpointFormat = "airalign-train-checkpoint";

// Test hook for the resume tests: AIRALIGN_TRAIN_CRASH="<fold>:<epoch>:<point>" kills the process (SIGKILL, as
// kill -9 would) at that point: batch (after the epoch's first optimiser step), eval (held-out scored, nothing
// saved), checkpoint (last.safetensors written, log not yet), finalize (best.safetensors written, config.json not).
void crash_point(const char* point, int fold, int64_t epoch) {
  static const char* env = std::getenv("AIRALIGN_TRAIN_CRASH");
  if (env && fmt::format("{}:{}:{}", fold, epoch, point) == env) std::raise(SIGKILL);
}

std::string num(double v) {
  return fmt::format("{:.9g}", v);
}

struct EpochRecord {
  int fold = 0;
  int64_t epoch = 0;  // 1-based
  double lr = 0, loss = 0, head = 0, rel_ang = 0, trans = 0, rel_dist = 0;
  double val_dist = 0, val_ang = 0, val_score = 0, val_mae_deg = 0, val_mae_m = 0;
  int64_t val_skipped_dist = 0, val_skipped_ang = 0;
  int64_t best_epoch = 0;
  double best_score = 0, seconds = 0;

  json to_json() const {
    return {{"fold", fold},
            {"epoch", epoch},
            {"lr", lr},
            {"loss", loss},
            {"l_head", head},
            {"l_rel_ang", rel_ang},
            {"l_trans", trans},
            {"l_rel_dist", rel_dist},
            {"val_dist", val_dist},
            {"val_ang", val_ang},
            {"val_score", val_score},
            {"val_skipped_dist", val_skipped_dist},
            {"val_skipped_ang", val_skipped_ang},
            {"val_mae_deg", val_mae_deg},
            {"val_mae_m", val_mae_m},
            {"best_epoch", best_epoch},
            {"best_score", best_score},
            {"seconds", seconds}};
  }
  static EpochRecord from_json(const json& j, const std::string& what) {
    EpochRecord r;
    r.fold = static_cast<int>(io::require_int(j, "fold", what));
    r.epoch = io::require_int(j, "epoch", what);
    r.lr = io::require_number(j, "lr", what);
    r.loss = io::require_number(j, "loss", what);
    r.head = io::require_number(j, "l_head", what);
    r.rel_ang = io::require_number(j, "l_rel_ang", what);
    r.trans = io::require_number(j, "l_trans", what);
    r.rel_dist = io::require_number(j, "l_rel_dist", what);
    r.val_dist = io::require_number(j, "val_dist", what);
    r.val_ang = io::require_number(j, "val_ang", what);
    r.val_score = io::require_number(j, "val_score", what);
    r.val_skipped_dist = io::require_int(j, "val_skipped_dist", what);
    r.val_skipped_ang = io::require_int(j, "val_skipped_ang", what);
    r.val_mae_deg = io::require_number(j, "val_mae_deg", what);
    r.val_mae_m = io::require_number(j, "val_mae_m", what);
    r.best_epoch = io::require_int(j, "best_epoch", what);
    r.best_score = io::require_number(j, "best_score", what);
    r.seconds = io::require_number(j, "seconds", what);
    return r;
  }
};

const char* kLogHeader =
    "fold,epoch,lr,loss,l_head,l_rel_ang,l_trans,l_rel_dist,val_dist,val_ang,val_score,val_skipped_dist,"
    "val_skipped_ang,val_mae_deg,val_mae_m,best_epoch,best_score,seconds";

std::string log_row(const EpochRecord& r) {
  return fmt::format("{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3f}\n", r.fold, r.epoch, num(r.lr),
                     num(r.loss), num(r.head), num(r.rel_ang), num(r.trans), num(r.rel_dist), num(r.val_dist),
                     num(r.val_ang), num(r.val_score), r.val_skipped_dist, r.val_skipped_ang, num(r.val_mae_deg),
                     num(r.val_mae_m), r.best_epoch, num(r.best_score), r.seconds);
}

// Everything the rounds share: device copies of the features, loss targets, truths, folds.
struct RunData {
  c10::Device device{c10::kCPU};
  at::Tensor f_cam, f_pts;  // the store dtype, on the device
  LossTargets targets;      // float32, on the device
  std::vector<double> heading, range;
  std::vector<char> is_self;
  std::vector<int64_t> pair_index;
  SceneFolds folds;
};

struct FoldState {
  int64_t epochs_done = 0;
  int64_t best_epoch = 0;
  double best_score = std::numeric_limits<double>::infinity();
  json best_metrics;
  std::vector<EpochRecord> history;
  std::vector<std::pair<std::string, at::Tensor>> best;  // clones of the selected model's state (CPU)
};

HeadsSpec heads_spec(const TrainConfig& c, const features::StoreSpec& s) {
  return HeadsSpec::from(c, s.cam_dim, s.pts_dim);
}

json store_json(const features::StoreSpec& s, const std::string& dir) {
  return {{"dir", fs::absolute(dir).lexically_normal().string()},
          {"fingerprint", s.fp()},
          {"split", s.split},
          {"feature_recipe", s.feature_recipe},
          {"recipe", s.recipe_detail},
          {"image_size", {s.image_height, s.image_width}},
          {"resize_method", s.resize_method},
          {"backbone_sha256", s.backbone_sha256},
          // what `airalign align` needs to make the same features from images on board
          {"backbone",
           {{"file", s.backbone_file},
            {"size", s.backbone_size},
            {"sha256", s.backbone_sha256},
            {"config", s.backbone_config},
            {"config_source", s.backbone_config_source}}},
          {"compute_dtype", s.compute_dtype},
          {"store_dtype", s.store_dtype},
          {"dims", {{"f_cam", s.cam_dim}, {"f_pts", s.pts_dim}}},
          {"rows", s.pairs.size()}};
}

// Heading (degrees) and range (metres) of one model for `rows` (host row numbers), self-pairs forced to 0 0 as
// `airalign predict` does, so the held-out score is the score of what predict would write.
std::pair<std::vector<double>, std::vector<double>> predict_rows(const AirAlignHeads& model, const RunData& d,
                                                                 const std::vector<int64_t>& rows, int64_t chunk,
                                                                 double t_min, double t_max) {
  at::NoGradGuard ng;
  std::vector<double> h(rows.size()), r(rows.size());
  auto idx_all = at::tensor(rows, at::kLong).to(d.device);
  const int64_t n = static_cast<int64_t>(rows.size());
  for (int64_t b = 0; b < n; b += chunk) {
    const int64_t e = std::min(n, b + chunk);
    auto idx = idx_all.slice(0, b, e);
    auto out = model->forward(d.f_cam.index_select(0, idx).to(at::kFloat), d.f_pts.index_select(0, idx).to(at::kFloat));
    auto hd = heading_degrees(out.heading_unit).to(at::kCPU, at::kDouble).contiguous();
    auto rd = denormalize_translation(out.trans_norm, t_min, t_max).to(at::kCPU, at::kDouble).contiguous();
    std::copy(hd.data_ptr<double>(), hd.data_ptr<double>() + (e - b), h.begin() + b);
    std::copy(rd.data_ptr<double>(), rd.data_ptr<double>() + (e - b), r.begin() + b);
  }
  for (size_t i = 0; i < rows.size(); ++i) {
    if (!std::isfinite(h[i]) || !std::isfinite(r[i]))
      fail("training diverged: the model predicts a non-finite value for pair {} (try a lower --lr)",
           d.pair_index[static_cast<size_t>(rows[i])]);
    if (d.is_self[static_cast<size_t>(rows[i])]) h[i] = r[i] = 0.0;
  }
  return {h, r};
}

eval::Metrics score_rows(const RunData& d, const std::vector<int64_t>& rows, const std::vector<double>& ph,
                         const std::vector<double>& pr, eval::Rule rule) {
  std::vector<double> th, tr;
  th.reserve(rows.size());
  tr.reserve(rows.size());
  for (int64_t i : rows) {
    th.push_back(d.heading[static_cast<size_t>(i)]);
    tr.push_back(d.range[static_cast<size_t>(i)]);
  }
  return eval::evaluate(ph, pr, th, tr, rule);
}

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

class Trainer {
 public:
  Trainer(const features::FeatureTable& table, std::string store_dir, std::string run_dir, TrainConfig config)
      : table_(table),
        store_dir_(std::move(store_dir)),
        run_(std::move(run_dir)),
        cfg_(std::move(config)),
        loss_cfg_(LossConfig::from(cfg_)),
        rule_(eval::parse_rule(cfg_.selection_rule)) {}

  ~Trainer() {
    if (lock_fd_ >= 0) ::close(lock_fd_);
  }
  TrainSummary run();

 private:
  void check_inputs();
  void prepare_run_dir();
  void load_data();
  void train_fold(int fold, Progress& progress);
  std::vector<double> finalize_fold(int fold, std::vector<double>* oof_range);
  void save_checkpoint(int fold, const AirAlignHeads& model, const torch::optim::AdamW& opt, const FoldState& st);
  bool load_checkpoint(int fold, AirAlignHeads* model, torch::optim::AdamW* opt, FoldState& st);
  void write_log_and_plots();
  AirAlignHeads make_model(int fold) const;
  fs::path fold_path(int fold, const std::string& file) const { return fs::path(run_) / fold_dir_name(fold) / file; }
  std::string identity() const;

  const features::FeatureTable& table_;
  std::string store_dir_, run_;
  TrainConfig cfg_;
  LossConfig loss_cfg_;
  eval::Rule rule_;
  RunData d_;
  std::vector<FoldState> states_;
  int lock_fd_ = -1;
  std::chrono::steady_clock::time_point last_report_ = std::chrono::steady_clock::now();
};

std::string Trainer::identity() const {
  return sha256_bytes(cfg_.identity_json().dump() + "\n" + table_.spec.fp());
}

void Trainer::check_inputs() {
  if (!table_.has_labels())
    fail("{}: the store has no labels (split \"{}\"): training needs a labelled store", store_dir_, table_.spec.split);
  if (table_.size() == 0) fail("{}: the store holds no pairs", store_dir_);
  std::vector<std::string> scenes;
  for (const auto& r : table_.rows) scenes.push_back(r.scene);
  d_.folds = make_scene_folds(scenes, cfg_.folds, cfg_.seed);  // fails clearly on too few scenes
  auto device = parse_device(cfg_.device);
  check_dtype_supported(at::kFloat, device);
  d_.device = device;
}

namespace {
// Temp files of common/fs.h's atomic writers (".<name>.tmp.<pid>.<n>.<t>"): what a killed run leaves behind.
bool is_temp_name(const std::string& n) {
  return n.size() > 1 && n[0] == '.' && n.find(".tmp.") != std::string::npos;
}

void remove_stale_temps(const fs::path& dir) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (is_temp_name(e.path().filename().string())) {
      spdlog::debug("train: removing {} left by an interrupted run", e.path().string());
      fs::remove_all(e.path(), ec);
    }
}
}  // namespace

void Trainer::prepare_run_dir() {
  const fs::path run(run_);
  json run_j = {{"format", kRunFormat},
                {"format_version", 1},
                {"tool_version", AIRALIGN_VERSION},
                {"identity", identity()},
                {"config", cfg_.identity_json()},
                {"store", store_json(table_.spec, store_dir_)}};
  const auto run_file = run / kRunFile;
  if (fs::exists(run) && !fs::is_directory(run)) fail("{}: exists and is not a folder", run_);
  // Decide before writing anything.
  if (fs::exists(run_file)) {
    auto old = io::read_json_file(run_file.string());
    if (io::get_string(old, "format", "", run_file.string()) != kRunFormat)
      fail("{}: not an airalign training run", run_file.string());
    if (old.value("identity", "") != identity()) {
      std::string diff;
      const auto& oc = old.value("config", json::object());
      auto nc = cfg_.identity_json();
      for (auto it = nc.begin(); it != nc.end(); ++it)
        if (!oc.contains(it.key()) || oc[it.key()] != it.value())
          diff += (diff.empty() ? "" : ", ") + it.key() + " (was " +
                  (oc.contains(it.key()) ? oc[it.key()].dump() : "unset") + ", now " + it.value().dump() + ")";
      const auto& os = old.value("store", json::object());
      if (os.value("fingerprint", "") != table_.spec.fp())
        diff += std::string(diff.empty() ? "" : ", ") + "the feature store (other fingerprint)";
      if (diff.empty()) diff = "settings";
      fail(
          "{}: this run was started with other settings: {} differ. Resume with the same config and store, or use "
          "another --out",
          run_, diff);
    }
    spdlog::info("train: resuming {} (same config and store)", run_);
  } else if (fs::exists(run)) {
    for (const auto& e : fs::directory_iterator(run)) {
      auto n = e.path().filename().string();
      if (n != ".lock" && !is_temp_name(n))
        fail("{}: the folder is not empty and holds no {}: not an airalign run; use another --out", run_, kRunFile);
    }
  }
  fs::create_directories(run);
  // One trainer per RUN: a second one would interleave checkpoints.
  const auto lock = (run / ".lock").string();
  lock_fd_ = ::open(lock.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  if (lock_fd_ < 0) fail("{}: cannot create: {}", lock, std::strerror(errno));
  if (::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) fail("{}: another `airalign train` is using this run folder", run_);
  remove_stale_temps(run);
  if (!fs::exists(run_file)) write_file_atomic(run_file, run_j.dump(2) + "\n");  // first: marks the folder as this run
  // folds.json is derived from the store and the seed; config.json may differ in the GPU index only.
  write_file_atomic(run / "folds.json", d_.folds.to_json().dump(1) + "\n");
  write_file_atomic(run / "config.json", cfg_.to_json().dump(2) + "\n");
  for (int k = 0; k < cfg_.folds; ++k) {
    fs::create_directories(run / fold_dir_name(k));
    remove_stale_temps(run / fold_dir_name(k));
  }
}

void Trainer::load_data() {
  auto t0 = std::chrono::steady_clock::now();
  // Loaded once to the device in the store's dtype (f16: 2M × 3072 is 12.5 GB); batches are cast there.
  d_.f_cam = table_.f_cam.to(d_.device);
  d_.f_pts = table_.f_pts.to(d_.device);
  d_.targets = LossTargets{make_loss_targets(table_.heading, table_.range, cfg_.loss.t_min, cfg_.loss.t_max, at::kFloat)
                               .table.to(d_.device)};
  auto h = table_.heading.contiguous(), r = table_.range.contiguous();
  d_.heading.assign(h.data_ptr<double>(), h.data_ptr<double>() + h.numel());
  d_.range.assign(r.data_ptr<double>(), r.data_ptr<double>() + r.numel());
  for (const auto& row : table_.rows) {
    d_.is_self.push_back(row.is_self() ? 1 : 0);
    d_.pair_index.push_back(row.pair_index);
  }
  spdlog::info(
      "train: {} pairs ({} scenes), f_cam {} + f_pts {} ({}), on {} in {:.1f}s", table_.size(),
      [&] {
        size_t n = 0;
        for (const auto& s : d_.folds.scenes) n += s.size();
        return n;
      }(),
      table_.spec.cam_dim, table_.spec.pts_dim, table_.spec.store_dtype, d_.device.str(),
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}

AirAlignHeads Trainer::make_model(int fold) const {
  AirAlignHeads m(heads_spec(cfg_, table_.spec));
  m->reset_parameters(mix_seed(cfg_.seed, 0x696e6974ULL, static_cast<uint64_t>(fold)));  // "init"
  m->to(d_.device);
  return m;
}

void Trainer::save_checkpoint(int fold, const AirAlignHeads& model, const torch::optim::AdamW& opt,
                              const FoldState& st) {
  io::NamedTensors ts;
  for (const auto& [n, t] : named_state(model)) ts.emplace_back("model." + n, t.detach());
  for (const auto& [n, t] : st.best) ts.emplace_back("best." + n, t);
  json steps = json::object();
  for (const auto& p : model->named_parameters(true)) {
    auto it = opt.state().find(adam_key(p.value()));
    if (it == opt.state().end()) continue;
    const auto& s = static_cast<const torch::optim::AdamWParamState&>(*it->second);
    ts.emplace_back("adam." + p.key() + ".exp_avg", s.exp_avg());
    ts.emplace_back("adam." + p.key() + ".exp_avg_sq", s.exp_avg_sq());
    steps[p.key()] = s.step();
  }
  json hist = json::array();
  for (const auto& r : st.history) hist.push_back(r.to_json());
  io::write_safetensors(fold_path(fold, "last.safetensors").string(), ts,
                        {{"format", kCheckpointFormat},
                         {"identity", identity()},
                         {"fold", std::to_string(fold)},
                         {"epochs_done", std::to_string(st.epochs_done)},
                         {"best_epoch", std::to_string(st.best_epoch)},
                         {"best_score", fmt::format("{:.17g}", st.best_score)},
                         {"best_metrics", st.best_metrics.dump()},
                         {"adam_steps", steps.dump()},
                         {"history", hist.dump()}});
}

bool Trainer::load_checkpoint(int fold, AirAlignHeads* model, torch::optim::AdamW* opt, FoldState& st) {
  const auto path = fold_path(fold, "last.safetensors").string();
  if (!fs::exists(path)) return false;
  auto f = io::SafetensorsFile::open(path);
  const auto& meta = f->metadata();
  auto get = [&](const char* k) {
    auto it = meta.find(k);
    if (it == meta.end()) fail("{}: checkpoint metadata \"{}\" is missing", path, k);
    return it->second;
  };
  if (get("format") != kCheckpointFormat) fail("{}: not an airalign training checkpoint", path);
  if (get("identity") != identity())
    fail("{}: the checkpoint belongs to another run (config or store differ); remove it or use another --out", path);
  try {
    st.epochs_done = std::stoll(get("epochs_done"));
    st.best_epoch = std::stoll(get("best_epoch"));
    st.best_score = std::stod(get("best_score"));
  } catch (const std::exception&) {
    fail("{}: checkpoint metadata is malformed", path);
  }
  if (st.epochs_done < 1 || st.epochs_done > cfg_.epochs || st.best_epoch < 1 || st.best_epoch > st.epochs_done)
    fail("{}: checkpoint says {} epochs done, best epoch {}: inconsistent with epochs = {}", path, st.epochs_done,
         st.best_epoch, cfg_.epochs);
  st.best_metrics = io::parse_json_strict(get("best_metrics"), path + " best_metrics");
  st.history.clear();
  for (const auto& r : io::parse_json_strict(get("history"), path + " history"))
    st.history.push_back(EpochRecord::from_json(r, path + " history"));
  if (static_cast<int64_t>(st.history.size()) != st.epochs_done)
    fail("{}: checkpoint history has {} epochs, expected {}", path, st.history.size(), st.epochs_done);
  std::vector<std::pair<std::string, at::Tensor>> cur, best;
  for (const auto& e : f->tensors()) {
    if (e.name.rfind("model.", 0) == 0) cur.emplace_back(e.name.substr(6), f->tensor(e.name));
    if (e.name.rfind("best.", 0) == 0) best.emplace_back(e.name.substr(5), f->tensor(e.name).clone());
  }
  {
    AirAlignHeads probe(heads_spec(cfg_, table_.spec));
    load_named_state(probe, best, path + " (best model)");  // shape and name check
  }
  st.best = std::move(best);
  if (!model) return true;
  load_named_state(*model, cur, path);
  auto steps = io::parse_json_strict(get("adam_steps"), path + " adam_steps");
  for (const auto& p : (*model)->named_parameters(true)) {
    if (!steps.contains(p.key())) fail("{}: no AdamW state for {}", path, p.key());
    auto s = std::make_unique<torch::optim::AdamWParamState>();
    s->step(steps[p.key()].get<int64_t>());
    auto ea = f->tensor("adam." + p.key() + ".exp_avg"), eq = f->tensor("adam." + p.key() + ".exp_avg_sq");
    if (ea.sizes() != p.value().sizes() || eq.sizes() != p.value().sizes())
      fail("{}: AdamW state of {} has the wrong shape", path, p.key());
    s->exp_avg(ea.to(d_.device, at::kFloat, false, true));
    s->exp_avg_sq(eq.to(d_.device, at::kFloat, false, true));
    opt->state()[adam_key(p.value())] = std::move(s);
  }
  return true;
}

void Trainer::write_log_and_plots() {
  std::string csv = std::string(kLogHeader) + "\n";
  for (const auto& st : states_)
    for (const auto& r : st.history) csv += log_row(r);
  write_file_atomic(fs::path(run_) / "log.csv", csv);

  eval::LinePlot all;
  all.title =
      fmt::format("Held-out score per epoch ({} scene-disjoint folds, rule {})", cfg_.folds, cfg_.selection_rule);
  all.x_label = "epoch";
  all.y_label = "held-out score (lower is better)";
  all.log_y = true;
  for (int64_t e = 1; e <= cfg_.epochs; ++e) all.x.push_back(static_cast<double>(e));
  for (size_t k = 0; k < states_.size(); ++k) {
    eval::Series s{fmt::format("fold {}", k), std::vector<double>(static_cast<size_t>(cfg_.epochs), NAN)};
    for (const auto& r : states_[k].history) s.y[static_cast<size_t>(r.epoch - 1)] = r.val_score;
    all.series.push_back(std::move(s));
  }
  eval::write_svg(fs::path(run_) / "curves.svg", eval::line_plot_svg(all));

  for (size_t k = 0; k < states_.size(); ++k) {
    const auto& h = states_[k].history;
    if (h.empty()) continue;
    eval::LinePlot p;
    p.title = fmt::format("Fold {}: training loss terms and held-out errors", k);
    p.x_label = "epoch";
    p.y_label = "value";
    p.log_y = true;
    std::vector<eval::Series> s = {{"loss", {}},         {"L_head", {}},        {"L_rel-ang", {}},
                                   {"L_trans", {}},      {"L_rel-dist", {}},    {"held-out dist", {}},
                                   {"held-out ang", {}}, {"held-out score", {}}};
    for (const auto& r : h) {
      p.x.push_back(static_cast<double>(r.epoch));
      double v[] = {r.loss, r.head, r.rel_ang, r.trans, r.rel_dist, r.val_dist, r.val_ang, r.val_score};
      for (size_t i = 0; i < s.size(); ++i) s[i].y.push_back(v[i]);
    }
    if (!cfg_.loss.rel_ang_loss) s.erase(s.begin() + 2);
    if (!cfg_.loss.rel_dist_loss) s.erase(s.begin() + (cfg_.loss.rel_ang_loss ? 4 : 3));
    p.series = std::move(s);
    eval::write_svg(fold_path(static_cast<int>(k), "curves.svg"), eval::line_plot_svg(p));
  }
}

void Trainer::train_fold(int fold, Progress& progress) {
  FoldState& st = states_[static_cast<size_t>(fold)];
  const auto train_rows = d_.folds.rows_not_in(fold);
  const auto val_rows = d_.folds.rows_in(fold);
  const int64_t n_train = static_cast<int64_t>(train_rows.size());

  AirAlignHeads model = make_model(fold);
  auto train_idx = at::tensor(train_rows, at::kLong).to(d_.device);
  if (cfg_.heads.standardize) {
    // Mean / std over this round's training rows, in double, in chunks (no float copy of the whole table).
    at::NoGradGuard ng;
    auto sum_c = at::zeros({table_.spec.cam_dim}, at::kDouble).to(d_.device), sq_c = sum_c.clone();
    auto sum_p = at::zeros({table_.spec.pts_dim}, at::kDouble).to(d_.device), sq_p = sum_p.clone();
    for (int64_t b = 0; b < n_train; b += 65536) {
      auto idx = train_idx.slice(0, b, std::min(n_train, b + 65536));
      auto c = d_.f_cam.index_select(0, idx).to(at::kDouble), p = d_.f_pts.index_select(0, idx).to(at::kDouble);
      sum_c += c.sum(0);
      sq_c += (c * c).sum(0);
      sum_p += p.sum(0);
      sq_p += (p * p).sum(0);
    }
    const double n = static_cast<double>(n_train);
    auto mc = sum_c / n, mp = sum_p / n;
    auto sc = (sq_c / n - mc * mc).clamp_min(0).sqrt(), sp = (sq_p / n - mp * mp).clamp_min(0).sqrt();
    model->set_standardization(mc.to(at::kFloat), sc.to(at::kFloat), mp.to(at::kFloat), sp.to(at::kFloat));
  }
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(cfg_.lr)
                                                   .betas(std::make_tuple(cfg_.adam_beta1, cfg_.adam_beta2))
                                                   .eps(cfg_.adam_eps)
                                                   .weight_decay(cfg_.weight_decay));
  if (load_checkpoint(fold, &model, &opt, st))
    spdlog::info("train: fold {}: resuming after epoch {} (best so far: epoch {}, score {:.6f})", fold, st.epochs_done,
                 st.best_epoch, st.best_score);
  auto train_targets = d_.targets.index(train_idx);
  auto counts = count_left_out(train_targets);
  spdlog::info(
      "train: fold {}/{}: {} training pairs, {} held-out pairs ({} scenes); the rel-ang term leaves out {} "
      "training rows (true θ mod 360 <= {}), the rel-dist term {} (|t| <= {})",
      fold + 1, cfg_.folds, n_train, val_rows.size(), d_.folds.scenes[static_cast<size_t>(fold)].size(),
      counts.left_out_ang, kValidityThreshold, counts.left_out_dist, kValidityThreshold);

  for (int64_t epoch = st.epochs_done; epoch < cfg_.epochs; ++epoch) {
    const auto t0 = std::chrono::steady_clock::now();
    const int64_t ep1 = epoch + 1;
    double lr = cfg_.lr;
    if (cfg_.schedule == "cosine")
      lr = cfg_.lr_min + 0.5 * (cfg_.lr - cfg_.lr_min) *
                             (1.0 + std::cos(M_PI * static_cast<double>(epoch) / static_cast<double>(cfg_.epochs)));
    for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);

    // The batch order is a pure function of (seed, fold, epoch): nothing to checkpoint, identical on resume.
    at::Generator gen = at::make_generator<at::CPUGeneratorImpl>(
        mix_seed(cfg_.seed, static_cast<uint64_t>(fold) + 1, static_cast<uint64_t>(epoch)));
    auto perm = at::randperm(n_train, gen, at::kLong).to(d_.device);
    auto sums = at::zeros({5}, at::TensorOptions().dtype(at::kDouble).device(d_.device));
    model->train();
    for (int64_t b = 0; b < n_train; b += cfg_.batch) {
      const int64_t e = std::min(n_train, b + cfg_.batch);
      auto rows = train_idx.index_select(0, perm.slice(0, b, e));  // one gather per tensor, no per-sample copies
      auto out =
          model->forward(d_.f_cam.index_select(0, rows).to(at::kFloat), d_.f_pts.index_select(0, rows).to(at::kFloat));
      auto L = airalign_loss(out.heading_unit, out.trans_norm, d_.targets.index(rows), loss_cfg_);
      opt.zero_grad();
      L.total.backward();
      opt.step();
      {
        at::NoGradGuard ng;
        sums += at::stack({L.total, L.head, L.rel_ang, L.trans, L.rel_dist}).detach().to(at::kDouble) *
                static_cast<double>(e - b);
      }
      progress.advance(e - b);
      if (b == 0) crash_point("batch", fold, ep1);
    }
    auto s = (sums / static_cast<double>(n_train)).to(at::kCPU).contiguous();
    const double* sv = s.data_ptr<double>();
    if (!std::isfinite(sv[0]))
      fail("training diverged in fold {} epoch {}: the loss is not finite (try a lower --lr)", fold, ep1);

    model->eval();
    auto [ph, pr] = predict_rows(model, d_, val_rows, cfg_.eval_batch, cfg_.loss.t_min, cfg_.loss.t_max);
    auto m = score_rows(d_, val_rows, ph, pr, rule_);
    crash_point("eval", fold, ep1);

    if (m.score < st.best_score) {  // strictly lower: ties keep the earlier epoch
      st.best_score = m.score;
      st.best_epoch = ep1;
      st.best_metrics = eval::metrics_json(m);
      st.best.clear();
      for (const auto& [n, t] : named_state(model)) st.best.emplace_back(n, t.detach().to(at::kCPU).clone());
    }
    EpochRecord rec;
    rec.fold = fold;
    rec.epoch = ep1;
    rec.lr = lr;
    rec.loss = sv[0];
    rec.head = sv[1];
    rec.rel_ang = sv[2];
    rec.trans = sv[3];
    rec.rel_dist = sv[4];
    rec.val_dist = m.dist;
    rec.val_ang = m.ang;
    rec.val_score = m.score;
    rec.val_skipped_dist = static_cast<int64_t>(m.skipped_dist);
    rec.val_skipped_ang = static_cast<int64_t>(m.skipped_ang);
    rec.val_mae_deg = m.mae_deg;
    rec.val_mae_m = m.mae_m;
    rec.best_epoch = st.best_epoch;
    rec.best_score = st.best_score;
    rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    st.history.push_back(rec);
    st.epochs_done = ep1;
    save_checkpoint(fold, model, opt, st);
    crash_point("checkpoint", fold, ep1);
    // log.csv and the plots are derived from the checkpoints (rebuilt on resume): refresh them at most every 10 s
    // during a round and always at its end, so tiny epochs are not dominated by file syncs.
    const auto now = std::chrono::steady_clock::now();
    if (ep1 == cfg_.epochs || now - last_report_ >= std::chrono::seconds(10)) {
      write_log_and_plots();
      last_report_ = now;
    }
    progress.set_note(fmt::format("fold {}/{} epoch {}/{} loss {:.4g} held-out {:.5f} (best {:.5f} @ {})", fold + 1,
                                  cfg_.folds, ep1, cfg_.epochs, rec.loss, m.score, st.best_score, st.best_epoch));
    spdlog::debug(
        "train: fold {} epoch {}: loss {:.6g} (head {:.4g}, rel-ang {:.4g}, trans {:.4g}, rel-dist {:.4g}); "
        "held-out dist {:.6f} ang {:.6f} score {:.6f}; {:.2f}s",
        fold, ep1, rec.loss, rec.head, rec.rel_ang, rec.trans, rec.rel_dist, m.dist, m.ang, m.score, rec.seconds);
  }
}

// Writes fold_k/best.safetensors, heldout_predictions.csv and config.json (last: it marks the fold as usable)
// from the checkpoint's best model. Idempotent. Returns the out-of-fold headings (ranges into *oof_range).
std::vector<double> Trainer::finalize_fold(int fold, std::vector<double>* oof_range) {
  FoldState& st = states_[static_cast<size_t>(fold)];
  AirAlignHeads model(heads_spec(cfg_, table_.spec));
  load_named_state(model, st.best, fold_path(fold, "last.safetensors").string() + " (best model)");
  model->to(d_.device);
  model->eval();
  const auto val_rows = d_.folds.rows_in(fold);
  auto [ph, pr] = predict_rows(model, d_, val_rows, cfg_.eval_batch, cfg_.loss.t_min, cfg_.loss.t_max);
  auto m = score_rows(d_, val_rows, ph, pr, rule_);
  if (m.score != st.best_score)
    spdlog::warn(
        "train: fold {}: the selected model scores {:.9g} now, {:.9g} when it was selected (non-deterministic "
        "device?)",
        fold, m.score, st.best_score);

  const auto best_path = fold_path(fold, "best.safetensors");
  io::NamedTensors ts(st.best.begin(), st.best.end());
  io::write_safetensors(best_path.string(), ts,
                        {{"format", kModelFormat},
                         {"fold", std::to_string(fold)},
                         {"epoch", std::to_string(st.best_epoch)},
                         {"score", fmt::format("{:.17g}", st.best_score)}});
  crash_point("finalize", fold, cfg_.epochs);

  std::vector<eval::PredictionRow> rows;
  for (size_t i = 0; i < val_rows.size(); ++i)
    rows.push_back({d_.pair_index[static_cast<size_t>(val_rows[i])], ph[i], pr[i], 0.0, 0.0});
  eval::write_predictions_csv(fold_path(fold, "heldout_predictions.csv"), rows);

  json cfg = {{"format", kModelFormat},
              {"format_version", kModelFormatVersion},
              {"fold", fold},
              {"epoch", st.best_epoch},
              {"score", st.best_score},
              {"dist", m.dist},
              {"ang", m.ang},
              {"rule", cfg_.selection_rule},
              {"metrics", st.best_metrics},
              {"heads", heads_spec(cfg_, table_.spec).to_json()},
              {"t_min", cfg_.loss.t_min},
              {"t_max", cfg_.loss.t_max},
              {"weights", "best.safetensors"},
              {"weights_sha256", sha256_file(best_path)},
              {"train_rows", d_.folds.rows_not_in(fold).size()},
              {"val_rows", val_rows.size()},
              {"val_scenes", d_.folds.scenes[static_cast<size_t>(fold)]},
              {"train_config", cfg_.to_json()},
              {"store", store_json(table_.spec, store_dir_)}};
  write_file_atomic(fold_path(fold, "config.json"), cfg.dump(2) + "\n");
  if (oof_range) *oof_range = pr;
  return ph;
}

TrainSummary Trainer::run() {
  check_inputs();
  prepare_run_dir();
  load_data();
  states_.assign(static_cast<size_t>(cfg_.folds), FoldState{});
  // What is already done (resume): read every fold's checkpoint header first, for the progress total.
  int64_t total = 0, done = 0;
  for (int k = 0; k < cfg_.folds; ++k) {
    const int64_t n_train = static_cast<int64_t>(d_.folds.rows_not_in(k).size());
    total += cfg_.epochs * n_train;
    if (load_checkpoint(k, nullptr, nullptr, states_[static_cast<size_t>(k)]))
      done += states_[static_cast<size_t>(k)].epochs_done * n_train;
  }
  write_log_and_plots();
  {
    Progress progress("train", total, "pairs", done);
    for (int k = 0; k < cfg_.folds; ++k) {
      if (states_[static_cast<size_t>(k)].epochs_done >= cfg_.epochs) {
        spdlog::info("train: fold {}/{} already finished (best epoch {}, score {:.6f})", k + 1, cfg_.folds,
                     states_[static_cast<size_t>(k)].best_epoch, states_[static_cast<size_t>(k)].best_score);
        continue;
      }
      train_fold(k, progress);
      const auto& st = states_[static_cast<size_t>(k)];
      spdlog::info("train: fold {}/{} done: best epoch {} of {}, held-out score {:.6f}", k + 1, cfg_.folds,
                   st.best_epoch, cfg_.epochs, st.best_score);
    }
    progress.finish();
  }

  // Selected models, out-of-fold predictions, summary.
  TrainSummary sum;
  const size_t n = d_.heading.size();
  std::vector<double> oof_h(n), oof_r(n);
  double mean = 0;
  for (int k = 0; k < cfg_.folds; ++k) {
    std::vector<double> pr;
    auto ph = finalize_fold(k, &pr);
    const auto rows = d_.folds.rows_in(k);
    for (size_t i = 0; i < rows.size(); ++i) {
      oof_h[static_cast<size_t>(rows[i])] = ph[i];
      oof_r[static_cast<size_t>(rows[i])] = pr[i];
    }
    const auto& st = states_[static_cast<size_t>(k)];
    FoldResult fr;
    fr.fold = k;
    fr.best_epoch = st.best_epoch;
    fr.score = st.best_score;
    fr.dist = st.best_metrics.value("dist", 0.0);
    fr.ang = st.best_metrics.value("ang", 0.0);
    fr.train_rows = static_cast<int64_t>(n - rows.size());
    fr.val_rows = static_cast<int64_t>(rows.size());
    fr.scenes = static_cast<int64_t>(d_.folds.scenes[static_cast<size_t>(k)].size());
    fr.metrics = st.best_metrics;
    mean += fr.score / static_cast<double>(cfg_.folds);
    sum.folds.push_back(fr);
  }
  auto pooled = eval::evaluate(oof_h, oof_r, d_.heading, d_.range, rule_);
  // RMS held-out errors of the non-self pairs: the per-run error scales `predict --snap` weighs its cost with.
  double se_h = 0, se_r = 0;
  size_t n_res = 0;
  for (size_t i = 0; i < n; ++i) {
    if (d_.is_self[i]) continue;
    const double dh = eval::circular_distance(eval::floor_mod360(oof_h[i]), eval::floor_mod360(d_.heading[i]));
    se_h += dh * dh;
    se_r += (oof_r[i] - d_.range[i]) * (oof_r[i] - d_.range[i]);
    ++n_res;
  }
  const double rms_h = n_res ? std::sqrt(se_h / static_cast<double>(n_res)) : 0.0;
  const double rms_r = n_res ? std::sqrt(se_r / static_cast<double>(n_res)) : 0.0;
  sum.cv_score = pooled.score;
  sum.cv_dist = pooled.dist;
  sum.cv_ang = pooled.ang;
  sum.mean_fold_score = mean;

  std::vector<eval::PredictionRow> rows;
  for (size_t i = 0; i < n; ++i) rows.push_back({d_.pair_index[i], oof_h[i], oof_r[i], 0.0, 0.0});
  eval::write_predictions_csv(fs::path(run_) / "heldout_predictions.csv", rows);

  json folds = json::array();
  for (const auto& f : sum.folds)
    folds.push_back({{"fold", f.fold},
                     {"dir", fold_dir_name(f.fold)},
                     {"best_epoch", f.best_epoch},
                     {"score", f.score},
                     {"dist", f.dist},
                     {"ang", f.ang},
                     {"train_rows", f.train_rows},
                     {"val_rows", f.val_rows},
                     {"val_scenes", f.scenes},
                     {"metrics", f.metrics}});
  sum.json = {{"format", "airalign-train-summary"},
              {"format_version", 1},
              {"folds", folds},
              {"k", cfg_.folds},
              {"epochs", cfg_.epochs},
              {"rule", cfg_.selection_rule},
              {"cv",
               {{"score", sum.cv_score},
                {"dist", sum.cv_dist},
                {"ang", sum.cv_ang},
                {"what", "one eval::evaluate over the out-of-fold predictions of all rows"},
                {"metrics", eval::metrics_json(pooled)}}},
              {"mean_fold_score", sum.mean_fold_score},
              {"heldout_rms",
               {{"heading_deg", rms_h},
                {"range_m", rms_r},
                {"rows", n_res},
                {"what", "RMS out-of-fold errors of the non-self pairs (circular degrees, metres)"}}},
              {"identity", identity()}};
  write_file_atomic(fs::path(run_) / kSummaryFile, sum.json.dump(2) + "\n");
  spdlog::info(
      "train: cross-validated score {:.6f} (dist {:.6f}, ang {:.6f}; mean of fold scores {:.6f}); models in {}",
      sum.cv_score, sum.cv_dist, sum.cv_ang, sum.mean_fold_score, run_);
  return sum;
}

}  // namespace

TrainSummary train(const features::FeatureTable& table, const std::string& store_dir, const std::string& run_dir,
                   const TrainConfig& config) {
  config.validate("training config");
  Trainer t(table, store_dir, run_dir, config);
  return t.run();
}

TrainSummary train_from_store(const std::string& store_dir, const std::string& run_dir, const TrainConfig& config) {
  config.validate("training config");
  auto table = features::load_store(store_dir);
  return train(table, store_dir, run_dir, config);
}

}  // namespace airalign::align
