// `airalign data check`: everything that can be wrong with a PairUAV tree, collected rather than thrown: bad label
// files, missing or unreadable images, labels that break the closed form (docs/pairuav.md §3.2), duplicate pairs,
// scenes with missing ordered pairs or self-pairs, and the counts per split.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "airalign/data/labels.h"
#include "airalign/data/pairuav.h"

namespace airalign::data {

struct CheckOptions {
  int frames = kDefaultFrames;      // frames per scene for the closed form
  double heading_tolerance = 1e-6;  // degrees, circular (docs/pairuav.md §3.2: labels carry float noise)
  double range_tolerance = 1e-9;    // metres
  // Optional deeper look at each image (the CLI passes io::probe_image, which reads the header); throws
  // airalign::Error for a bad image. Empty: existence and readability only.
  std::function<void(const std::string& abs_path)> decode;
  IndexOptions index;  // cache, threads, progress; its error policy is forced to Collect
};

struct SplitReport {
  Split split = Split::Train;
  bool present = false;  // the split's label folder exists
  int64_t scenes = 0, images = 0, pairs = 0, labelled = 0;
  std::vector<Problem> problems;  // errors first, then warnings, each by file

  int64_t errors() const;
  int64_t warnings() const;
  std::map<std::string, int64_t> counts() const;  // problems by code
};

// Checks one split of `root`. A missing split folder or image folder is an error in the report, not an exception.
SplitReport check_split(const std::string& root, Split split, const CheckOptions& opts = {});

}  // namespace airalign::data
