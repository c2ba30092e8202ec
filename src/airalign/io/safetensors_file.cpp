#include "airalign/io/safetensors_file.h"

#include <fmt/format.h>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <numeric>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/json.h"

namespace airalign::io {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "safetensors data is little-endian");

namespace {

struct DTypeRow {
  const char* name;
  size_t itemsize;
};
// Every dtype the format names (safetensors 0.4+); the sub-byte float types have no whole-byte item size.
constexpr DTypeRow kDTypes[] = {
    {"BOOL", 1}, {"U8", 1},  {"I8", 1},   {"F8_E5M2", 1}, {"F8_E4M3", 1}, {"F8_E8M0", 1}, {"I16", 2},
    {"U16", 2},  {"F16", 2}, {"BF16", 2}, {"I32", 4},     {"U32", 4},     {"F32", 4},     {"F64", 8},
    {"I64", 8},  {"U64", 8}, {"C64", 8},  {"F4", 0},      {"F6_E2M3", 0}, {"F6_E3M2", 0},
};

}  // namespace

std::string format_shape(const std::vector<int64_t>& shape) {
  return fmt::format("[{}]", fmt::join(shape, ", "));
}

bool safetensors_known_dtype(const std::string& d) {
  return std::any_of(std::begin(kDTypes), std::end(kDTypes), [&](const DTypeRow& r) { return d == r.name; });
}

namespace {

uint64_t read_le64(const uint8_t* p) {
  uint64_t v = 0;
  std::memcpy(&v, p, 8);
  return v;
}

// A non-negative JSON integer as uint64, or a description of what is wrong with it.
bool as_u64(const json& v, uint64_t& out) {
  if (v.is_number_unsigned()) {
    out = v.get<uint64_t>();
    return true;
  }
  if (v.is_number_integer()) {
    int64_t s = v.get<int64_t>();
    if (s < 0) return false;
    out = static_cast<uint64_t>(s);
    return true;
  }
  return false;
}

}  // namespace

size_t safetensors_itemsize(const std::string& dtype) {
  for (const auto& r : kDTypes)
    if (dtype == r.name) return r.itemsize;
  return 0;
}

SafetensorsHeader parse_safetensors_header(std::string_view header, uint64_t file_size, const std::string& file) {
  SafetensorsHeader h;
  h.header_len = header.size();
  h.data_size = file_size - 8 - header.size();
  if (header.empty() || header.front() != '{')
    fail("{}: safetensors header must start with '{{' (is this a safetensors file?)", file);
  size_t end = header.find_last_not_of(' ');
  if (end == std::string_view::npos || header[end] != '}')
    fail("{}: safetensors header must be one JSON object padded only with trailing spaces", file);
  json j = parse_json_strict(header.substr(0, end + 1), file + ": safetensors header", JsonLimits{16});
  if (!j.is_object()) fail("{}: safetensors header is not a JSON object", file);

  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& name = it.key();
    const json& v = it.value();
    if (name == "__metadata__") {
      if (!v.is_object()) fail("{}: __metadata__ must be an object of strings, got {}", file, v.type_name());
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string())
          fail("{}: __metadata__ value of \"{}\" must be a string, got {}", file, m.key(), m.value().type_name());
        h.metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    auto ctx = fmt::format("{}: tensor \"{}\"", file, name);
    if (!v.is_object()) fail("{}: header entry must be an object, got {}", ctx, v.type_name());
    TensorEntry e;
    e.name = name;
    auto dt = v.find("dtype");
    if (dt == v.end()) fail("{}: missing \"dtype\"", ctx);
    if (!dt->is_string()) fail("{}: \"dtype\" must be a string, got {}", ctx, dt->dump());
    e.dtype = dt->get<std::string>();
    if (!safetensors_known_dtype(e.dtype)) fail("{}: unknown dtype \"{}\"", ctx, e.dtype);
    e.itemsize = safetensors_itemsize(e.dtype);
    if (e.itemsize == 0) fail("{}: dtype {} (sub-byte packed) is not supported by airalign", ctx, e.dtype);

    auto sh = v.find("shape");
    if (sh == v.end()) fail("{}: missing \"shape\"", ctx);
    if (!sh->is_array()) fail("{}: \"shape\" must be a list of non-negative integers, got {}", ctx, sh->dump());
    uint64_t numel = 1;
    bool overflow = false;
    for (const auto& d : *sh) {
      uint64_t dim = 0;
      if (!as_u64(d, dim) || dim > static_cast<uint64_t>(INT64_MAX))
        fail("{}: shape {} has a dimension that is not a non-negative integer", ctx, sh->dump());
      e.shape.push_back(static_cast<int64_t>(dim));
      if (__builtin_mul_overflow(numel, dim, &numel)) overflow = true;
    }
    if (overflow) fail("{}: shape {} overflows the element count", ctx, sh->dump());
    e.numel = numel;

    auto off = v.find("data_offsets");
    if (off == v.end()) fail("{}: missing \"data_offsets\"", ctx);
    if (!off->is_array() || off->size() != 2)
      fail("{}: \"data_offsets\" must be a list of exactly two non-negative integers, got {}", ctx, off->dump());
    if (!as_u64((*off)[0], e.begin) || !as_u64((*off)[1], e.end))
      fail("{}: \"data_offsets\" {} must be non-negative integers", ctx, off->dump());
    if (e.begin > e.end) fail("{}: data_offsets {} has begin > end", ctx, off->dump());
    // Other fields are ignored, as the reference implementation does.

    uint64_t nbytes = 0;
    if (__builtin_mul_overflow(numel, static_cast<uint64_t>(e.itemsize), &nbytes))
      fail("{}: shape {} x {} bytes overflows", ctx, sh->dump(), e.itemsize);
    if (nbytes != e.end - e.begin)
      fail("{}: shape {} of {} needs {} bytes but data_offsets [{}, {}] span {} bytes (wrong shape or offsets)", ctx,
           sh->dump(), e.dtype, nbytes, e.begin, e.end, e.end - e.begin);
    if (e.end > h.data_size)
      fail("{}: data_offsets [{}, {}] run past the end of the data section ({} bytes)", ctx, e.begin, e.end,
           h.data_size);
    h.tensors.push_back(std::move(e));
  }

  // Ranges: sorted by start, each must begin where the previous one ended (no overlap, no hole).
  std::vector<const TensorEntry*> order;
  for (const auto& e : h.tensors)
    if (e.end > e.begin) order.push_back(&e);
  std::sort(order.begin(), order.end(), [](const TensorEntry* a, const TensorEntry* b) {
    return a->begin != b->begin ? a->begin < b->begin : a->end < b->end;
  });
  uint64_t pos = 0;
  const TensorEntry* prev = nullptr;
  for (const TensorEntry* e : order) {
    if (e->begin < pos)
      fail("{}: tensor \"{}\": data_offsets [{}, {}] overlap tensor \"{}\" [{}, {}]", file, e->name, e->begin, e->end,
           prev->name, prev->begin, prev->end);
    if (e->begin > pos)
      fail("{}: tensor \"{}\": bytes [{}, {}) of the data section belong to no tensor (safetensors forbids holes)",
           file, e->name, pos, e->begin);
    pos = e->end;
    prev = e;
  }
  if (pos != h.data_size)
    fail("{}: the data section has {} bytes but the tensors cover only {} (trailing bytes belong to no tensor)", file,
         h.data_size, pos);
  return h;
}

