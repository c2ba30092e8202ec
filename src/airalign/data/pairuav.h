// The PairUAV index every later command shares (extraction, training, prediction, `data check`): the pairs of one
// split in the official row order (docs/pairuav.md §5), their resolved image paths (docs/pairuav.md §2) and their
// labels.
//
// Layout under ROOT (docs/pairuav.md §2):
//   train/<scene>/<fa>_<fb>.json + train_tour/<scene>/image-XX.jpeg   (tours/ is an alias of train_tour/)
//   test/<group>/<NNNN>.json    + test_tour/<id>.webp
// Scanning 2M small JSON files is slow, so the index is cached next to the data (ROOT/.airalign-index-<split>.bin,
// else under $XDG_CACHE_HOME/airalign) and re-read per scene folder only when its files changed.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "airalign/types.h"

namespace airalign::data {

using airalign::parse_split;  // "train" | "test"; a UsageError for anything else (airalign/types.h)
using airalign::Split;
inline std::string split_name(Split s) {
  return to_string(s);
}

struct Pair {
  int64_t index = 0;      // row in the split's official order (docs/pairuav.md §5) = row of result.txt
  std::string scene;      // folder under train/ or test/ (train: building id, test: group); "." = the split folder
  std::string json_path;  // relative to ROOT, e.g. "train/0839/01_33.json"
  std::string image_a, image_b;  // resolved, relative to ROOT, e.g. "train_tour/0839/image-01.jpeg"
  bool has_label = false;
  double heading = 0.0, range = 0.0;  // heading_num (degrees), range_num (metres) when has_label
  int frame_a = 0, frame_b = 0;       // frame numbers from "image-XX" names; 0 when the name has none (test ids)

  // D = step(frame_b) - step(frame_a) (docs/pairuav.md §3.2) when both frames are known.
  std::optional<int64_t> offset() const;
};

// A problem found while scanning. With ErrorPolicy::Throw the first error is thrown (airalign::Error, text()).
struct Problem {
  enum class Severity { Error, Warning };
  Severity severity = Severity::Error;
  std::string code;     // bad_json, bad_label, missing_image, unreadable_file, ignored_file, ... (stable names)
  std::string file;     // the file or folder concerned (ROOT-joined path)
  std::string message;  // starts with `file`
  const std::string& text() const { return message; }
  bool is_error() const { return severity == Severity::Error; }
};

enum class ErrorPolicy {
  Throw,    // the first bad label file / missing image (scene folders in order, then file names) is an Error
  Collect,  // every problem goes to PairIndex::problems; bad files are left out of the pairs (`data check`)
};

enum class CacheMode {
  Auto,     // reuse the cache for unchanged scene folders, rescan the others, write it back when it changed
  Refresh,  // rescan everything and write a fresh cache
  Off,      // neither read nor write a cache
};

enum class SubsampleMode {
  Uniform,   // K pairs per scene uniformly at random (seeded)
  Balanced,  // K pairs per scene spread evenly over the frame offset D (near-equal count per D value)
};
// "uniform" | "balanced" (the --subsample values); anything else is a UsageError naming the value.
SubsampleMode parse_subsample_mode(const std::string& text);
const char* subsample_mode_name(SubsampleMode m);

struct IndexOptions {
  std::vector<std::string> scenes;  // keep only these scene folders (empty: all); an unknown name is an error
  int64_t pairs_per_scene = 0;      // K > 0: subsample K pairs per scene (all when a scene has fewer)
  SubsampleMode subsample = SubsampleMode::Uniform;
  uint64_t seed = 0;
  CacheMode cache = CacheMode::Auto;
  std::string cache_dir;  // where the cache lives; empty: ROOT, falling back to $XDG_CACHE_HOME/airalign (or
                          // ~/.cache/airalign) when ROOT is read-only, else no cache (logged)
  int threads = 0;        // scan threads; 0: the pool's default (common/parallel.h: the cores, at most 16)
  bool progress = true;   // progress bar / log lines while scanning (only for scans big enough to notice)
  ErrorPolicy errors = ErrorPolicy::Throw;
};

struct IndexStats {
  int64_t scenes_total = 0;       // scene folders in the split
  int64_t scenes_from_cache = 0;  // taken from the cache unchanged
  int64_t scenes_scanned = 0;     // (re)read
  int64_t json_files_read = 0;    // label files opened and parsed by this load
  std::string cache_path;         // the cache file read or written ("" when none)
  bool cache_written = false;
  double seconds = 0.0;
};

struct PairIndex {
  Split split = Split::Train;
  std::string root;                 // ROOT as given
  std::string image_root;           // "train_tour", "tours" or "test_tour"
  std::vector<Pair> pairs;          // ascending index (official order), after scene selection and subsampling
  std::vector<std::string> scenes;  // scene folders holding the pairs above, in official folder order
  int64_t total_pairs = 0;          // pairs of the whole split (the row count of the official order)
  std::vector<Problem> problems;    // ErrorPolicy::Collect: everything found (errors first by file order)
  IndexStats stats;

  std::string path(const std::string& rel) const;  // ROOT-joined path of a relative one (image_a, json_path)
  std::vector<std::string> images() const;         // distinct image paths of `pairs`, sorted
  int64_t error_count() const;
};

// Builds (or reads from the cache) the index of one split under `root` and applies opts.scenes and
// opts.pairs_per_scene. Throws airalign::Error for a missing layout and, with ErrorPolicy::Throw, for the first bad
// label file or missing image, naming the file and the field.
PairIndex load_pair_index(const std::string& root, Split split, const IndexOptions& opts = {});

// Keeps the pairs of `scenes` only (an unknown scene is an error); pair.index is unchanged.
void select_scenes(PairIndex& index, const std::vector<std::string>& scenes);

// Keeps at most k pairs per scene (k <= 0: no-op), in official order; pair.index is unchanged. Deterministic for a
// seed and independent of which other scenes are present (each scene draws from its own seeded stream). Balanced
// needs each pair's offset D: from the frame numbers, else from range_num (D = -2 range); it fails when neither is
// known (test ids without labels).
void subsample_pairs(PairIndex& index, int64_t k, SubsampleMode mode, uint64_t seed);

// The row-order key of docs/pairuav.md §5 (as the starter kit computes it): the numeric value of the first run of ASCII
// digits (no digits: after every number), then the string.
bool official_key_less(const std::string& a, const std::string& b);

}  // namespace airalign::data
