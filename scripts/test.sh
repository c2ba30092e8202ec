#!/usr/bin/env bash
# The test command: installs what the builds need (apt), then builds and runs the whole CTest suite on both
# libtorch stacks airalign supports, then the sanitizer job:
#   1. build/       Debian's libtorch 1.13 (CPU)                      scripts/build.sh
#      then the installed package: `cmake --install` into a temporary prefix, examples/align_pair built against
#      it with find_package(airalign) and run on a demo the installed CLI made    scripts/test-install.sh
#   2. build-cuda/  PyTorch 2.11's libtorch with CUDA (on the CPU here; downloaded once into a cache outside the
#                   clone, see scripts/build-cuda.sh)                  scripts/build-cuda.sh
#      then its installed package as for build/ (the CUDA libtorch found again beside Debian's)
#      and on that build scripts/gpu-check.sh --cpu-smoke: every step of the GPU check on the CPU (exit 0), then
#      once with a step made to fail (it must exit 1 and name the step in its JSON)
#      and the Python module: `pip install .` into a virtual environment on the same PyTorch (its build folder is
#      build-cuda/, so only the module compiles), then its pytest suite    scripts/test-python.sh
#   3. build-san/   the suite under ASan + UBSan, plus bounded fuzzer runs   scripts/test-sanitized.sh
# AIRALIGN_CUDA_JOB=0 skips step 2 (the Python module with it), AIRALIGN_PYTHON_JOB=0 the Python module alone,
# AIRALIGN_SANITIZER_JOB=0 step 3. Extra arguments go to ctest. Each step prints
# its wall time and the CPU it ran on, and a table of all steps comes last; the first failing step stops the run.
set -euo pipefail
cd "$(dirname "$0")/.."
t_all=$(date +%s)
cpu=$(sed -n 's/^model name[[:space:]]*: //p' /proc/cpuinfo | head -n1)
cpu="${cpu:-unknown CPU}, $(nproc) cores"
echo "test.sh: on $cpu"
times=()
step() {
  local name=$1
  shift
  local t0
  t0=$(date +%s)
  echo "test.sh: == $name"
  "$@"
  local dt=$(($(date +%s) - t0))
  times+=("$(printf '%6d s  %s' "$dt" "$name")")
  echo "test.sh: == $name: done in $dt s ($cpu)"
}

# gpu-check --cpu-smoke with a step made to fail must exit non-zero and name that step in its JSON.
gpu_check_failure_is_reported() {
  local dir=${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}/gpu-check-fail
  if ./scripts/gpu-check.sh --cpu-smoke --steps build,bench_train --fail-step bench_train --out "$dir"; then
    echo "test.sh: gpu-check exited 0 with a failing step" >&2
    return 1
  fi
  python3 - "$dir/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
assert s["passed"] is False and s["not_ok"] == ["bench_train"], s["not_ok"]
assert s["steps"]["bench_train"]["state"].startswith("FAILED"), s["steps"]["bench_train"]
assert s["steps"]["build"]["state"] == "ok", s["steps"]["build"]
assert s["steps"]["tests"]["state"].startswith("omitted"), s["steps"]["tests"]
print("test.sh: gpu-check named the failed step (bench_train) in its JSON and exited non-zero")
PY
}

# gpu-check --cpu-smoke: every step but the suite (which has just run on this build) must pass and leave its figures.
gpu_check_smoke() {
  local dir=${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}/gpu-check-smoke
  ./scripts/gpu-check.sh --cpu-smoke --skip-tests --out "$dir" || return 1
  python3 - "$dir/summary.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
benches = [k for k in s["steps"] if k.startswith("bench_")]  # every benchmark step gpu-check ran
bad = [b for b in benches if not isinstance(s.get(b), (dict, list)) or "unreadable" in s[b]]
assert s["passed"] and "bench_follow" in benches and not bad, f"gpu-check summary: no figures from {bad}"
f = s["bench_follow"]
assert f["frames"] == 5 and f["frames_per_second"] > 0 and 0 < f["fraction_of_gemm"], f
assert len(f["gemm_gflops_samples"]) >= 2 and all(0 < g for g in f["gemm_gflops_samples"]), f
assert all(0 < f["stage_fraction_of_gemm"][k] for k in ("encoder", "decoders")) and f["threads_fixed"], f
print("test.sh: gpu-check --cpu-smoke left the figures of every benchmark in its summary")
PY
}

step "setup (apt)" ./scripts/setup.sh
step "build (Debian libtorch 1.13)" ./scripts/build.sh -DAIRALIGN_BUILD_TESTS=ON -DAIRALIGN_BUILD_BENCH=ON
step "tests (Debian libtorch 1.13)" ctest --test-dir "${AIRALIGN_BUILD_DIR:-build}" --output-on-failure -j "$(nproc)" "$@"
step "install + find_package example (Debian libtorch 1.13)" ./scripts/test-install.sh
if [ "${AIRALIGN_CUDA_JOB:-1}" != 0 ]; then
  step "build (PyTorch libtorch 2.x + CUDA)" ./scripts/build-cuda.sh -DAIRALIGN_BUILD_TESTS=ON -DAIRALIGN_BUILD_BENCH=ON
  step "tests (PyTorch libtorch 2.x + CUDA, on the CPU)" \
    ctest --test-dir "${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}" --output-on-failure -j "$(nproc)" "$@"
  step "install + find_package example (PyTorch libtorch 2.x)" \
    env AIRALIGN_BUILD_DIR="${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}" ./scripts/test-install.sh
  # The suite has just run on this build: the smoke check runs the rest of its steps.
  step "gpu-check --cpu-smoke (on build-cuda)" gpu_check_smoke
  step "gpu-check --cpu-smoke with a failing step" gpu_check_failure_is_reported
  if [ "${AIRALIGN_PYTHON_JOB:-1}" != 0 ]; then
    step "Python module (pip install ., pytest)" ./scripts/test-python.sh
  fi
fi
if [ "${AIRALIGN_SANITIZER_JOB:-1}" != 0 ]; then
  step "sanitizer job (ASan + UBSan, fuzzers)" ./scripts/test-sanitized.sh "$@"
fi
echo "test.sh: step times on $cpu:"
printf 'test.sh: %s\n' "${times[@]}"
echo "test.sh: all passed in $(($(date +%s) - t_all)) s"
