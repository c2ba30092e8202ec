// AirAlign on board: load the π³ backbone and the fold models of a training run once, then align a source view to a
// target view as often as needed, or hold a goal image and align camera frames to it one after another (the last
// meter of an approach, docs/follow.md). The same computation as `airalign extract` + `airalign predict`.
//
//   airalign::AlignerOptions o;
//   o.weights = "model.safetensors";   // the π³ checkpoint the run was trained on
//   o.model = "run";                   // the --out of `airalign train`
//   auto aligner = airalign::Aligner::load(o);
//   airalign::AlignResult r = aligner.align("source.jpg", "target.jpg");
//   // r.heading_deg, r.range_m, r.heading_spread_deg, r.range_std_m, r.timings.total_ms
//
//   aligner.set_target("goal.jpg");
//   for (;;) { airalign::Pixels frame = camera(); auto r = aligner.align(frame); ... }
//
// Threads: load() may run on any thread. One Aligner's calls (set_target, align) must come from one thread at a
// time. Copies share the loaded model (read only) and each has its own target; an Aligner may move between
// threads. Errors are airalign::Error (error.h) naming the file and the problem.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "airalign/types.h"

namespace airalign {

struct AlignerOptions {
  std::filesystem::path weights;  // π³ checkpoint (model.safetensors as published)
  std::filesystem::path config;   // π³ config JSON; empty: read off the checkpoint (docs/pi3.md §9)
  std::filesystem::path model;    // training run folder
  Device device;                  // default: the CPU
  // π³'s compute dtype; none: the dtype the training store was extracted in (what the heads saw).
  std::optional<ComputeDtype> dtype;
  // Hash the whole checkpoint even when the hash cache knows the file unchanged.
  bool verify_weights = false;
};

// Milliseconds per stage. In the stream form the frame's alone; in the two-image form both images'.
struct AlignTimings {
  double decode_resize_ms = 0, encoder_ms = 0, decoder_features_ms = 0, heads_ms = 0;
  double total_ms = 0;  // the sum
};

struct AlignResult {
  double heading_deg = 0;         // relative heading, degrees in (-180, 180]
  double range_m = 0;             // signed relative translation, metres
  double heading_spread_deg = 0;  // mean circular distance of the fold models' headings from the ensemble's
  double range_std_m = 0;         // standard deviation of the fold models' ranges
  bool self_pair = false;         // the same file twice: exactly 0 and 0
  AlignTimings timings;
};

// What results are made with (the run's and the checkpoint's identity, the image recipe).
struct AlignerProvenance {
  Device device;
  ComputeDtype dtype = ComputeDtype::F32;           // π³'s here (never Auto: the one that runs)
  ComputeDtype training_dtype = ComputeDtype::F32;  // π³'s when the training features were made
  StoreDtype store_dtype = StoreDtype::F16;         // how the training features were rounded (and these are)
  Resize resize = Resize::Area;
  int64_t image_height = 0, image_width = 0;
  std::string backbone_sha256, run_id;
  size_t models = 0;
  std::string json;  // the whole record as JSON text (what `airalign align --json` prints as provenance)
};

// An 8-bit, 3-channel image in memory: `height` rows of `width` pixels, row r at data + r * stride (0: packed).
// Read only during the call.
struct Pixels {
  enum class Order { RGB, BGR };
  const uint8_t* data = nullptr;
  int64_t width = 0, height = 0, stride = 0;
  Order order = Order::RGB;
};

class Aligner {
 public:
  // Loads and checks everything (the backbone's SHA-256 against the training backbone's, the feature recipe, the
  // dtypes); fails with airalign::Error naming the file and the problem, or UsageError for a bad option.
  static Aligner load(const AlignerOptions& options);

  // Two image files: the source (current view) and the target. The same numbers, bit for bit, as
  // set_target(target) then align(source).
  AlignResult align(const std::filesystem::path& source, const std::filesystem::path& target) const;

  // The stream form: the goal image is decoded, resized and encoded once. A failed call leaves the previous
  // target in place. Returns its milliseconds (decode_resize_ms, encoder_ms; total_ms their sum).
  AlignTimings set_target(const std::filesystem::path& image);
  AlignTimings set_target(const Pixels& image);
  bool has_target() const;
  // One frame against the target (airalign::Error when none is set).
  AlignResult align(const std::filesystem::path& frame) const;
  AlignResult align(const Pixels& frame) const;

  AlignerProvenance provenance() const;
  // The size frames are brought to (the training store's), height and width.
  std::pair<int64_t, int64_t> image_size() const;

  Aligner(const Aligner&);
  Aligner& operator=(const Aligner&);
  Aligner(Aligner&&) noexcept;
  Aligner& operator=(Aligner&&) noexcept;
  ~Aligner();

 private:
  struct Impl;
  explicit Aligner(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace airalign
