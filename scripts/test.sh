#!/usr/bin/env bash
# The test command: installs what the build needs (apt), builds, and runs the whole CTest suite; then the
# sanitizer job (scripts/test-sanitized.sh: the same suite under ASan + UBSan, plus bounded fuzzer runs).
# AIRALIGN_SANITIZER_JOB=0 skips the sanitizer job. Extra arguments go to ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/build.sh
build_dir=${AIRALIGN_BUILD_DIR:-build}
ctest --test-dir "$build_dir" --output-on-failure -j "$(nproc)" "$@"
if [ "${AIRALIGN_SANITIZER_JOB:-1}" != 0 ]; then
  ./scripts/test-sanitized.sh "$@"
fi
