// `airalign inspect`: the controller that validates a safetensors file, counts its tensors and, for a π³
// checkpoint, resolves its config (pi3/config_resolve.h) and checks its keys and shapes against the layout that
// config implies (pi3/layout.h). It builds no model and needs no libtorch (it is part of airalign_core, so the front
// binary answers at once on any file).
#pragma once

#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "airalign/io/safetensors_file.h"
#include "airalign/pi3/config_resolve.h"

namespace airalign::pipeline {

struct InspectResult {
  std::shared_ptr<io::SafetensorsFile> file;  // opened and fully validated
  // What `inspect --json` prints, without "tensors": file, valid, file_size, header_bytes, metadata, tensor_count,
  // elements, elements_by_dtype, and "pi3" when the file looks like a π³ checkpoint or a config was given.
  nlohmann::json report;
  nlohmann::json tensors;    // [{name, dtype, shape}] in file order
  pi3::ConfigReport config;  // when report["pi3"] has no "error"
  std::string pi3_error;     // why no config fits, when report["pi3"]["error"] is set
};

// Throws airalign::Error naming the file and the rule broken when it is not valid safetensors. `config`: a π³
// config JSON to check against the file (empty: the file's own, if any).
InspectResult inspect_file(const std::string& file, const std::string& config = "");

}  // namespace airalign::pipeline
