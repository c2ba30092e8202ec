#!/usr/bin/env bash
# The main job on its built-in default: installs what the build needs (apt), builds the CLI (only what the demo
# runs: build/airalign and build/airalign-torch; the test command builds the tests and benchmarks), and runs
# `airalign demo` (synthetic PairUAV-style scenes -> pi3 features -> 5-fold heads -> test predictions -> score).
# Arguments go to `airalign demo` (e.g. --quick, --weights model.safetensors, --out DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh --demo
args=()
# A first build here configures without the tests and benchmarks (their packages are the test command's).
[ -f "${AIRALIGN_BUILD_DIR:-build}/CMakeCache.txt" ] || args=(-DAIRALIGN_BUILD_TESTS=OFF -DAIRALIGN_BUILD_BENCH=OFF)
AIRALIGN_BUILD_TARGETS="airalign airalign-torch" ./scripts/build.sh "${args[@]}"
exec build/airalign demo "$@"
