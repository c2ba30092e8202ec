#!/usr/bin/env bash
# The GPU check: one prepared script for a machine with a CUDA GPU and PyTorch installed (such as a node with one
# H100 or H200 and nothing reachable from it). In order:
#   1. builds build-cuda/ against the installed PyTorch (scripts/build-cuda.sh, all cores); build dependencies the
#      machine lacks come from .deps/gpu-bundle/ (scripts/gpu-bundle.sh makes it on a connected Debian machine)
#   2. runs the test suite with AIRALIGN_TEST_DEVICE=cuda (the device-taking tests run on the GPU, bf16 included)
#   3. benchmarks on the GPU, each against the same run's GEMM rate:
#        - full pi3 forward per pair and the feature path per unordered pair, bf16 and f32, at 1, 4, 16 and 64
#          pairs per call: TFLOP/s, fraction of the bf16 GEMM rate, peak GPU memory (bench/bench_device.cpp)
#        - a 54-image synthetic scene extracted at 448 with full-size random weights: pairs/s and the projected
#          hours for all PairUAV train + test pairs (bench/bench_extract.cpp)
#        - the pipeline: 3 scenes of 8 12-MP JPEGs, the engine against the backbone alone and against --no-overlap
#          (image decoding on loader threads, shard writes on a writer thread; bench_extract --pipeline)
#        - head training at the paper's sizes: samples/s (bench/bench_train.cpp)
#   4. prints one JSON summary last (also written to OUT/summary.json).
# Made to finish in under 8 minutes on an H100. Options:
#   --out DIR        results and logs (default gpu-check/)
#   --cpu-smoke      the same steps on the CPU with a tiny pi3 and small sizes (checks the script itself; minutes)
#   --skip-tests     benchmarks only
# Environment: AIRALIGN_TORCH_PREFIX (an installed PyTorch, else python3's), AIRALIGN_BUILD_JOBS.
set -uo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
out=gpu-check
smoke=0
tests=1
while (($#)); do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --cpu-smoke) smoke=1; shift ;;
    --skip-tests) tests=0; shift ;;
    -h | --help) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "gpu-check: unknown option $1" >&2; exit 2 ;;
  esac
done
mkdir -p "$out"
out=$(cd "$out" && pwd)
t_start=$(date +%s)
log() { echo "gpu-check [$(($(date +%s) - t_start)) s]: $*" >&2; }
die() { echo "gpu-check: error: $*" >&2; exit 1; }
declare -A status
run_step() {  # name log command...: runs, records ok/failed, never stops the script
  local name=$1 logf=$2
  shift 2
  local t0
  t0=$(date +%s)
  log "$name ..."
  if "$@" >"$logf" 2>&1; then status[$name]="ok $(($(date +%s) - t0)) s"; else
    status[$name]="FAILED (exit $?) after $(($(date +%s) - t0)) s, log $logf"
    tail -n 20 "$logf" >&2
  fi
  log "$name: ${status[$name]}"
}

device=cuda
if ((smoke)); then device=cpu; fi

# ---- 1. dependencies and the build ---------------------------------------------------------------------------
have_header() { echo "#include <$1>" | ${CXX:-c++} -std=c++17 -x c++ -fsyntax-only - 2>/dev/null; }
prefixes=()
missing=()
for h in nlohmann/json.hpp CLI/CLI.hpp spdlog/spdlog.h fmt/format.h gtest/gtest.h benchmark/benchmark.h; do
  have_header "$h" || missing+=("$h")
