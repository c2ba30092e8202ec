// safetensors (https://github.com/huggingface/safetensors): the reader, without libtorch (io/safetensors.h adds
// tensors and the writer).
//
// Reader: a checkpoint comes from the internet, so the whole header is validated before any tensor byte is
// touched: the 8-byte length fits the file and a 100 MB bound; the header is strict JSON (one object, trailing
// space padding only, bounded nesting, no duplicate names); every entry has a known dtype, non-negative integer
// dims and two non-negative integer data_offsets with begin <= end; element count x itemsize (overflow-checked)
// equals end - begin; every range lies in the data section; ranges neither overlap nor leave holes (the format
// forbids both); __metadata__ is an object of strings. Data is memory-mapped (copy-on-write) and tensors alias
// the mapping where their alignment allows (zero-copy), so a 3.8 GB checkpoint is never copied on load.
//
// Nothing here needs libtorch, so the commands that only read files (inspect, eval) run without loading it.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace airalign::io {

inline constexpr uint64_t kMaxSafetensorsHeader = 100'000'000;  // bytes

struct TensorEntry {
  std::string name;
  std::string dtype;  // as written in the file: "F32", "BF16", ...
  std::vector<int64_t> shape;
  uint64_t begin = 0, end = 0;  // offsets inside the data section
  uint64_t numel = 0;
  size_t itemsize = 0;
};

struct SafetensorsHeader {
  std::vector<TensorEntry> tensors;  // in header order
  std::map<std::string, std::string> metadata;
  uint64_t header_len = 0;
  uint64_t data_size = 0;  // file size - 8 - header_len
};

// Item size of a safetensors dtype name, 0 if the name is unknown. Bit-packed sub-byte types report 0 too.
size_t safetensors_itemsize(const std::string& dtype);
// A shape as libtorch prints one: "[2, 3]", "[]" for a scalar.
std::string format_shape(const std::vector<int64_t>& shape);
// Whether the format names this dtype (whether or not libtorch has it).
bool safetensors_known_dtype(const std::string& dtype);

// Validates the header (bytes after the 8-byte length) against the file size. `file` names the file in errors.
SafetensorsHeader parse_safetensors_header(std::string_view header, uint64_t file_size, const std::string& file);
// Validates the 8-byte little-endian header length (`prefix`, the file's first min(8, size) bytes) against the
// file size and the 100 MB bound; returns the header length. SafetensorsFile::open uses it before reading the header.
uint64_t safetensors_header_length(std::string_view prefix, uint64_t file_size, const std::string& file);
// The whole validation of open() for a file held in memory: length prefix, then header against the byte count.
SafetensorsHeader parse_safetensors(std::string_view file_bytes, const std::string& file);

class SafetensorsFile : public std::enable_shared_from_this<SafetensorsFile> {
 public:
  // Opens and validates the whole file; throws airalign::Error naming the file, the tensor and the rule.
  static std::shared_ptr<SafetensorsFile> open(const std::string& path);
  ~SafetensorsFile();
  SafetensorsFile(const SafetensorsFile&) = delete;
  SafetensorsFile& operator=(const SafetensorsFile&) = delete;

  const std::string& path() const { return path_; }
  uint64_t file_size() const { return file_size_; }
  const SafetensorsHeader& header() const { return header_; }
  const std::vector<TensorEntry>& tensors() const { return header_.tensors; }
  const std::map<std::string, std::string>& metadata() const { return header_.metadata; }
  const TensorEntry* find(const std::string& name) const;
  const TensorEntry& entry(const std::string& name) const;  // throws if absent
  bool contains(const std::string& name) const { return find(name) != nullptr; }

  // (Tensors of a file: io::tensor in io/safetensors.h, with libtorch; this reader declares nothing libtorch defines.)
  // Whether `p` points into this file's mapping (a zero-copy tensor).
  bool aliases_mapping(const void* p) const {
    auto* b = static_cast<const uint8_t*>(map_);
    return map_ && static_cast<const uint8_t*>(p) >= b && static_cast<const uint8_t*>(p) < b + map_len_;
  }
  // Raw bytes of a tensor's data.
  const uint8_t* data(const TensorEntry& e) const { return data_ + e.begin; }
  // Maps every page of the data into this process now (MADV_POPULATE_READ, else one read per page), so that
  // tensors aliasing the mapping do not fault pages in, one by one, during the first forward pass. Reads the file
  // from disk if the page cache does not hold it. Returns the seconds it took.
  double prefault() const;
  // The same for some ranges [begin, end) of the data section only (TensorEntry offsets; merged, page-aligned).
  double prefault(std::vector<std::pair<uint64_t, uint64_t>> ranges) const;
  // Drops this process's pages of the data-section range [begin, end) (whole pages inside it only, so no other
  // tensor's bytes): after a tensor was converted to a copy, its file pages need not stay resident. Reading the
  // range again pages it back in from the file. Returns the bytes released.
  uint64_t release(uint64_t begin, uint64_t end) const;
  // A tensor's elements, copied out (any alignment); throws naming the file and tensor unless its dtype is I64 / F64.
  std::vector<int64_t> values_i64(const std::string& name) const;
  std::vector<double> values_f64(const std::string& name) const;

 private:
  SafetensorsFile() = default;
  std::string path_;
  uint64_t file_size_ = 0;
  SafetensorsHeader header_;
  std::map<std::string, size_t> index_;
  void* map_ = nullptr;
  size_t map_len_ = 0;
  const uint8_t* data_ = nullptr;
};

}  // namespace airalign::io
