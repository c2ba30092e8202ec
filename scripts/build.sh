#!/usr/bin/env bash
# Configures and builds airalign into build/ (the CLI lands at build/airalign). Extra arguments go to CMake.
# Environment: AIRALIGN_BUILD_DIR (default build), AIRALIGN_BUILD_JOBS (default: the core count),
# AIRALIGN_BUILD_TARGETS (default: everything, tests and benchmarks included; scripts/demo.sh builds only the CLI).
# For PyTorch's CUDA libtorch use scripts/build-cuda.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${AIRALIGN_BUILD_DIR:-build}
generator=()
command -v ninja >/dev/null && generator=(-G Ninja)
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
if [ ! -f "$build_dir/CMakeCache.txt" ]; then
  cmake -S . -B "$build_dir" "${generator[@]}" "${launcher[@]}" -DCMAKE_BUILD_TYPE=Release "$@"
elif [ $# -gt 0 ]; then
  cmake -S . -B "$build_dir" "$@"
fi
jobs=${AIRALIGN_BUILD_JOBS:-$(nproc)}
targets=()
for t in ${AIRALIGN_BUILD_TARGETS:-}; do targets+=(--target "$t"); done
cmake --build "$build_dir" -j "$jobs" "${targets[@]}"
