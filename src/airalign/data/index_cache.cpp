// The index cache: one little-endian binary file per split, checksummed, with a format version. Whatever is wrong
// with it (old version, other split or root, truncation, bit rot) makes it "no cache": the data is rescanned.
#include "airalign/data/index_cache.h"

#include <cstring>

namespace airalign::data::detail {

namespace {

constexpr char kMagic[] = "AIRALIGN-PAIRUAV-INDEX\n";
constexpr size_t kMagicLen = sizeof(kMagic) - 1;
// Bump whenever the format or what a scan records changes (so old caches are rebuilt, never misread).
constexpr uint32_t kVersion = 1;

// A label file's name as the folder listing gives it (not hidden, ends in ".json", one path component): the index
// takes its stem and builds its path from it, so a cache naming anything else is damaged, not trusted.
bool is_listed_label_name(const std::string& name) {
  constexpr std::string_view kSuffix = ".json";
  return name.size() > kSuffix.size() && name[0] != '.' &&
         name.compare(name.size() - kSuffix.size(), kSuffix.size(), kSuffix) == 0 &&
         name.find_first_of(std::string_view("/\0", 2)) == std::string::npos;
}

class Writer {
 public:
  void u8(uint8_t v) { s_.push_back(static_cast<char>(v)); }
  void u32(uint32_t v) {
    for (int i = 0; i < 4; ++i) s_.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  }
  void u64(uint64_t v) {
    for (int i = 0; i < 8; ++i) s_.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  }
  void i64(int64_t v) { u64(static_cast<uint64_t>(v)); }
  void f64(double v) {
    uint64_t b;
    std::memcpy(&b, &v, 8);
    u64(b);
  }
  void str(const std::string& v) {
    u32(static_cast<uint32_t>(v.size()));
    s_.append(v);
  }
  std::string& bytes() { return s_; }

 private:
  std::string s_;
};

class Reader {
 public:
  Reader(const char* p, const char* end) : p_(p), end_(end) {}
  bool ok() const { return ok_; }
  size_t left() const { return static_cast<size_t>(end_ - p_); }
  bool need(size_t n) {
    if (!ok_ || left() < n) ok_ = false;
    return ok_;
  }
  uint8_t u8() { return need(1) ? static_cast<uint8_t>(*p_++) : 0; }
  uint32_t u32() {
    if (!need(4)) return 0;
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(static_cast<uint8_t>(*p_++)) << (8 * i);
    return v;
  }
  uint64_t u64() {
    if (!need(8)) return 0;
    uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v |= static_cast<uint64_t>(static_cast<uint8_t>(*p_++)) << (8 * i);
    return v;
  }
  int64_t i64() { return static_cast<int64_t>(u64()); }
  double f64() {
    uint64_t b = u64();
    double v;
    std::memcpy(&v, &b, 8);
    return v;
  }
  std::string str() {
    uint32_t n = u32();
    if (!need(n)) return {};
    std::string s(p_, n);
    p_ += n;
    return s;
  }
  // A count of records of at least `min_bytes` each: refuse counts the remaining bytes cannot hold (no huge
  // allocation from a damaged count).
  uint64_t count(size_t min_bytes) {
    uint64_t n = u64();
    if (ok_ && n > left() / (min_bytes ? min_bytes : 1)) ok_ = false;
    return ok_ ? n : 0;
  }

 private:
  const char* p_;
  const char* end_;
  bool ok_ = true;
};

}  // namespace

uint64_t fnv1a(const void* data, size_t n, uint64_t h) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 0x100000001b3ull;
  }
  return h;
}

