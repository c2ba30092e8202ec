// Internal to data/: scanning one scene folder of the PairUAV index: reading its label files, resolving the images
// they name, and deciding whether the result may be cached.
#pragma once

#include <atomic>
#include <cstdint>
#include <exception>
#include <string>
#include <vector>

#include "airalign/data/folder_listing.h"
#include "airalign/data/index_cache.h"
#include "airalign/data/pairuav.h"

namespace airalign::data::detail {

// What every scene scan of one load shares: the layout, the error policy and the counters the workers update.
struct ScanContext {
  std::string root;
  Split split = Split::Train;
  std::string split_dir;       // ROOT/train
  std::string image_root;      // "train_tour"
  std::string image_root_abs;  // ROOT/train_tour
  ErrorPolicy policy = ErrorPolicy::Throw;
  std::atomic<int64_t> json_read{0};
  std::atomic<size_t> first_error_scene{SIZE_MAX};  // Throw: scenes after this one need no scan
};

struct SceneResult {
  SceneData data;
  bool from_cache = false;
  bool cacheable = false;
  std::vector<Problem> problems;
  std::exception_ptr crash;  // anything that is not a data problem (out of memory, ...)
  bool has_error() const;
};

Problem make_problem(Problem::Severity sev, std::string code, std::string file, std::string message);

// Reads and resolves the label files `files` (by name, as list_folder gives them) of `scene`. With
// ErrorPolicy::Throw it stops at the first bad file; the problems found are in the result either way.
SceneResult scan_scene(ScanContext& ctx, const std::string& scene, const std::vector<FileEntry>& files);

// A scene is cached only when nothing in it may still change within the file system's timestamp resolution of our
// reads (git's "racy clean" problem): a file rewritten in the same clock tick as our read keeps its mtime and ctime.
bool is_racy(const SceneData& d, const std::vector<FileEntry>& files, int64_t scan_start_ns);

// Wall-clock time in ns, the clock file timestamps use.
int64_t now_ns();

}  // namespace airalign::data::detail
