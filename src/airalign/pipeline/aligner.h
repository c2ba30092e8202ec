// AirAlign as a library, for on-board use: load the π³ backbone and the fold models of a training run once, then
// align(source, target) as often as needed. The same code path as extract + predict (docs/method.md §2, §5): the
// images are decoded and resized the way the training store was made, π³ runs the feature path, the features are
// rounded to the store's dtype, and the ensemble of the fold models gives the heading and range with their spread.
// `airalign align` and the demo call it; a program can link airalign_lib and use it without the CLI.
//
//   pipeline::AlignerOptions o;
//   o.weights = "model.safetensors";
//   o.model = "run";
//   auto aligner = pipeline::Aligner::load(o);
//   pipeline::AlignResult r = aligner.align("source.jpg", "target.jpg");
//
// In a stream (the last meter of an approach: one goal image, a camera's frames), the goal is encoded once:
//
//   aligner.set_target("goal.jpg");
//   for (;;) { io::PixelView frame = camera(); auto r = aligner.align(frame); ... }
//
// Threads: load() may run on any thread. One Aligner's calls (set_target, align) must come from one thread at a
// time: they run the shared π³ and set libtorch's thread count. Copies of an Aligner share the loaded model and heads
// (read only) and each has its own target; the object may move between threads. After the first frame, align()
// allocates the same tensors every frame and frees them before it returns (memory stays flat: bench/bench_follow).
#pragma once

#include <nlohmann/json.hpp>

#include <memory>
#include <string>

#include <optional>

#include "airalign/align/ensemble.h"
#include "airalign/io/image.h"
#include "airalign/types.h"

namespace airalign::pipeline {

struct AlignerOptions {
  std::string weights;  // π³ checkpoint the heads were trained on
  std::string config;   // π³ config JSON (default: from the checkpoint, docs/pi3.md §9)
  std::string model;    // training run folder (the --out of `airalign train`)
  Device device;
  std::optional<ComputeDtype> dtype;  // π³ compute dtype; none: the training store's
  // Read the whole checkpoint to hash it even when the hash cache knows the file unchanged (common/hash_cache.h).
  bool verify_weights = false;

  // Fails (UsageError) naming the option when one is missing or malformed.
  void validate() const;
};

struct AlignResult {
  align::Prediction prediction;  // heading_deg, range_m and their spread across the fold models
  bool self_pair = false;        // the same file twice: exactly 0 0, as `predict` writes self-pairs
  // Milliseconds per stage: decode_resize_ms, encoder_ms, decoder_features_ms, heads_ms (the frame's alone in the
  // stream form; both images' in the two-image form). total_ms is their sum.
  nlohmann::json timings;
  double total_ms = 0;
};

class Aligner {
 public:
  // Loads and checks everything: the backbone's config (refused when it cannot be known), its SHA-256 against the
  // training backbone's, the recorded feature recipe and dtypes; throws airalign::Error naming the file and the
  // problem. The load times are in load_timings().
  static Aligner load(const AlignerOptions& options);

  // The two-image form: source (the current view) and target decoded, each encoded, the pair decoded. The same
  // numbers, bit for bit, as set_target(target) then align(source).
  AlignResult align(const std::string& source, const std::string& target) const;

  // The stream form. set_target decodes, resizes and encodes the goal image once and keeps its encoder tokens (on
  // the model's device); it returns its milliseconds per stage (decode_resize_ms, encoder_ms). An image file, an
  // 8-bit RGB/BGR buffer, or a float [3, H, W] RGB tensor in [0, 1] (any device; resized like a file when its size
  // differs from the training store's). Errors (a bad file, an empty buffer) leave the previous target in place.
  nlohmann::json set_target(const std::string& path);
  nlohmann::json set_target(const io::PixelView& pixels);
  nlohmann::json set_target(const at::Tensor& image);
  bool has_target() const { return target_ != nullptr; }

  // One frame against the target: the frame's encoder, the two-frame decoder, the camera/point decoders and the
  // fold ensemble. Fails (airalign::Error) when no target is set. A frame file that is the target file itself is a
  // self-pair (exactly 0 0).
  AlignResult align(const std::string& frame) const;
  AlignResult align(const io::PixelView& frame) const;
  AlignResult align(const at::Tensor& frame) const;
  // A frame file the caller read and decoded itself (io::load_image at image_size() with resize_method(): a source
  // thread that decodes ahead, as follow's): what align(file) gives, the self-pair included. `decode_ms` is
  // reported as its decode_resize_ms. Fails when the image is not [3, H, W] float at image_size().
  AlignResult align_decoded(const at::Tensor& image, const std::string& file, double decode_ms) const;

  // What the results were made with: device, dtype, the training dtype, feature rounding, image size, resize
  // method, backbone SHA-256, run identity, number of models.
  const nlohmann::json& provenance() const;
  const nlohmann::json& load_timings() const;
  size_t models() const;
  // The image size and resize method frames are brought to (the training store's): for callers that decode frames
  // themselves (io::load_image with these gives what align(path) computes).
  io::ImageSize image_size() const;
  io::ResizeMethod resize_method() const;

 private:
  struct Impl;
  struct Target;
  nlohmann::json set_target_image(const at::Tensor& image, std::string path, double decode_ms);
  AlignResult align_image(const at::Tensor& frame, const std::string& path, double decode_ms) const;
  std::shared_ptr<const Impl> impl_;
  std::shared_ptr<const Target> target_;
};

}  // namespace airalign::pipeline
