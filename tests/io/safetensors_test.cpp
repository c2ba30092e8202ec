// safetensors reader/writer: round trips, zero-copy, and one test per malformed-file rule, each failing with its
// own message that names the file (and the tensor, where there is one).
#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cstring>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/io/safetensors.h"
#include "test_util.h"

namespace airalign::io {
namespace {

std::string craft(const std::string& header, const std::string& data) {
  std::string h = header;
  uint64_t n = h.size();
  std::string out(reinterpret_cast<const char*>(&n), 8);
  return out + h + data;
}

std::string write_tmp(const test::TempDir& d, const std::string& name, const std::string& bytes) {
  auto p = d.str(name);
  test::write_file(p, bytes);
  return p;
}

// Expects open() to fail with a message containing every `needles` entry and the file path, and the in-memory
// reader (parse_safetensors, what the fuzzer drives) to fail on the same bytes with the same message.
void expect_rejected(const std::string& bytes, std::vector<std::string> needles) {
  test::TempDir d;
  auto p = write_tmp(d, "bad.safetensors", bytes);
  std::string m;
  try {
    SafetensorsFile::open(p);
    ADD_FAILURE() << "accepted a malformed file; expected: " << needles[0];
  } catch (const Error& e) {
    m = e.what();
    EXPECT_NE(m.find(p), std::string::npos) << "message does not name the file: " << m;
    for (const auto& n : needles) EXPECT_NE(m.find(n), std::string::npos) << "missing '" << n << "' in: " << m;
  }
  try {
    parse_safetensors(bytes, p);
    ADD_FAILURE() << "parse_safetensors accepted what open() refused: " << m;
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), m);
  }
}

const std::string k8(8, '\0');  // 8 data bytes

TEST(Safetensors, RoundTripAllDtypesAndMetadata) {
  test::TempDir d;
  NamedTensors ts = {
      {"f64", at::arange(6, at::kDouble).reshape({2, 3}) / 7.0},
      {"f32", at::randn({3, 4})},
      {"f16", at::randn({5}).to(at::kHalf)},
      {"bf16", at::randn({2, 2}).to(at::kBFloat16)},
      {"i64", at::arange(-3, 3, at::kLong)},
      {"i32", at::arange(4, at::kInt)},
      {"u8", at::arange(7, at::kByte)},
      {"bool", at::arange(3, at::kLong).remainder(2).to(at::kBool)},
      {"scalar", at::scalar_tensor(3.5, at::kFloat)},
      {"empty", at::empty({0, 3}, at::kFloat)},
  };
  auto path = d.str("a.safetensors");
  write_safetensors(path, ts, {{"k", "v"}, {"note", "ü"}});
  auto f = SafetensorsFile::open(path);
  EXPECT_EQ(f->tensors().size(), ts.size());
  EXPECT_EQ(f->metadata().at("k"), "v");
  EXPECT_EQ(f->metadata().at("note"), "ü");
  for (const auto& [name, t] : ts) {
    auto r = io::tensor(*f, name);
    EXPECT_EQ(r.scalar_type(), t.scalar_type()) << name;
    EXPECT_EQ(r.sizes(), t.sizes()) << name;
    EXPECT_TRUE(at::equal(r, t)) << name;
  }
  EXPECT_EQ(io::tensor(*f, "scalar").dim(), 0);
  // no temp file left beside the output
  EXPECT_EQ(test::count_files(d.path()), 1u);
}

TEST(Safetensors, ZeroCopyAliasesTheMapping) {
  test::TempDir d;
  auto path = d.str("z.safetensors");
  write_safetensors(path, {{"a", at::randn({256})}, {"b", at::randn({3}).to(at::kHalf)}});
  auto f = SafetensorsFile::open(path);
  auto a = io::tensor(*f, "a");
  EXPECT_TRUE(f->aliases_mapping(a.data_ptr()));
  EXPECT_EQ(a.data_ptr(), static_cast<const void*>(f->data(f->entry("a"))));
  std::weak_ptr<SafetensorsFile> w = f;
  f.reset();
  EXPECT_FALSE(w.expired()) << "a live tensor must keep its mapping alive";
  EXPECT_EQ(a.numel(), 256);
  a = at::Tensor();
  EXPECT_TRUE(w.expired());
}

TEST(Safetensors, AcceptsAnyTensorOrderInTheDataSection) {
  // "b" stored before "a" in the data section, header lists "a" first
  std::string data(12, '\0');
  float one = 1.0f, two = 2.0f;
  std::memcpy(&data[0], &two, 4);
  std::memcpy(&data[4], &one, 4);
  std::memcpy(&data[8], &one, 4);
  auto bytes = craft(
      R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[4,12]},"b":{"dtype":"F32","shape":[],"data_offsets":[0,4]}})",
      data);
  test::TempDir d;
  auto f = SafetensorsFile::open(write_tmp(d, "o.safetensors", bytes));
  EXPECT_FLOAT_EQ(io::tensor(*f, "b").item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(io::tensor(*f, "a")[1].item<float>(), 1.0f);
}