uint64_t safetensors_header_length(std::string_view prefix, uint64_t file_size, const std::string& file) {
  if (file_size < 8 || prefix.size() < 8)
    fail("{}: file is {} bytes, too short for the 8-byte safetensors header length (truncated?)", file, file_size);
  uint64_t n = read_le64(reinterpret_cast<const uint8_t*>(prefix.data()));
  if (n > kMaxSafetensorsHeader)
    fail("{}: header length {} exceeds the {} byte bound (corrupt or not a safetensors file)", file, n,
         kMaxSafetensorsHeader);
  if (n > file_size - 8)
    fail("{}: header length {} runs past the end of the file ({} bytes; truncated?)", file, n, file_size);
  return n;
}

SafetensorsHeader parse_safetensors(std::string_view file_bytes, const std::string& file) {
  uint64_t n = safetensors_header_length(file_bytes.substr(0, 8), file_bytes.size(), file);
  return parse_safetensors_header(file_bytes.substr(8, n), file_bytes.size(), file);
}

std::shared_ptr<SafetensorsFile> SafetensorsFile::open(const std::string& path) {
  std::shared_ptr<SafetensorsFile> f(new SafetensorsFile());
  f->path_ = path;
  // O_NONBLOCK: opening a FIFO must not wait for a writer (it is refused as not a regular file just below);
  // the flag changes nothing for regular files.
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) fail("{}: cannot open: {}", path, std::strerror(errno));
  struct FdCloser {
    int fd;
    ~FdCloser() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) fail("{}: cannot stat: {}", path, std::strerror(errno));
  if (!S_ISREG(st.st_mode)) fail("{}: not a regular file", path);
  f->file_size_ = static_cast<uint64_t>(st.st_size);
  char len_bytes[8];
  bool has_len = f->file_size_ >= 8;
  if (has_len && ::pread(fd, len_bytes, 8, 0) != 8) fail("{}: cannot read the header length", path);
  uint64_t n = safetensors_header_length(std::string_view(len_bytes, has_len ? 8 : 0), f->file_size_, path);
  std::string header(n, '\0');
  size_t got = 0;
  while (got < n) {
    ssize_t r = ::pread(fd, header.data() + got, n - got, static_cast<off_t>(8 + got));
    if (r <= 0) fail("{}: cannot read the header: {}", path, r < 0 ? std::strerror(errno) : "unexpected end");
    got += static_cast<size_t>(r);
  }
  f->header_ = parse_safetensors_header(header, f->file_size_, path);
  for (size_t i = 0; i < f->header_.tensors.size(); ++i) f->index_[f->header_.tensors[i].name] = i;

  f->map_len_ = static_cast<size_t>(f->file_size_);
  // Private writable mapping: pages stay shared with the page cache until written; a stray write can never reach
  // the file, and tensors aliasing the mapping behave like ordinary (writable) tensors.
  void* m = ::mmap(nullptr, f->map_len_, PROT_READ | PROT_WRITE, MAP_PRIVATE, fd, 0);
  if (m == MAP_FAILED) fail("{}: mmap failed: {}", path, std::strerror(errno));
  f->map_ = m;
  f->data_ = static_cast<const uint8_t*>(m) + 8 + n;
  return f;
}

