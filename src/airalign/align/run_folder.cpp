#include "airalign/align/run_folder.h"

#include <spdlog/spdlog.h>

#include "airalign/align/run_layout.h"
#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/common/runtime.h"
#include "airalign/config.h"
#include "airalign/io/json.h"

namespace airalign::align {

using nlohmann::json;
namespace fs = std::filesystem;

namespace {

constexpr const char* kRunFormat = "airalign-run";

// "hidden (was 1024, now 16), the feature store (other fingerprint)": what makes `old` (a run.json) another run.
std::string run_differences(const json& old, const TrainConfig& cfg, const features::StoreSpec& store) {
  std::string diff;
  const auto& oc = old.value("config", json::object());
  auto nc = cfg.identity_json();
  for (auto it = nc.begin(); it != nc.end(); ++it)
    if (!oc.contains(it.key()) || oc[it.key()] != it.value())
      diff += (diff.empty() ? "" : ", ") + it.key() + " (was " +
              (oc.contains(it.key()) ? oc[it.key()].dump() : "unset") + ", now " + it.value().dump() + ")";
  for (auto it = oc.begin(); it != oc.end(); ++it)  // a key at its default is left out of the identity
    if (!nc.contains(it.key()))
      diff += (diff.empty() ? "" : ", ") + it.key() + " (was " + it.value().dump() + ", now the default)";
  const auto& os = old.value("store", json::object());
  if (os.value("fingerprint", "") != store.fp())
    diff += std::string(diff.empty() ? "" : ", ") + "the feature store (other fingerprint)";
  return diff.empty() ? "settings" : diff;
}

}  // namespace

std::string fold_dir_name(int fold) {
  return fmt::format("fold_{}", fold);
}

bool is_temp_name(const std::string& n) {
  return n.size() > 1 && n[0] == '.' && n.find(".tmp.") != std::string::npos;
}

void remove_stale_temps(const fs::path& dir) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (is_temp_name(e.path().filename().string())) {
      spdlog::debug("removing {} left by an interrupted run", e.path().string());
      fs::remove_all(e.path(), ec);
    }
}

std::string run_identity(const TrainConfig& cfg, const features::StoreSpec& store) {
  return sha256_bytes(cfg.identity_json().dump() + "\n" + store.fp());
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

fs::path RunFolder::fold_file(int fold, const std::string& name) const {
  return fs::path(dir_) / fold_dir_name(fold) / name;
}

RunFolder::RunFolder(std::string dir, const TrainConfig& cfg, const features::StoreSpec& store,
                     const std::string& store_dir, const SceneFolds& folds, int cpu_threads,
                     const std::string& store_content)
    : dir_(std::move(dir)), identity_(run_identity(cfg, store)), recorded_cpu_threads_(cpu_threads) {
  const fs::path run(dir_);
  json run_j = {{"format", kRunFormat},  {"format_version", 1},           {"tool_version", AIRALIGN_VERSION},
                {"identity", identity_}, {"config", cfg.identity_json()}, {"store", store_json(store, store_dir)}};
  if (cpu_threads > 0) run_j["cpu_threads"] = cpu_threads;
  if (!store_content.empty()) run_j["store"]["content_sha256"] = store_content;
  const auto run_file = run / kRunFile;
  if (fs::exists(run) && !fs::is_directory(run)) fail("{}: exists and is not a folder", dir_);
  // Decide before writing anything.
  if (fs::exists(run_file)) {
    auto old = io::read_json_file(run_file.string());
    if (io::get_string(old, "format", "", run_file.string()) != kRunFormat)
      fail("{}: not an airalign training run", run_file.string());
    if (old.value("identity", "") != identity_)
      fail(
          "{}: this run was started with other settings: {} differ. Resume with the same config and store, or use "
          "another --out",
          dir_, run_differences(old, cfg, store));
    // The identity covers the store's settings and pairs; the features themselves are compared here (not part of
    // the identity, so that runs started before this record resume as they did).
    const auto& old_store = old.value("store", json::object());
    const json recorded = old_store.is_object() ? old_store.value("content_sha256", json()) : json();
    if (recorded.is_null()) {
      spdlog::info(
          "train: {} records no checksum of its store's features (started by an earlier airalign, or by "
          "one without OpenSSL): not compared",
          dir_);
    } else if (!store_content.empty() && recorded != store_content) {
      fail(
          "{}: the feature store {} holds other features than this run was started on (content SHA-256 {}..., the "
          "run recorded {}...): its shards were re-extracted or replaced with the same settings. Resume with the "
          "features it started on, or use another --out",
          dir_, store_dir, store_content.substr(0, 12),
          recorded.is_string() ? recorded.get<std::string>().substr(0, 12) : recorded.dump());
    }
    recorded_cpu_threads_ = 0;
    if (old.contains("cpu_threads")) {
      const auto& t = old["cpu_threads"];
      if (!t.is_number_integer() || t.get<int64_t>() < 1 || t.get<int64_t>() > kMaxThreads)
        fail("{}: field \"cpu_threads\" must be a thread count from 1 to {}, got {}", run_file.string(), kMaxThreads,
             t.dump());
      recorded_cpu_threads_ = t.get<int>();
    }
    spdlog::info("train: resuming {} (same config and store settings)", dir_);
  } else if (fs::exists(run)) {
    for (const auto& e : fs::directory_iterator(run)) {
      auto n = e.path().filename().string();
      if (n != ".lock" && !is_temp_name(n))
        fail("{}: the folder is not empty and holds no {}: not an airalign run; use another --out", dir_, kRunFile);
    }
  }
  fs::create_directories(run);
  // One trainer per RUN: a second one would interleave checkpoints.
  lock_.acquire(run, fmt::format("{}: another `airalign train` is using this run folder", dir_));
  remove_stale_temps(run);
  if (!fs::exists(run_file)) write_file_atomic(run_file, run_j.dump(2) + "\n");  // first: marks the folder as this run
  // folds.json is derived from the store and the seed; config.json may differ in the GPU index only.
  write_file_atomic(run / "folds.json", folds.to_json().dump(1) + "\n");
  write_file_atomic(run / "config.json", cfg.to_json().dump(2) + "\n");
  for (int k = 0; k < cfg.folds; ++k) {
    fs::create_directories(run / fold_dir_name(k));
    remove_stale_temps(run / fold_dir_name(k));
  }
}

}  // namespace airalign::align