std::string encode_cache(const CacheHeader& h, const std::vector<const SceneData*>& scenes) {
  Writer w;
  w.bytes().append(kMagic, kMagicLen);
  w.u32(kVersion);
  w.u8(h.split == Split::Train ? 0 : 1);
  w.str(h.image_root);
  w.str(h.root_key);
  w.u64(scenes.size());
  for (const SceneData* s : scenes) {
    w.str(s->name);
    w.u64(s->fp.files);
    w.u64(s->fp.bytes);
    w.u64(s->fp.hash);
    w.u64(s->dirs.size());
    for (const auto& d : s->dirs) {
      w.str(d.rel);
      w.u8(d.exists ? 1 : 0);
      w.i64(d.mtime_ns);
      w.i64(d.ctime_ns);
    }
    w.u64(s->images.size());
    for (const auto& im : s->images) w.str(im);
    w.u64(s->ids.size());
    for (const auto& id : s->ids) w.str(id);
    w.u64(s->pairs.size());
    for (const auto& p : s->pairs) {
      w.str(p.file);
      w.u32(p.image_a);
      w.u32(p.image_b);
      w.u8(p.has_label ? 1 : 0);
      w.f64(p.heading);
      w.f64(p.range);
      w.u32(p.group_id);
      w.u32(p.json_id);
    }
  }
  auto& b = w.bytes();
  w.u64(fnv1a(b.data(), b.size()));
  return std::move(b);
}

std::optional<std::vector<SceneData>> decode_cache(std::string_view bytes, const CacheHeader& expect,
                                                   std::string* why) {
  auto bad = [&](const char* reason) -> std::optional<std::vector<SceneData>> {
    if (why) *why = reason;
    return std::nullopt;
  };
  if (bytes.size() < kMagicLen + 4 + 8 || std::memcmp(bytes.data(), kMagic, kMagicLen) != 0)
    return bad("not an airalign index cache");
  Reader tail(bytes.data() + bytes.size() - 8, bytes.data() + bytes.size());
  if (tail.u64() != fnv1a(bytes.data(), bytes.size() - 8)) return bad("checksum mismatch (damaged file)");
  Reader r(bytes.data() + kMagicLen, bytes.data() + bytes.size() - 8);
  if (r.u32() != kVersion) return bad("written by another version of airalign");
  Split split = r.u8() == 0 ? Split::Train : Split::Test;
  if (split != expect.split) return bad("made for the other split");
  if (r.str() != expect.image_root) return bad("made for another image folder");
  if (r.str() != expect.root_key) return bad("made for another data root");
  std::vector<SceneData> scenes(r.count(4 + 8 * 5));
  for (auto& s : scenes) {
    s.name = r.str();
    s.fp.files = r.u64();
    s.fp.bytes = r.u64();
    s.fp.hash = r.u64();
    s.dirs.resize(r.count(4 + 1 + 16));
    for (auto& d : s.dirs) {
      d.rel = r.str();
      d.exists = r.u8() != 0;
      d.mtime_ns = r.i64();
      d.ctime_ns = r.i64();
    }
    s.images.resize(r.count(4));
    for (auto& im : s.images) im = r.str();
    s.ids.resize(r.count(4));
    for (auto& id : s.ids) id = r.str();
    s.pairs.resize(r.count(4 + 4 + 4 + 1 + 16 + 8));
    for (auto& p : s.pairs) {
      p.file = r.str();
      p.image_a = r.u32();
      p.image_b = r.u32();
      p.has_label = r.u8() != 0;
      p.heading = r.f64();
      p.range = r.f64();
      p.group_id = r.u32();
      p.json_id = r.u32();
      auto in = [](uint32_t id, size_t n) { return id < n; };
      auto in_or_none = [](uint32_t id, size_t n) { return id == kNoId || id < n; };
      if (!in(p.image_a, s.images.size()) || !in(p.image_b, s.images.size()) || !in_or_none(p.group_id, s.ids.size()) ||
          !in_or_none(p.json_id, s.ids.size()) || !is_listed_label_name(p.file))
        return bad("damaged record");
    }
    if (!r.ok()) return bad("truncated");
  }
  if (!r.ok() || r.left() != 0) return bad("truncated or trailing bytes");
  return scenes;
}

}  // namespace airalign::data::detail