namespace {
// Pages in [p, p + len) of a mapping: MADV_POPULATE_READ (Linux 5.14+), else one read per page (the mapping is
// private, so reading never copies a page).
void populate(const uint8_t* p, size_t len) {
  if (len == 0) return;
#ifdef MADV_POPULATE_READ
  if (::madvise(const_cast<uint8_t*>(p), len, MADV_POPULATE_READ) == 0) return;
#endif
  const long page = ::sysconf(_SC_PAGESIZE);
  const auto* b = static_cast<const volatile uint8_t*>(p);
  uint8_t sink = 0;
  for (size_t off = 0; off < len; off += static_cast<size_t>(page)) sink ^= b[off];
  (void)sink;
}
}  // namespace

double SafetensorsFile::prefault() const {
  const auto t0 = std::chrono::steady_clock::now();
  if (map_ && map_len_ > 0) populate(static_cast<const uint8_t*>(map_), map_len_);
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double SafetensorsFile::prefault(std::vector<std::pair<uint64_t, uint64_t>> ranges) const {
  const auto t0 = std::chrono::steady_clock::now();
  if (map_ && map_len_ > 0) {
    const auto page = static_cast<uint64_t>(::sysconf(_SC_PAGESIZE));
    const auto* base = static_cast<const uint8_t*>(map_);
    const auto data_start = static_cast<uint64_t>(data_ - base);
    // Mapping offsets, widened to whole pages, sorted and merged so no page is asked for twice.
    for (auto& [b, e] : ranges) {
      b = std::min<uint64_t>(data_start + b, map_len_) / page * page;
      e = std::min<uint64_t>((data_start + e + page - 1) / page * page, map_len_);
    }
    std::sort(ranges.begin(), ranges.end());
    uint64_t cur_b = 0, cur_e = 0;
    for (const auto& [b, e] : ranges) {
      if (b > cur_e) {
        populate(base + cur_b, cur_e - cur_b);
        cur_b = b;
      }
      cur_e = std::max(cur_e, e);
    }
    populate(base + cur_b, cur_e - cur_b);
  }
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

uint64_t SafetensorsFile::release(uint64_t begin, uint64_t end) const {
  if (!map_ || end <= begin) return 0;
  const auto page = static_cast<uint64_t>(::sysconf(_SC_PAGESIZE));
  const auto* base = static_cast<const uint8_t*>(map_);
  const auto data_start = static_cast<uint64_t>(data_ - base);
  const uint64_t b = (data_start + begin + page - 1) / page * page;
  const uint64_t e = std::min<uint64_t>(data_start + end, map_len_) / page * page;
  if (e <= b) return 0;
  // The mapping is private and these pages were only read: dropping them loses nothing.
  if (::madvise(const_cast<uint8_t*>(base) + b, e - b, MADV_DONTNEED) != 0) return 0;
  return e - b;
}

SafetensorsFile::~SafetensorsFile() {
  if (map_) ::munmap(map_, map_len_);
}

const TensorEntry* SafetensorsFile::find(const std::string& name) const {
  auto it = index_.find(name);
  return it == index_.end() ? nullptr : &header_.tensors[it->second];
}

const TensorEntry& SafetensorsFile::entry(const std::string& name) const {
  const TensorEntry* e = find(name);
  if (!e) fail("{}: no tensor named \"{}\"", path_, name);
  return *e;
}

namespace {

template <typename T>
std::vector<T> copy_values(const SafetensorsFile& f, const std::string& name, const char* dtype) {
  const TensorEntry& e = f.entry(name);
  if (e.dtype != dtype) fail("{}: tensor \"{}\" is {}, expected {}", f.path(), name, e.dtype, dtype);
  std::vector<T> out(static_cast<size_t>(e.numel));
  if (!out.empty()) std::memcpy(out.data(), f.data(e), out.size() * sizeof(T));
  return out;
}

}  // namespace

std::vector<int64_t> SafetensorsFile::values_i64(const std::string& name) const {
  return copy_values<int64_t>(*this, name, "I64");
}

std::vector<double> SafetensorsFile::values_f64(const std::string& name) const {
  return copy_values<double>(*this, name, "F64");
}

}  // namespace airalign::io
