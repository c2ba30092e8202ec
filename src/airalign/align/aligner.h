// AirAlign as a library, for on-board use: load the π³ backbone and the fold models of a training run once, then
// align(source, target) as often as needed. The same code path as extract + predict (docs/method.md §2, §5): the
// images are decoded and resized the way the training store was made, π³ runs the feature path, the features are
// rounded to the store's dtype, and the ensemble of the fold models gives the heading and range with their spread.
// `airalign align` and the demo call it; a program can link airalign_lib and use it without the CLI.
//
//   align::AlignerOptions o;
//   o.weights = "model.safetensors";
//   o.model = "run";
//   auto aligner = align::Aligner::load(o);
//   align::AlignResult r = aligner.align("source.jpg", "target.jpg");
#pragma once

#include <nlohmann/json.hpp>

#include <memory>
#include <string>

#include "airalign/align/ensemble.h"

namespace airalign::align {

struct AlignerOptions {
  std::string weights;  // π³ checkpoint the heads were trained on
  std::string config;   // π³ config JSON (default: from the checkpoint, docs/pi3.md §9)
  std::string model;    // training run folder (the --out of `airalign train`)
  std::string device = "cpu";
  std::string dtype;  // π³ compute dtype; "" = the training store's

  // Fails (UsageError) naming the option when one is missing or malformed.
  void validate() const;
};

struct AlignResult {
  Prediction prediction;   // heading_deg, range_m and their spread across the fold models
  bool self_pair = false;  // the same file twice: exactly 0 0, as `predict` writes self-pairs
  nlohmann::json timings;  // milliseconds per stage: decode_resize_ms, encoder_ms, decoder_features_ms, heads_ms
};

class Aligner {
 public:
  // Loads and checks everything: the backbone's config (refused when it cannot be known), its SHA-256 against the
  // training backbone's, the recorded feature recipe and dtypes; throws airalign::Error naming the file and the
  // problem. The load times are in load_timings().
  static Aligner load(const AlignerOptions& options);

  AlignResult align(const std::string& source, const std::string& target) const;

  // What the results were made with: device, dtype, the training dtype, feature rounding, image size, resize
  // method, backbone SHA-256, run identity, number of models.
  const nlohmann::json& provenance() const;
  const nlohmann::json& load_timings() const;
  size_t models() const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

}  // namespace airalign::align
