// align_pair: the smallest program on airalign's public API. It loads a π³ checkpoint and a training run, aligns
// a source image to a target image both ways the Aligner offers (two images; goal once, then the frame), checks
// that the two agree, and prints one JSON object:
//
//   align_pair --weights model.safetensors --model RUN [--config pi3.json] SOURCE TARGET
//
// Exit status: 0, 1 on an airalign::Error (the message names the file), 2 on bad arguments.
#include <airalign/airalign.h>

#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  airalign::AlignerOptions options;
  std::vector<std::string> images;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "--weights" && has_value) {
      options.weights = argv[++i];
    } else if (a == "--model" && has_value) {
      options.model = argv[++i];
    } else if (a == "--config" && has_value) {
      options.config = argv[++i];
    } else if (a == "--device" && has_value) {
      options.device = airalign::Device::parse(argv[++i]);
    } else if (a.rfind("--", 0) == 0) {
      std::fprintf(stderr, "align_pair: unknown option %s\n", a.c_str());
      return 2;
    } else {
      images.push_back(a);
    }
  }
  if (options.weights.empty() || options.model.empty() || images.size() != 2) {
    std::fprintf(stderr, "usage: align_pair --weights W --model RUN [--config C] [--device D] SOURCE TARGET\n");
    return 2;
  }
  try {
    airalign::Aligner aligner = airalign::Aligner::load(options);
    const airalign::AlignResult pair = aligner.align(images[0], images[1]);
    aligner.set_target(images[1]);
    const airalign::AlignResult frame = aligner.align(images[0]);
    const bool same = pair.heading_deg == frame.heading_deg && pair.range_m == frame.range_m;
    const airalign::AlignerProvenance p = aligner.provenance();
    std::printf(
        "{\"airalign\": \"%s\", \"libtorch\": \"%s\", \"heading_deg\": %.17g, \"range_m\": %.17g, "
        "\"heading_spread_deg\": %.17g, \"range_std_m\": %.17g, \"stream_form_equal\": %s, \"models\": %zu, "
        "\"image_size\": [%lld, %lld], \"device\": \"%s\", \"dtype\": \"%s\", \"resize\": \"%s\", "
        "\"total_ms\": %.3f}\n",
        AIRALIGN_VERSION, AIRALIGN_LIBTORCH_VERSION, pair.heading_deg, pair.range_m, pair.heading_spread_deg,
        pair.range_std_m, same ? "true" : "false", p.models, static_cast<long long>(p.image_height),
        static_cast<long long>(p.image_width), p.device.str().c_str(), airalign::to_string(p.dtype).c_str(),
        airalign::to_string(p.resize).c_str(), pair.timings.total_ms);
    return same ? 0 : 1;
  } catch (const airalign::UsageError& e) {
    std::fprintf(stderr, "align_pair: %s\n", airalign::describe_exception(e).c_str());
    return 2;
  } catch (const airalign::Error& e) {
    std::fprintf(stderr, "align_pair: %s\n", airalign::describe_exception(e).c_str());
    return 1;
  }
}
