// RUN, the run folder of `airalign train` (its layout: align/run_layout.h): the run's identity (a hash of the config's
// identity keys and the store's fingerprint), the resume check against run.json, the lock that keeps a second
// trainer out, and the removal of the temp files a killed run left.
#pragma once

#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>

#include "airalign/align/config.h"
#include "airalign/align/folds.h"
#include "airalign/common/fs.h"  // FolderLock
#include "airalign/features/store.h"

namespace airalign::align {

// Temp files of common/fs.h's atomic writers (".<name>.tmp.<pid>..."): what a killed job leaves behind.
bool is_temp_name(const std::string& name);
// Removes them from `dir` (not recursively). Only under the folder's lock: then no live writer is among them.
void remove_stale_temps(const std::filesystem::path& dir);

// What a resumed run, its checkpoints and its summary must agree on.
std::string run_identity(const TrainConfig& cfg, const features::StoreSpec& store);

// The store a run was trained on, as run.json and every fold's config.json record it (`airalign align` finds the
// backbone and feature recipe here).
nlohmann::json store_json(const features::StoreSpec& s, const std::string& dir);

class RunFolder {
 public:
  // Opens `dir` for this run. Decides before writing anything: a RUN of another config or store is refused
  // (naming what differs), and so is a non-empty folder that is no run. Then takes the lock (one trainer per RUN),
  // removes stale temp files, writes run.json (the first time: it marks the folder as this run), folds.json and
  // config.json, and makes fold_k/. `cpu_threads` (0: not a CPU run) is recorded in a new run.json: a run's numbers
  // depend on the thread count of its reductions, so a resume runs on the count the run started with.
  // `store_content` (features::FeatureTable::content_sha256; "" when not known) is recorded in a new run.json, and a
  // resume refuses a store whose features differ from the recorded ones (re-extracted with the same settings, say:
  // the fingerprint cannot tell).
  RunFolder(std::string dir, const TrainConfig& cfg, const features::StoreSpec& store, const std::string& store_dir,
            const SceneFolds& folds, int cpu_threads = 0, const std::string& store_content = "");
  RunFolder(const RunFolder&) = delete;
  RunFolder& operator=(const RunFolder&) = delete;

  const std::string& dir() const { return dir_; }
  const std::string& identity() const { return identity_; }
  std::filesystem::path file(const std::string& name) const { return std::filesystem::path(dir_) / name; }
  std::filesystem::path fold_file(int fold, const std::string& name) const;
  // The CPU thread count run.json records (the one given, for a new run); 0 when it records none (a GPU run, or one
  // started before airalign recorded it).
  int recorded_cpu_threads() const { return recorded_cpu_threads_; }

 private:
  std::string dir_, identity_;
  int recorded_cpu_threads_ = 0;
  FolderLock lock_;  // released when the folder object goes (also when its constructor fails)
};

}  // namespace airalign::align
