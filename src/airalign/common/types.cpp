// The text forms of the public API's typed choices (airalign/types.h).
#include "airalign/types.h"

#include <cctype>
#include <cerrno>
#include <cstdlib>

#include "airalign/common/error.h"

namespace airalign {

Device Device::parse(const std::string& text) {
  if (text == "cpu") return cpu();
  if (text == "cuda") return cuda();
  if (text.rfind("cuda:", 0) == 0 && text.size() > 5 && text.size() <= 9) {
    const std::string n = text.substr(5);
    bool digits = true;
    for (char c : n) digits = digits && std::isdigit(static_cast<unsigned char>(c));
    if (digits) return cuda(std::atoi(n.c_str()));
  }
  usage_fail("device \"{}\": expected cpu, cuda or cuda:N", text);
}

std::string Device::str() const {
  if (kind == Kind::CPU) return "cpu";
  return index ? "cuda:" + std::to_string(*index) : "cuda";
}

ComputeDtype parse_compute_dtype(const std::string& text) {
  if (text == "auto") return ComputeDtype::Auto;
  if (text == "f32" || text == "float32" || text == "fp32") return ComputeDtype::F32;
  if (text == "bf16" || text == "bfloat16") return ComputeDtype::BF16;
  if (text == "f16" || text == "float16" || text == "fp16" || text == "half") return ComputeDtype::F16;
  if (text == "f64" || text == "float64" || text == "fp64") return ComputeDtype::F64;
  usage_fail("unknown dtype \"{}\": expected auto, f32, bf16, f16 or f64", text);
}

ComputeDtype parse_recorded_dtype(const std::string& text) {
  const ComputeDtype d = parse_compute_dtype(text);
  if (d == ComputeDtype::Auto)
    usage_fail("dtype \"auto\": a recorded dtype is the one that ran (f32, bf16, f16 or f64)");
  return d;
}

std::string to_string(ComputeDtype d) {
  switch (d) {
    case ComputeDtype::Auto:
      return "auto";
    case ComputeDtype::F32:
      return "f32";
    case ComputeDtype::BF16:
      return "bf16";
    case ComputeDtype::F16:
      return "f16";
    case ComputeDtype::F64:
      return "f64";
  }
  return "?";
}

StoreDtype parse_store_dtype(const std::string& text) {
  if (text == "f16") return StoreDtype::F16;
  if (text == "f32") return StoreDtype::F32;
  usage_fail("store dtype \"{}\": expected f16 or f32", text);
}

std::string to_string(StoreDtype d) {
  return d == StoreDtype::F16 ? "f16" : "f32";
}

Resize parse_resize(const std::string& text) {
  if (text == "area") return Resize::Area;
  if (text == "bicubic-aa" || text == "bicubic") return Resize::BicubicAA;
  usage_fail("unknown resize method \"{}\": expected area or bicubic-aa", text);
}

std::string to_string(Resize r) {
  return r == Resize::Area ? "area" : "bicubic-aa";
}

Split parse_split(const std::string& text) {
  if (text == "train") return Split::Train;
  if (text == "test") return Split::Test;
  usage_fail("unknown split \"{}\" (expected train or test)", text);
}

std::string to_string(Split s) {
  return s == Split::Train ? "train" : "test";
}

}  // namespace airalign
