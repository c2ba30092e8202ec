// The typed choices of airalign's public API: where π³ runs, in which dtype, and how images are resized. Each is
// parsed once from its text form (what the CLI and config files spell) and printed back in that form.
#pragma once

#include <optional>
#include <string>

namespace airalign {

// cpu, cuda (the current CUDA device, or the worker's own under a launcher: docs/cluster.md) or cuda:N.
struct Device {
  enum class Kind { CPU, CUDA };
  Kind kind = Kind::CPU;
  std::optional<int> index;  // cuda:N; none: plain "cuda"

  static Device cpu() { return {}; }
  static Device cuda(std::optional<int> index = std::nullopt) { return {Kind::CUDA, index}; }
  // "cpu" | "cuda" | "cuda:N"; anything else is a UsageError naming the value.
  static Device parse(const std::string& text);
  std::string str() const;  // the text form parse() reads
  bool operator==(const Device& o) const { return kind == o.kind && index == o.index; }
  bool operator!=(const Device& o) const { return !(*this == o); }
};

// π³'s compute dtype. Auto: bf16 where the device runs it natively (a CPU with avx512_bf16 or AMX; CUDA compute
// capability 8.0 or newer), f16 on an older CUDA GPU, else f32 (docs/pi3.md §5). F64: for reference checks.
enum class ComputeDtype { Auto, F32, BF16, F16, F64 };
// How a feature store rounds its features on disk (docs/feature-store.md).
enum class StoreDtype { F16, F32 };
// A PairUAV split (docs/pairuav.md §2): train (labelled) or test.
enum class Split { Train, Test };
// How images are brought to π³'s input size: OpenCV's INTER_AREA (the default), or antialiased bicubic.
enum class Resize { Area, BicubicAA };

// Text forms: "auto" | "f32" | "bf16" | "f16" | "f64" (also float32/fp32, bfloat16, float16/fp16/half,
// float64/fp64); "f16" | "f32"; "area" | "bicubic-aa"; "train" | "test". parse_* fail with a UsageError naming the
// value and what is accepted.
ComputeDtype parse_compute_dtype(const std::string& text);
std::string to_string(ComputeDtype d);
// A dtype that ran, as files record it: parse_compute_dtype, but "auto" is refused too.
ComputeDtype parse_recorded_dtype(const std::string& text);
StoreDtype parse_store_dtype(const std::string& text);
std::string to_string(StoreDtype d);
Resize parse_resize(const std::string& text);
std::string to_string(Resize r);
Split parse_split(const std::string& text);
std::string to_string(Split s);

}  // namespace airalign
