// build/airalign-torch: every airalign command, linked with libtorch (the front binary, build/airalign, runs the
// file-only commands itself and hands the others to this one; see cli/app.h).
#include "airalign/cli/app.h"
#include "airalign/common/runtime.h"

int main(int argc, char** argv) {
  return airalign::cli::run_app(argc, argv, [] { airalign::configure_threads(); });
}