done
if ((${#missing[@]})) || [ -n "${AIRALIGN_GPU_CHECK_FORCE_BUNDLE:-}" ]; then
  bundle=$root/.deps/gpu-bundle
  ls "$bundle"/*.deb >/dev/null 2>&1 ||
    die "this machine lacks ${missing[*]:-(forced)} and there is no $bundle: run scripts/gpu-bundle.sh on a connected Debian 12 machine and bring .deps/gpu-bundle along"
  command -v dpkg >/dev/null || die "dpkg is needed to unpack $bundle"
  rm -rf "$bundle/root"
  for d in "$bundle"/*.deb; do dpkg -x "$d" "$bundle/root"; done
  prefixes+=("$bundle/root/usr")
  export CPATH="$bundle/root/usr/include${CPATH:+:$CPATH}"
  export LIBRARY_PATH="$bundle/root/usr/lib/x86_64-linux-gnu${LIBRARY_PATH:+:$LIBRARY_PATH}"
  export LD_LIBRARY_PATH="$bundle/root/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  log "build dependencies from $bundle (${missing[*]:-forced})"
fi
opencv=ON
have_header opencv2/core.hpp || [ -f /usr/include/opencv4/opencv2/core.hpp ] || opencv=OFF
[ "$opencv" = ON ] || log "no OpenCV here: building without image support (tests and benchmarks that read images are left out)"
cmake_args=(-DAIRALIGN_WITH_OPENCV=$opencv -DAIRALIGN_BUILD_TESTS=ON -DAIRALIGN_BUILD_BENCH=ON)
if ((${#prefixes[@]})); then cmake_args+=("-DAIRALIGN_EXTRA_PREFIX_PATH=$(IFS=';'; echo "${prefixes[*]}")"); fi
build_dir=${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}
export AIRALIGN_CUDA_BUILD_DIR=$build_dir
run_step build "$out/build.log" ./scripts/build-cuda.sh "${cmake_args[@]}"
[[ "${status[build]}" == ok* ]] || die "the build failed (log $out/build.log)"
case $build_dir in
  /*) bin=$build_dir ;;
  *) bin=$root/$build_dir ;;
esac
"$bin/airalign" info --json >"$out/info.json" 2>"$out/info.log" || die "airalign info failed (log $out/info.log)"

# ---- 2. the test suite on the device -------------------------------------------------------------------------
if ((tests)); then
  sel=()
  # Without OpenCV the suites that render or decode images cannot run; the device-taking ones that stay: pi3
  # (fixtures in f64/f32, bf16 over the full depth), common (info, devices), align (heads and training), eval, io.
  [ "$opencv" = ON ] || sel=(-R '^(pi3|common|align|eval|io)$')
  run_step tests "$out/tests.log" env AIRALIGN_TEST_DEVICE=$device \
    ctest --test-dir "$bin" --output-on-failure -j "$(nproc)" "${sel[@]}"
fi

# ---- 3. benchmarks -------------------------------------------------------------------------------------------
if ((smoke)); then
  run_step bench_device "$out/bench_device.log" "$bin/bench/bench_device" --device cpu --config tiny --size 112 \
    --batches 1,4 --reps 2 --json "$out/bench_device.json"
  if [ "$opencv" = ON ]; then
    run_step bench_extract "$out/bench_extract.log" "$bin/bench/bench_extract" --config tiny --images 6 \
      --image-size 112 --dtype bf16 --device cpu --no-naive --json "$out/bench_extract.json"
    run_step bench_pipeline "$out/bench_pipeline.log" "$bin/bench/bench_extract" --pipeline --config tiny --scenes 2 \
      --images 3 --image-size 112 --source-size 640x480 --dtype f32 --device cpu --json "$out/bench_pipeline.json"
  fi
  run_step bench_train "$out/bench_train.log" "$bin/bench/bench_train" --device cpu --rows 8192 --batch 2048 \
    --json "$out/bench_train.json"
else
  run_step bench_device "$out/bench_device.log" "$bin/bench/bench_device" --device cuda --config full --size 448 \
    --batches 1,4,16,64 --dtypes bf16,f32 --reps 3 --json "$out/bench_device.json"
  if [ "$opencv" = ON ]; then
    run_step bench_extract "$out/bench_extract.log" "$bin/bench/bench_extract" --config full --images 54 \
      --image-size 448 --dtype bf16 --device cuda --batch 0 --no-naive --json "$out/bench_extract.json"
    run_step bench_pipeline "$out/bench_pipeline.log" "$bin/bench/bench_extract" --pipeline --config full --scenes 3 \
      --images 8 --image-size 448 --source-size 4000x3000 --dtype bf16 --device cuda --batch 0 \
      --json "$out/bench_pipeline.json"
  fi
  run_step bench_train "$out/bench_train.log" "$bin/bench/bench_train" --device cuda --rows 409600 --batch 2048 \
    --json "$out/bench_train.json"
fi

# ---- 4. the summary ------------------------------------------------------------------------------------------
steps_json=$(for k in "${!status[@]}"; do printf '%s\t%s\n' "$k" "${status[$k]}"; done)
python3 - "$out" "$(($(date +%s) - t_start))" "$opencv" "$smoke" <<EOF >"$out/summary.json.tmp"
import json, os, sys
out, seconds, opencv, smoke = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4] == "1"
def load(name):
    p = os.path.join(out, name)
    return json.load(open(p)) if os.path.exists(p) else None
steps = dict(line.split("\t", 1) for line in """$steps_json""".strip().splitlines() if "\t" in line)
info = load("info.json") or {}
s = {"gpu_check": "cpu-smoke" if smoke else "cuda", "seconds": seconds, "steps": steps, "opencv": opencv == "ON",
     "libtorch": info.get("libtorch"), "cuda_compiled": info.get("cuda_compiled"),
     "cudnn_compiled": info.get("cudnn_compiled"), "cuda_devices": info.get("cuda_devices"),
     "attention": info.get("attention"), "bench_device": load("bench_device.json"),
     "bench_extract": load("bench_extract.json"), "bench_pipeline": load("bench_pipeline.json"),
     "bench_train": load("bench_train.json")}
print(json.dumps(s, indent=1))
EOF
mv "$out/summary.json.tmp" "$out/summary.json"
failed=0
for k in "${!status[@]}"; do [[ "${status[$k]}" == ok* ]] || failed=1; done
cat "$out/summary.json"
exit $failed
