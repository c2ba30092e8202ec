#!/usr/bin/env bash
# The test command: installs what the builds need (apt), then builds and runs the whole CTest suite on both
# libtorch stacks airalign supports, then the sanitizer job:
#   1. build/       Debian's libtorch 1.13 (CPU)                      scripts/build.sh
#   2. build-cuda/  PyTorch 2.11's libtorch with CUDA (on the CPU here; downloaded once into .deps/)
#                                                                      scripts/build-cuda.sh
#   3. build-san/   the suite under ASan + UBSan, plus bounded fuzzer runs   scripts/test-sanitized.sh
# AIRALIGN_CUDA_JOB=0 skips step 2, AIRALIGN_SANITIZER_JOB=0 step 3. Extra arguments go to ctest. Each step prints
# its wall time; the first failing step stops the run.
set -euo pipefail
cd "$(dirname "$0")/.."
t_all=$(date +%s)
step() {
  local name=$1
  shift
  local t0
  t0=$(date +%s)
  echo "test.sh: == $name"
  "$@"
  echo "test.sh: == $name: done in $(($(date +%s) - t0)) s"
}
step "setup (apt)" ./scripts/setup.sh
step "build (Debian libtorch 1.13)" ./scripts/build.sh -DAIRALIGN_BUILD_TESTS=ON -DAIRALIGN_BUILD_BENCH=ON
step "tests (Debian libtorch 1.13)" ctest --test-dir "${AIRALIGN_BUILD_DIR:-build}" --output-on-failure -j "$(nproc)" "$@"
if [ "${AIRALIGN_CUDA_JOB:-1}" != 0 ]; then
  step "build (PyTorch libtorch 2.x + CUDA)" ./scripts/build-cuda.sh -DAIRALIGN_BUILD_TESTS=ON -DAIRALIGN_BUILD_BENCH=ON
  step "tests (PyTorch libtorch 2.x + CUDA, on the CPU)" \
    ctest --test-dir "${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}" --output-on-failure -j "$(nproc)" "$@"
fi
if [ "${AIRALIGN_SANITIZER_JOB:-1}" != 0 ]; then
  step "sanitizer job (ASan + UBSan, fuzzers)" ./scripts/test-sanitized.sh "$@"
fi
echo "test.sh: all passed in $(($(date +%s) - t_all)) s"
