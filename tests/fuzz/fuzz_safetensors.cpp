// libFuzzer target: a whole safetensors file (8-byte length prefix, JSON header, data section) through
// io::parse_safetensors, the validation SafetensorsFile::open runs. Any byte string must either parse or throw
// airalign::Error. A file that parses must satisfy what the reader promises its users (every tensor's bytes lie in
// the data section, sized by shape x itemsize, the ranges tile the data section), and re-encoding its tensors with
// encode_safetensors must give a file that parses to the same names, dtypes, shapes, bytes and metadata.
#include <ATen/ATen.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <map>
#include <string>
#include <string_view>

#include "airalign/common/error.h"
#include "airalign/io/safetensors.h"

namespace {

using airalign::io::SafetensorsHeader;

void check_invariants(const SafetensorsHeader& h, std::string_view bytes) {
  if (8 + h.header_len + h.data_size != bytes.size()) __builtin_trap();
  uint64_t covered = 0;
  for (const auto& e : h.tensors) {
    if (e.begin > e.end || e.end > h.data_size) __builtin_trap();
    if (e.numel * e.itemsize != e.end - e.begin) __builtin_trap();
    uint64_t numel = 1;
    for (int64_t d : e.shape) {
      if (d < 0) __builtin_trap();
      numel *= static_cast<uint64_t>(d);
    }
    if (numel != e.numel) __builtin_trap();
    covered += e.end - e.begin;
  }
  if (covered != h.data_size) __builtin_trap();  // no overlap and no hole: the ranges tile the data section
}

// Encoder round trip for files whose dtypes libtorch has (the writer stores only those).
void check_round_trip(const SafetensorsHeader& h, std::string_view bytes) {
  if (h.data_size > (1u << 20)) return;
  for (const auto& e : h.tensors)
    for (int64_t d : e.shape)
      if (d > (1 << 20)) return;  // libtorch's own limits on empty tensors with huge dims are not under test
  airalign::io::NamedTensors tensors;
  for (const auto& e : h.tensors) {
    c10::ScalarType st;
    try {
      st = airalign::io::safetensors_to_torch(e.dtype, "fuzz");
    } catch (const airalign::Error&) {
      return;
    }
    auto t = at::empty(e.shape, at::TensorOptions().dtype(st));
    if (e.end > e.begin) std::memcpy(t.data_ptr(), bytes.data() + 8 + h.header_len + e.begin, e.end - e.begin);
    tensors.emplace_back(e.name, t);
  }
  std::string again = airalign::io::encode_safetensors(tensors, h.metadata);
  auto h2 = airalign::io::parse_safetensors(again, "fuzz/reencoded.safetensors");
  if (h2.metadata != h.metadata || h2.tensors.size() != h.tensors.size()) __builtin_trap();
  std::map<std::string, const airalign::io::TensorEntry*> by_name;
  for (const auto& e : h2.tensors) by_name[e.name] = &e;
  for (const auto& e : h.tensors) {
    auto it = by_name.find(e.name);
    if (it == by_name.end()) __builtin_trap();
    const auto& f = *it->second;
    if (f.dtype != e.dtype || f.shape != e.shape || f.end - f.begin != e.end - e.begin) __builtin_trap();
    if (std::memcmp(bytes.data() + 8 + h.header_len + e.begin, again.data() + 8 + h2.header_len + f.begin,
                    e.end - e.begin) != 0)
      __builtin_trap();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string_view bytes(reinterpret_cast<const char*>(data), size);
  try {
    auto h = airalign::io::parse_safetensors(bytes, "fuzz/model.safetensors");
    check_invariants(h, bytes);
    try {
      check_round_trip(h, bytes);
    } catch (const airalign::Error&) {
      __builtin_trap();  // a file the reader accepts must be writable again
    }
  } catch (const airalign::Error&) {
  }
  return 0;
}
