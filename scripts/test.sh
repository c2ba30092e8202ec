#!/usr/bin/env bash
# The test command: installs what the build needs (apt), builds, and runs the whole CTest suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/build.sh
build_dir=${AIRALIGN_BUILD_DIR:-build}
ctest --test-dir "$build_dir" --output-on-failure -j "$(nproc)" "$@"
