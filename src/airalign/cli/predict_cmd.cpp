// airalign predict: the fold-model ensemble on a feature store (pipeline/predict.h).
#include <memory>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/pipeline/predict.h"

namespace airalign::cli {
void setup_predict(CLI::App& app) {
  auto* c = app.add_subcommand(
      "predict",
      "Predict heading and range for every pair of a feature store with the ensemble of a training run; for a test "
      "store also write result.txt and submission.zip");
  auto o = std::make_shared<pipeline::PredictOptions>();
  c->add_option("--features", o->features, "feature store (labelled or not)")->required();
  add_model_flag(c, o->model)->required();
  c->add_option("--out", o->out, "output folder")->required();
  add_typed_flag(c, "--snap", o->snap, pipeline::parse_snap, pipeline::snap_name,
                 "pairuav: replace each prediction by the labels of the legal PairUAV frame offset that explains it "
                 "best (PairUAV-specific; off by default)");
  c->add_option("--snap-sigma-heading", o->snap_options.sigma_heading_deg,
                "σ_h of the snap cost, degrees (default: the run's held-out RMS heading error)");
  c->add_option("--snap-sigma-range", o->snap_options.sigma_range_m,
                "σ_r of the snap cost, metres (default: the run's held-out RMS range error)");
  add_device_flag(c, o->device);
  c->add_option("--batch", o->batch, "rows per forward pass")->capture_default_str();
  c->callback([=] { pipeline::run_predict(*o); });
}

}  // namespace airalign::cli
