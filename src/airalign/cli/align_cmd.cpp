// airalign align: the on-board use. One pair of images in, the ensemble's heading and range out, with their spread
// across the fold models and the time taken per stage: the library entry point pipeline::Aligner (pipeline/aligner.h),
// the same code path as extract + predict.
#include <spdlog/spdlog.h>

#include <iostream>

#include "airalign/cli/command.h"
#include "airalign/cli/options.h"
#include "airalign/common/error.h"
#include "airalign/io/json.h"
#include "airalign/pipeline/aligner.h"

namespace airalign::cli {
namespace {

using io::json;

struct AlignArgs {
  pipeline::AlignerOptions options;
  std::string source, target;
  bool json_out = false;
};

void run_align(const AlignArgs& a) {
  auto aligner = pipeline::Aligner::load(a.options);
  auto r = aligner.align(a.source, a.target);
  json timings = aligner.load_timings();
  timings.update(r.timings);
  double total = 0;
  for (auto it = timings.begin(); it != timings.end(); ++it) total += it.value().get<double>();
  timings["total_ms"] = total;
  const auto& p = r.prediction;
  json out = {{"source", a.source},
              {"target", a.target},
              {"heading_deg", p.heading_deg},
              {"range_m", p.range_m},
              {"heading_spread_deg", p.heading_spread_deg},
              {"range_std", p.range_std},
              {"self_pair", r.self_pair},
              {"timings", timings}};
  out.update(aligner.provenance());
  if (a.json_out) {
    std::cout << out.dump(1) << "\n";
    return;
  }
  std::cout << fmt::format("heading {:+.3f} deg (spread {:.3f} deg), range {:+.3f} m (std {:.3f} m) from {} models\n",
                           p.heading_deg, p.heading_spread_deg, p.range_m, p.range_std, aligner.models());
  std::cout << fmt::format(
      "time: heads {:.0f} ms + pi3 load {:.0f} ms (once per process) | decode {:.0f} ms, encoder "
      "{:.0f} ms, decoder+features {:.0f} ms, heads {:.1f} ms\n",
      timings["load_heads_ms"].get<double>(), timings["load_pi3_ms"].get<double>(),
      timings["decode_resize_ms"].get<double>(), timings["encoder_ms"].get<double>(),
      timings["decoder_features_ms"].get<double>(), timings["heads_ms"].get<double>());
}

}  // namespace

void setup_align(CLI::App& app) {
  auto* c = app.add_subcommand("align", "One image pair in: relative heading and range from the trained ensemble");
  auto a = std::make_shared<AlignArgs>();
  auto& o = a->options;
  add_weights_flag(c, o.weights)->required();
  add_pi3_config_flag(c, o.config);
  add_model_flag(c, o.model)->required();
  c->add_option("source", a->source, "source image (current view)")->required();
  c->add_option("target", a->target, "target image")->required();
  add_device_flag(c, o.device);
  add_dtype_flag(c, o.dtype);
  add_verify_weights_flag(c, o.verify_weights);
  c->add_flag("--json", a->json_out, "print one JSON object");
  c->callback([a] { run_align(*a); });
}

}  // namespace airalign::cli
