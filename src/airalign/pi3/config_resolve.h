// Where the π³ config of a checkpoint comes from (docs/pi3.md §9): --config, the checkpoint's own metadata, or the
// published π³'s for a file with exactly its layout; and what the tensor shapes and buffers confirm of it.
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "airalign/pi3/config.h"

namespace airalign::io {
class SafetensorsFile;
}

namespace airalign::pi3 {

// Where a config came from and what backs each of its values (docs/pi3.md §9).
struct ResolvedConfig {
  Pi3Config config;
  // "--config FILE", "checkpoint metadata (airalign_config)" or "published pi3 layout"
  std::string source;
  // Per config value (dotted key, e.g. "decoder.num_heads"): {"value", "source", "checked"}. source is "config
  // file", "checkpoint metadata", "published layout", "shapes" (read off tensor shapes) or "checkpoint buffers"
  // (image_mean / image_std); checked: whether the checkpoint's shapes or buffers confirm a given value.
  nlohmann::json origins;
};

// What `inspect` shows for a checkpoint: the resolution, or why there is none. Never throws for a file that merely
// cannot run without a config.
struct ConfigReport {
  bool resolved = false;
  ResolvedConfig result;             // when resolved
  std::vector<std::string> unknown;  // config values neither given nor fixed by the shapes (when not resolved)
  nlohmann::json origins;            // as ResolvedConfig::origins; "unknown" where nothing gives the value
  std::string problem;               // why it is not resolved: the message resolve_config would throw
};

// The π³ config to run `file` with, from the first of: `config_path` (--config), the checkpoint's __metadata__
// "airalign_config", the published π³ when the file holds exactly its keys and shapes. Anything else is refused
// with an airalign::Error that names the file, the values the shapes cannot fix and --config. The values the shapes
// do fix (dims, depths, register counts, patch size, grid, switches shown by which keys exist; head counts where
// q_norm shows the head dim) and the image_mean / image_std buffers are checked against the config used.
ResolvedConfig resolve_config(const std::string& config_path, const io::SafetensorsFile& file);
ConfigReport describe_config(const std::string& config_path, const io::SafetensorsFile& file);

// Whether the file holds exactly the published π³'s keys with their shapes (docs/pi3.md §6).
bool has_published_layout(const io::SafetensorsFile& file);

}  // namespace airalign::pi3