TEST(Safetensors, AcceptsSpacePaddingAndEmptyTensorsAnywhere) {
  auto bytes = craft(
      R"({"e":{"dtype":"F32","shape":[0,5],"data_offsets":[8,8]},"x":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}}   )",
      k8);
  test::TempDir d;
  auto f = SafetensorsFile::open(write_tmp(d, "p.safetensors", bytes));
  EXPECT_EQ(io::tensor(*f, "e").numel(), 0);
  EXPECT_EQ(io::tensor(*f, "e").sizes(), (std::vector<int64_t>{0, 5}));
}

TEST(Safetensors, InMemoryReaderMatchesOpen) {
  test::TempDir d;
  auto bytes = encode_safetensors({{"a", at::arange(6, at::kFloat).reshape({2, 3})}, {"b", at::ones({4}, at::kLong)}},
                                  {{"k", "v"}});
  auto f = SafetensorsFile::open(write_tmp(d, "ok.safetensors", bytes));
  auto h = parse_safetensors(bytes, "mem.safetensors");
  EXPECT_EQ(h.header_len, f->header().header_len);
  EXPECT_EQ(h.data_size, f->header().data_size);
  EXPECT_EQ(h.metadata, f->metadata());
  ASSERT_EQ(h.tensors.size(), f->tensors().size());
  for (size_t i = 0; i < h.tensors.size(); ++i) {
    EXPECT_EQ(h.tensors[i].name, f->tensors()[i].name);
    EXPECT_EQ(h.tensors[i].shape, f->tensors()[i].shape);
    EXPECT_EQ(h.tensors[i].begin, f->tensors()[i].begin);
    EXPECT_EQ(h.tensors[i].end, f->tensors()[i].end);
  }
}

TEST(SafetensorsMalformed, Truncated) {
  expect_rejected("abc", {"too short"});
  auto good = craft(R"({"x":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", k8);
  expect_rejected(good.substr(0, good.size() - 3), {"\"x\"", "past the end of the data section"});
}

TEST(SafetensorsMalformed, HeaderLengthPastTheEnd) {
  std::string b = craft("{}", "");
  uint64_t n = 1000;
  std::memcpy(&b[0], &n, 8);
  expect_rejected(b, {"header length 1000", "past the end of the file"});
}

TEST(SafetensorsMalformed, HeaderLengthOverBound) {
  std::string b(16, ' ');
  uint64_t n = 200'000'000;
  std::memcpy(&b[0], &n, 8);
  expect_rejected(b, {"exceeds the 100000000 byte bound"});
  uint64_t huge = ~uint64_t{0};
  std::memcpy(&b[0], &huge, 8);
  expect_rejected(b, {"exceeds"});
}

TEST(SafetensorsMalformed, BadJson) {
  expect_rejected(craft(R"({"x":{"dtype":"F32",)", ""), {"padded only with trailing spaces"});
  expect_rejected(craft(R"({"x":{"dtype":"F32" "shape":[2],"data_offsets":[0,8]}})", k8), {"invalid JSON"});
  expect_rejected(craft("not json", ""), {"must start with '{'"});
  expect_rejected(craft("{}\n", ""), {"padded only with trailing spaces"});
  expect_rejected(craft(std::string("{\"a\xff\":1}"), ""), {"invalid JSON"});
  expect_rejected(craft("[1]", ""), {"must start with '{'"});
}

TEST(SafetensorsMalformed, DuplicateTensorName) {
  expect_rejected(
      craft(
          R"({"x":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"x":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})",
          k8),
      {"duplicate key \"x\""});
}

TEST(SafetensorsMalformed, NestingBomb) {
  std::string deep = "{\"m\":" + std::string(5000, '[') + std::string(5000, ']') + "}";
  expect_rejected(craft(deep, ""), {"nesting deeper"});
}

TEST(SafetensorsMalformed, UnknownDtype) {
  expect_rejected(craft(R"({"x":{"dtype":"F33","shape":[2],"data_offsets":[0,8]}})", k8),
                  {"\"x\"", "unknown dtype \"F33\""});
  expect_rejected(craft(R"({"x":{"dtype":7,"shape":[2],"data_offsets":[0,8]}})", k8), {"\"dtype\" must be a string"});
}

TEST(SafetensorsMalformed, KnownButUnsupportedDtypeIsAClearError) {
  test::TempDir d;
  auto p = write_tmp(d, "u.safetensors", craft(R"({"x":{"dtype":"U16","shape":[4],"data_offsets":[0,8]}})", k8));
  auto f = SafetensorsFile::open(p);  // the file itself is valid
  try {
    io::tensor(*f, "x");
    ADD_FAILURE() << "U16 has no libtorch type";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("U16 is valid safetensors but not supported"), std::string::npos) << e.what();
  }
}

