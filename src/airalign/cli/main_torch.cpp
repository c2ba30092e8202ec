// build/airalign-torch: every airalign command, linked with libtorch (the front binary, build/airalign, runs the
// file-only commands itself and hands the others to this one; see cli/app.h).
#include "airalign/cli/app.h"
#include "airalign/common/runtime.h"

namespace {

// In the order of the pipeline: make data, check it, extract, train, predict, score, use; then the tools.
const airalign::cli::CommandTable kCommands = {
    {"demo", airalign::cli::setup_demo},
    {"synth", airalign::cli::setup_synth},
    {"data", airalign::cli::setup_data},
    {"extract", airalign::cli::setup_extract},
    {"features", airalign::cli::setup_features},
    {"train", airalign::cli::setup_train},
    {"ablate", airalign::cli::setup_ablate},
    {"predict", airalign::cli::setup_predict},
    {"eval", airalign::cli::setup_eval},
    {"align", airalign::cli::setup_align},
    {"follow", airalign::cli::setup_follow},
    {"pi3", airalign::cli::setup_pi3},
    {"reconstruct", airalign::cli::setup_reconstruct},
    {"inspect", airalign::cli::setup_inspect},
    {"make-weights", airalign::cli::setup_make_weights},
    {"info", airalign::cli::setup_info},
};

}  // namespace

int main(int argc, char** argv) {
  return airalign::cli::run_app(argc, argv, kCommands, [] { airalign::configure_threads(); });
}
