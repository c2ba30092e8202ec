#!/usr/bin/env bash
# The sanitizer job: the whole test suite built with clang, AddressSanitizer + UndefinedBehaviorSanitizer (any
# report fails its test) and libFuzzer coverage, in build-san/; its CTest run also gives every fuzz target in
# tests/fuzz/ a short bounded run (AIRALIGN_FUZZ_SECONDS, default 10 s each; scripts/fuzz.sh runs them longer).
# Called by scripts/test.sh; extra arguments go to ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
export AIRALIGN_BUILD_DIR=${AIRALIGN_SAN_BUILD_DIR:-build-san}
./scripts/build.sh -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang -DAIRALIGN_FUZZ=ON \
  -DAIRALIGN_BUILD_BENCH=OFF -DAIRALIGN_FUZZ_SECONDS="${AIRALIGN_FUZZ_SECONDS:-10}"
ctest --test-dir "$AIRALIGN_BUILD_DIR" --output-on-failure -j "$(nproc)" "$@"
