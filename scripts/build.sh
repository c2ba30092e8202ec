#!/usr/bin/env bash
# Configures and builds airalign into build/ (the CLI lands at build/airalign). Extra arguments go to CMake,
# e.g. -DCMAKE_PREFIX_PATH=/opt/libtorch for a CUDA libtorch 2.x.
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
cmake --build "$build_dir" -j "$jobs"
