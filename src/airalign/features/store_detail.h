// Internals shared by the store reader (store_read.cpp, no libtorch) and the writer (store.cpp). Not an API.
#pragma once

#include <cstdint>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "airalign/features/store_read.h"

namespace airalign::io {
class SafetensorsFile;
struct TensorEntry;
}  // namespace airalign::io

namespace airalign::features::detail {

std::string manifest_path(const std::string& dir);
std::string pairs_path(const std::string& dir);
// pairs.tsv text for a spec (rows sorted by pair_index, each with its shard name).
std::string pairs_tsv(const StoreSpec& s);
// The values of an I64 tensor (pair_index, skipped_pair_index) as a set.
std::set<int64_t> as_set(const std::vector<int64_t>& v);
// Throws unless the store dtype is "f16" or "f32".
void check_store_dtype(const std::string& d, const std::string& what);
// Validates one shard file against the spec; "" when it is complete and consistent (the file is then in *out).
std::string shard_problem(const std::string& dir, const StoreSpec& spec, const ShardPlan& plan,
                          std::shared_ptr<io::SafetensorsFile>* out = nullptr);
// SHA-256 over the shard's tensors in name order; `data` is the start of the data section.
std::string shard_content_sha256(const std::vector<io::TensorEntry>& tensors, const uint8_t* data);
std::string shard_content_sha256(const io::SafetensorsFile& f);
// "" when the shard's content checksum matches, else the problem (a build without OpenSSL cannot check).
std::string shard_content_problem(const io::SafetensorsFile& f);

}  // namespace airalign::features::detail
