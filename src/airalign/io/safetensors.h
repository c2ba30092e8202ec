// safetensors with libtorch: tensors of a SafetensorsFile (io/safetensors_file.h, the torch-free reader) and the
// writer. Writer: tensors sorted by item size then name (keeps every tensor aligned for zero-copy reads), header
// padded with spaces to 8 bytes, written atomically (temp file + fsync + rename).
#pragma once

#include <ATen/core/Tensor.h>

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "airalign/io/safetensors_file.h"

namespace airalign::io {

// The libtorch scalar type of a dtype name; throws if the dtype has none (U16/U32/U64/F8 in libtorch 1.13).
c10::ScalarType safetensors_to_torch(const std::string& dtype, const std::string& context);
std::string torch_to_safetensors(c10::ScalarType t);

using NamedTensors = std::vector<std::pair<std::string, at::Tensor>>;

// A CPU tensor with the entry's dtype and shape. Zero-copy (aliases the mapping, which stays alive as long as the
// tensor does) when the data is aligned for its dtype, else a copy.
at::Tensor tensor(const SafetensorsFile& file, const std::string& name);

// Writes tensors (any device; moved to CPU, made contiguous) atomically. Names must be unique.
void write_safetensors(const std::string& path, const NamedTensors& tensors,
                       const std::map<std::string, std::string>& metadata = {});

// Encodes a safetensors file into memory (used by the writer and by tests that craft malformed files).
std::string encode_safetensors(const NamedTensors& tensors, const std::map<std::string, std::string>& metadata = {});

}  // namespace airalign::io