TEST(SafetensorsMalformed, OverlappingOffsets) {
  expect_rejected(
      craft(
          R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})",
          k8),
      {"overlap"});
}

TEST(SafetensorsMalformed, OutOfRangeOffsets) {
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", k8),
                  {"\"a\"", "run past the end"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[18446744073709551612,4]}})", k8),
                  {"begin > end"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[-4,0]}})", k8), {"non-negative integers"});
}

TEST(SafetensorsMalformed, WrongShape) {
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", k8),
                  {"\"a\"", "needs 12 bytes", "span 8"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})", k8),
                  {"not a non-negative integer"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[2.0],"data_offsets":[0,8]}})", k8),
                  {"not a non-negative integer"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":"2","data_offsets":[0,8]}})", k8), {"\"shape\" must be a list"});
  // element count overflow: 2^32 * 2^32
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[4294967296,4294967296],"data_offsets":[0,8]}})", k8),
                  {"overflows"});
  // element count fits but x itemsize overflows
  expect_rejected(craft(R"({"a":{"dtype":"F64","shape":[4611686018427387904],"data_offsets":[0,8]}})", k8),
                  {"overflows"});
}

TEST(SafetensorsMalformed, OffsetsNotTwoIntegers) {
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,4,8]}})", k8), {"exactly two"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8.0]}})", k8), {"non-negative integers"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[2]}})", k8), {"missing \"data_offsets\""});
  expect_rejected(craft(R"({"a":{"shape":[2],"data_offsets":[0,8]}})", k8), {"missing \"dtype\""});
  expect_rejected(craft(R"({"a":[1,2]})", k8), {"must be an object"});
}

TEST(SafetensorsMalformed, HolesAndTrailingBytes) {
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})", k8), {"belong to no tensor"});
  expect_rejected(craft(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", k8), {"trailing bytes"});
}

TEST(SafetensorsMalformed, MetadataMustBeStrings) {
  expect_rejected(craft(R"({"__metadata__":{"a":1},"x":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}})", k8),
                  {"__metadata__ value of \"a\" must be a string"});
  expect_rejected(craft(R"({"__metadata__":[],"x":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}})", k8),
                  {"__metadata__ must be an object"});
}

TEST(SafetensorsMalformed, MissingFileAndDirectory) {
  test::TempDir d;
  EXPECT_THROW(SafetensorsFile::open(d.str("nope.safetensors")), Error);
  EXPECT_THROW(SafetensorsFile::open(d.str()), Error);
}

TEST(SafetensorsWriter, FailedWriteLeavesExistingFileUntouched) {
  test::TempDir d;
  auto path = d.str("keep.safetensors");
  write_safetensors(path, {{"a", at::ones({2})}});
  auto before = read_file(path);
  EXPECT_THROW(write_safetensors(path, {{"a", at::ones({2})}, {"a", at::zeros({2})}}), Error);  // duplicate name
  EXPECT_EQ(read_file(path), before);
  EXPECT_EQ(test::count_files(d.path()), 1u);
}

TEST(SafetensorsCli, InspectReportsValidAndInvalidFiles) {
  test::TempDir d;
  auto good = d.str("g.safetensors");
  write_safetensors(good, {{"w", at::ones({2, 3})}});
  auto r = test::run_cli("inspect " + test::shell_quote(good));
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("w"), std::string::npos);
  EXPECT_NE(r.out.find("[2, 3]"), std::string::npos) << r.out;
  auto bad = write_tmp(d, "b.safetensors", craft(R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", k8));
  r = test::run_cli("inspect " + test::shell_quote(bad));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("needs 12 bytes"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(bad), std::string::npos) << r.err;
}

// describe_exception cuts libtorch's C++ stack off by text (common/error.cpp has no libtorch to dynamic_cast with).
TEST(DescribeException, DropsTheLibtorchBacktraceKeepsTheMessage) {
  std::string raw, described;
  try {
    (void)at::ones({2}).view({3});
  } catch (const std::exception& e) {
    raw = e.what();
    described = describe_exception(e);
  }
  ASSERT_FALSE(raw.empty()) << "view() of 2 elements as [3] did not throw";
  EXPECT_NE(described.find("shape '[3]' is invalid"), std::string::npos) << described;
  EXPECT_EQ(described.find("Exception raised from"), std::string::npos) << described;
  EXPECT_EQ(described.find("frame #"), std::string::npos) << described;
  EXPECT_EQ(described, raw.substr(0, described.size()));
  // our own errors pass through whole
  EXPECT_EQ(describe_exception(Error("a.safetensors: header\nsecond line")), "a.safetensors: header\nsecond line");
}

}  // namespace
}  // namespace airalign::io
