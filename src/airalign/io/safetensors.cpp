#include "airalign/io/safetensors.h"

#include <ATen/ATen.h>
#include <torch/version.h>

#include <algorithm>
#include <cstring>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/json.h"

namespace airalign::io {

namespace {

// The dtypes libtorch has, both ways (the format names more: U16/U32/U64/F8... in libtorch 1.13 have no type).
constexpr std::pair<const char*, c10::ScalarType> kTorchTypes[] = {
    {"F64", c10::kDouble}, {"F32", c10::kFloat}, {"F16", c10::kHalf}, {"BF16", c10::kBFloat16}, {"I64", c10::kLong},
    {"I32", c10::kInt},    {"I16", c10::kShort}, {"I8", c10::kChar},  {"U8", c10::kByte},       {"BOOL", c10::kBool},
};

}  // namespace

c10::ScalarType safetensors_to_torch(const std::string& d, const std::string& context) {
  for (const auto& [name, type] : kTorchTypes)
    if (d == name) return type;
  if (safetensors_known_dtype(d))
    fail("{}: dtype {} is valid safetensors but not supported by airalign (libtorch {} has no such type)", context, d,
         TORCH_VERSION);
  fail("{}: unknown dtype \"{}\"", context, d);
}

std::string torch_to_safetensors(c10::ScalarType t) {
  for (const auto& [name, type] : kTorchTypes)
    if (t == type) return name;
  fail("safetensors: cannot store tensors of type {}", c10::toString(t));
}

at::Tensor tensor(const SafetensorsFile& file, const std::string& name) {
  const TensorEntry& e = file.entry(name);
  auto st = safetensors_to_torch(e.dtype, fmt::format("{}: tensor \"{}\"", file.path(), name));
  auto opts = at::TensorOptions().dtype(st);
  if (e.numel == 0) return at::empty(e.shape, opts);
  auto* p = const_cast<uint8_t*>(file.data(e));
  if (reinterpret_cast<uintptr_t>(p) % e.itemsize == 0) {
    auto self = file.shared_from_this();  // the mapping lives as long as any tensor that aliases it
    return at::from_blob(
        p, e.shape, [self](void*) {}, opts);
  }
  auto t = at::empty(e.shape, opts);
  std::memcpy(t.data_ptr(), p, e.end - e.begin);
  return t;
}

namespace {

struct Prepared {
  std::string header;                                       // length prefix + JSON + space padding
  std::vector<std::pair<std::string, at::Tensor>> tensors;  // in data order
};

// Orders tensors by item size (largest first) then name, so that every tensor starts at a multiple of its item
// size when the header is padded to 8 bytes, and builds the header.
Prepared prepare(const NamedTensors& tensors, const std::map<std::string, std::string>& metadata,
                 const std::string& ctx) {
  Prepared p;
  for (const auto& [name, t] : tensors) {
    if (name == "__metadata__") fail("{}: \"__metadata__\" cannot name a tensor", ctx);
    p.tensors.emplace_back(name, t);
  }
  std::sort(p.tensors.begin(), p.tensors.end(), [](const auto& a, const auto& b) {
    auto ia = a.second.element_size(), ib = b.second.element_size();
    return ia != ib ? ia > ib : a.first < b.first;
  });
  for (size_t i = 1; i < p.tensors.size(); ++i)
    if (p.tensors[i].first == p.tensors[i - 1].first)
      fail("{}: tensor name \"{}\" given twice", ctx, p.tensors[i].first);
  json h = json::object();
  if (!metadata.empty()) h["__metadata__"] = metadata;
  uint64_t pos = 0;
  for (const auto& [name, t] : p.tensors) {
    uint64_t nbytes = static_cast<uint64_t>(t.numel()) * static_cast<uint64_t>(t.element_size());
    h[name] = {{"dtype", torch_to_safetensors(t.scalar_type())},
               {"shape", t.sizes().vec()},
               {"data_offsets", {pos, pos + nbytes}}};
    pos += nbytes;
  }
  std::string js = h.dump();
  js.append((8 - js.size() % 8) % 8, ' ');
  uint64_t n = js.size();
  p.header.assign(reinterpret_cast<const char*>(&n), 8);
  p.header += js;
  return p;
}

template <typename Sink>
void emit(const Prepared& p, Sink&& sink) {
  sink(p.header.data(), p.header.size());
  for (const auto& [name, t] : p.tensors) {
    auto c = t.detach().to(at::kCPU).contiguous();
    sink(static_cast<const char*>(c.data_ptr()), static_cast<size_t>(c.numel()) * c.element_size());
  }
}

}  // namespace

std::string encode_safetensors(const NamedTensors& tensors, const std::map<std::string, std::string>& metadata) {
  std::string out;
  emit(prepare(tensors, metadata, "safetensors"), [&](const char* d, size_t n) { out.append(d, n); });
  return out;
}

void write_safetensors(const std::string& path, const NamedTensors& tensors,
                       const std::map<std::string, std::string>& metadata) {
  // Streamed tensor by tensor: a checkpoint can be several GB, so it is never built in memory.
  auto p = prepare(tensors, metadata, path);
  AtomicFile f(path);
  emit(p, [&](const char* d, size_t n) { f.stream().write(d, static_cast<std::streamsize>(n)); });
  f.commit();
}

}  // namespace airalign::io
