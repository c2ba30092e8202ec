#!/usr/bin/env bash
# The GPU check: one prepared script for a machine with a CUDA GPU and PyTorch installed (such as a node with one
# H100 or H200 and nothing reachable from it). In order, each step with a time budget it is stopped at:
#   build           build-cuda/ against the installed PyTorch (scripts/build-cuda.sh, all cores); build dependencies
#                   the machine lacks come from .deps/gpu-bundle/ (scripts/gpu-bundle.sh makes it on a connected
#                   Debian machine)
#   tests           the test suite with AIRALIGN_TEST_DEVICE=cuda (the device-taking tests run on the GPU)
#   bench_device    full pi3 forward per pair and the feature path per unordered pair, bf16 and f32, at 1, 4, 16
#                   and 64 pairs per call: TFLOP/s, fraction of the same run's GEMM rate, peak GPU memory
#   bench_attention global attention over 2 and 8 views: fused, plain and query-blocked, time and peak memory
#   bench_extract   a 54-image synthetic scene extracted at 448 with full-size random weights: pairs/s and the
#                   projected hours for all PairUAV train + test pairs
#   bench_pipeline  3 scenes of 8 12-MP JPEGs: the engine against the backbone alone and against --no-overlap
#                   (without OpenCV both extraction benchmarks run on lossless PPM scenes, read by airalign itself)
#   bench_train     head training at the paper's sizes: samples/s
#   bench_follow    the on-board loop (bench/full_size_follow.sh): full-size random weights, a short run on a small
#                   synthetic store at 448 in bf16, then 100 camera frames through the Aligner's stream form: open
#                   times, per-frame latency, frames/s, fraction of the same run's GEMM rate, peak memory
# The summary (OUT/summary.json) is rewritten after every step, so a run cut short still returns what finished; it
# names every step with its state (ok, FAILED, TIMED OUT, SKIPPED, omitted) and seconds. The script exits 0 only
# when every step it was to run is ok: a failed, timed-out or skipped step (a benchmark left out because this
# machine cannot run it) makes it exit 1. Sized for under 10 minutes on a 16-core H100 machine (the budgets below).
# Options:
#   --out DIR          results and logs (default gpu-check/)
#   --cpu-smoke        the same steps on the CPU with a tiny pi3 and small sizes (checks the script itself)
#   --skip-tests       no test suite (recorded as omitted; does not fail the run)
#   --steps A,B,...    only these steps (the others are recorded as omitted)
#   --fail-step NAME   run NAME as a command that fails (to check that a failure reaches the exit code and JSON)
# Environment: AIRALIGN_TORCH_PREFIX (an installed PyTorch, else python3's), AIRALIGN_BUILD_JOBS,
# AIRALIGN_CUDA_BUILD_DIR (default build-cuda).
set -uo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
out=gpu-check
smoke=0
only=""
fail_step=""
omit=()
while (($#)); do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --cpu-smoke) smoke=1; shift ;;
    --skip-tests) omit+=(tests); shift ;;
    --steps) only=",$2,"; shift 2 ;;
    --fail-step) fail_step=$2; shift 2 ;;
    -h | --help) sed -n '2,28p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "gpu-check: unknown option $1" >&2; exit 2 ;;
  esac
done
mkdir -p "$out"
out=$(cd "$out" && pwd)
t_start=$(date +%s)
log() { echo "gpu-check [$(($(date +%s) - t_start)) s]: $*" >&2; }
all_steps=(build tests bench_device bench_attention bench_extract bench_pipeline bench_train bench_follow)
declare -A status seconds budget
order=()

# ---- budgets (seconds), from each step's work and the CPU-smoke runs --------------------------------------------
# On an H100 (about 990 TFLOP/s dense bf16, 60 f32 without TF32), 16 cores:
#   build: 51 targets, 590 s on 2 cores here (no CUDA sources of our own) => about 75 s on 16, budget 140.
#   tests: the suite took 115-135 s on 2 cores (ctest -j2); on 16 its longest binaries bound it, budget 150.
#   bench_device: 85 pairs per dtype (1+4+16+64), each call 4 times (warm-up + 3), 7.7 TFLOP per pair (forward 4.74
#     + feature path 2.97): 2.6 PFLOP per dtype, about 60 s in f32 at 45 TFLOP/s and 10 s in bf16.
#   bench_attention: 8 views = 8232 tokens, 4.4 TFLOP per plain call in f32, 4 calls per form: ~1 s each.
#   bench_extract: 54 images => 1485 unordered pairs x 2.97 TFLOP + 54 encoders x 0.9 TFLOP = 4.5 PFLOP in bf16:
#     ~20 s at 30 % of the bf16 peak, plus the checkpoint (3.8 GB) made and hashed.
#   bench_pipeline: 3 scenes of 8 12-MP JPEGs (84 pairs) x 3 runs x 1 round, the JPEGs made first on the CPU.
#   bench_train: 409,600 rows at batch 2048, one epoch per variant: seconds.
#   bench_follow: the checkpoint made again (3.8 GB), 12 pairs extracted (36 TFLOP), 2 x 5 epochs of 6 rows, then
#     4 opens, 103 frames and 20 two-image / stream rounds at 3.7 TFLOP per frame (about 0.4 PFLOP): the opens and
#     the checkpoint dominate.
# The sum is 570 s; each step is stopped at its budget (a hung step cannot take the rest of a lease).
if ((smoke)); then
  # Here (2 cores, the tiny pi3) the CPU-smoke steps took: build of an existing tree seconds (a fresh one about 10
  # min plus the PyTorch download), tests 115-135 s, every benchmark under a minute.
  budget=([build]=3600 [tests]=1200 [bench_device]=300 [bench_attention]=300 [bench_extract]=300
    [bench_pipeline]=300 [bench_train]=300 [bench_follow]=300)
else
  budget=([build]=140 [tests]=150 [bench_device]=75 [bench_attention]=15 [bench_extract]=45 [bench_pipeline]=30
    [bench_train]=15 [bench_follow]=100)
fi
total_budget=0
for s in "${all_steps[@]}"; do total_budget=$((total_budget + budget[$s])); done
log "budgets (s): $(for s in "${all_steps[@]}"; do printf '%s %s, ' "$s" "${budget[$s]}"; done)total $total_budget"

wanted() {  # a step the user asked for
  local s=$1 o
  [ -z "$only" ] || [[ "$only" == *",$s,"* ]] || return 1
  for o in "${omit[@]+"${omit[@]}"}"; do [ "$o" = "$s" ] && return 1; done
  return 0
}

write_summary() {
  local steps_tsv=""
  local k
  for k in "${order[@]+"${order[@]}"}"; do steps_tsv+="$k"$'\t'"${status[$k]}"$'\t'"${seconds[$k]:-0}"$'\t'"${budget[$k]:-0}"$'\n'; done
  python3 - "$out" "$(($(date +%s) - t_start))" "${opencv:-unknown}" "$smoke" "$steps_tsv" <<'EOF' >"$out/summary.json.tmp" &&
import json, os, sys
out, secs, opencv, smoke, steps_tsv = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4] == "1", sys.argv[5]
def load(name):
    p = os.path.join(out, name)
    try:
        return json.load(open(p)) if os.path.exists(p) else None
    except ValueError as e:
        return {"unreadable": str(e)}
steps = {}
for line in steps_tsv.strip().splitlines():
    name, state, s, b = line.split("\t")
    steps[name] = {"state": state, "seconds": int(s), "budget_seconds": int(b)}
info = load("info.json") or {}
bad = [k for k, v in steps.items() if not (v["state"] == "ok" or v["state"].startswith("omitted"))]
s = {"gpu_check": "cpu-smoke" if smoke else "cuda", "seconds": secs, "passed": not bad, "not_ok": bad,
     "steps": steps, "opencv": opencv == "ON",
     "libtorch": info.get("libtorch"), "cuda_compiled": info.get("cuda_compiled"),
     "cudnn_compiled": info.get("cudnn_compiled"), "cuda_devices": info.get("cuda_devices"),
     "cpu": info.get("cpu"), "attention": info.get("attention")}
for b in ("bench_device", "bench_attention", "bench_extract", "bench_pipeline", "bench_train", "bench_follow"):
    s[b] = load(b + ".json")
print(json.dumps(s, indent=1))
EOF
    mv "$out/summary.json.tmp" "$out/summary.json"
}

record() {  # name state seconds
  local n=$1
  [[ " ${order[*]+"${order[*]}"} " == *" $n "* ]] || order+=("$n")
  status[$n]=$2
  seconds[$n]=$3
  log "$n: $2 (${3} s of ${budget[$n]:-?} s)"
  write_summary
}

run_step() {  # name command...: runs under its budget, records the state, never stops the script
  local name=$1
  shift
  if ! wanted "$name"; then record "$name" "omitted (not asked for)" 0; return 0; fi
  [ "$name" = "$fail_step" ] && set -- sh -c "echo 'gpu-check: --fail-step $name: this step fails on purpose' >&2; exit 3"
  local logf=$out/$name.log t0 rc
  t0=$(date +%s)
  log "$name (budget ${budget[$name]} s) ..."
  timeout --signal=TERM --kill-after=15 "${budget[$name]}" "$@" >"$logf" 2>&1
  rc=$?
  local dt=$(($(date +%s) - t0))
  if [ $rc -eq 0 ]; then
    record "$name" ok "$dt"
  else
    if [ $rc -eq 124 ] || [ $rc -eq 137 ]; then
      record "$name" "TIMED OUT after its ${budget[$name]} s budget, log $logf" "$dt"
    else
      record "$name" "FAILED (exit $rc), log $logf" "$dt"
    fi
    tail -n 20 "$logf" >&2
  fi
}

skip_step() {  # name reason: a step this machine cannot run (fails the run when it was asked for)
  if wanted "$1"; then record "$1" "SKIPPED: $2" 0; else record "$1" "omitted (not asked for)" 0; fi
}

finish() {
  write_summary
  cat "$out/summary.json"
  local k
  for k in "${order[@]+"${order[@]}"}"; do
    [[ "${status[$k]}" == ok || "${status[$k]}" == omitted* ]] || { log "not ok: $k: ${status[$k]}"; exit 1; }
  done
  log "every step ok"
  exit 0
}

device=cuda
if ((smoke)); then device=cpu; fi

# ---- the build -----------------------------------------------------------------------------------------------
have_header() { echo "#include <$1>" | ${CXX:-c++} -std=c++17 -x c++ -fsyntax-only - 2>/dev/null; }
prefixes=()
missing=()
for h in nlohmann/json.hpp CLI/CLI.hpp spdlog/spdlog.h fmt/format.h gtest/gtest.h benchmark/benchmark.h; do
  have_header "$h" || missing+=("$h")
done
if ((${#missing[@]})) || [ -n "${AIRALIGN_GPU_CHECK_FORCE_BUNDLE:-}" ]; then
  bundle=$root/.deps/gpu-bundle
  if ! ls "$bundle"/*.deb >/dev/null 2>&1 || ! command -v dpkg >/dev/null; then
    opencv=unknown
    skip_step build "this machine lacks ${missing[*]:-(forced)} and there is no $bundle (or no dpkg): run scripts/gpu-bundle.sh on a connected Debian 12 machine and bring .deps/gpu-bundle along"
    for s in "${all_steps[@]:1}"; do skip_step "$s" "no build"; done
    finish
  fi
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
[ "$opencv" = ON ] || log "no OpenCV here: the build reads PPM images only; the extraction benchmarks run on PPM scenes"
cmake_args=(-DAIRALIGN_WITH_OPENCV=$opencv -DAIRALIGN_BUILD_TESTS=ON -DAIRALIGN_BUILD_BENCH=ON)
if ((${#prefixes[@]})); then cmake_args+=("-DAIRALIGN_EXTRA_PREFIX_PATH=$(IFS=';'; echo "${prefixes[*]}")"); fi
build_dir=${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}
export AIRALIGN_CUDA_BUILD_DIR=$build_dir
case $build_dir in
  /*) bin=$build_dir ;;
  *) bin=$root/$build_dir ;;
esac
run_step build ./scripts/build-cuda.sh "${cmake_args[@]}"
if [ ! -x "$bin/airalign" ]; then
  for s in "${all_steps[@]:1}"; do skip_step "$s" "no build (the build step did not leave $bin/airalign)"; done
  finish
fi
"$bin/airalign" info --json >"$out/info.json" 2>"$out/info.log" || log "airalign info failed (log $out/info.log)"

# ---- the test suite on the device -------------------------------------------------------------------------------
sel=()
# Without OpenCV the suites whose tests render JPEG/WebP scenes or decode them cannot run; the device-taking ones
# that stay: pi3 (fixtures in f64/f32, bf16 over the full depth), common (info, devices), align (heads and
# training), eval, io.
[ "$opencv" = ON ] || sel=(-R '^(pi3|common|align|ablate|eval|io)$')
run_step tests env AIRALIGN_TEST_DEVICE=$device ctest --test-dir "$bin" --output-on-failure -j "$(nproc)" \
  "${sel[@]+"${sel[@]}"}"

# ---- benchmarks ------------------------------------------------------------------------------------------------
B=$bin/bench
if ((smoke)); then
  run_step bench_device "$B/bench_device" --device cpu --config tiny --size 112 --batches 1,4 --reps 2 \
    --json "$out/bench_device.json"
  run_step bench_attention "$B/bench_attention" --device cpu --frames 2 --tokens-per-frame 200 --heads 4 --reps 2 \
    --json "$out/bench_attention.json"
else
  run_step bench_device "$B/bench_device" --device cuda --config full --size 448 --batches 1,4,16,64 \
    --dtypes bf16,f32 --reps 3 --json "$out/bench_device.json"
  run_step bench_attention "$B/bench_attention" --device cuda --dtype bf16 --frames 2,8 --reps 3 \
    --json "$out/bench_attention.json"
fi
# Without OpenCV the scenes are written and read as lossless PPM (airalign's own reader: the figures are then the
# engine's on PPM files, not on JPEG decoding, and the JSON says image_format "ppm").
fmt=pairuav
[ "$opencv" = ON ] || fmt=ppm
if ((smoke)); then
  run_step bench_extract "$B/bench_extract" --config tiny --images 6 --image-size 112 --dtype bf16 --device cpu \
    --no-naive --image-format $fmt --json "$out/bench_extract.json"
  run_step bench_pipeline "$B/bench_extract" --pipeline --config tiny --scenes 2 --images 3 --image-size 112 \
    --source-size 640x480 --dtype f32 --device cpu --image-format $fmt --json "$out/bench_pipeline.json"
else
  run_step bench_extract "$B/bench_extract" --config full --images 54 --image-size 448 --dtype bf16 --device cuda \
    --batch 0 --no-naive --image-format $fmt --json "$out/bench_extract.json"
  run_step bench_pipeline "$B/bench_extract" --pipeline --config full --scenes 3 --images 8 --image-size 448 \
    --source-size 4000x3000 --dtype bf16 --device cuda --batch 0 --image-format $fmt --json "$out/bench_pipeline.json"
fi
if ((smoke)); then
  run_step bench_train "$B/bench_train" --device cpu --rows 8192 --batch 2048 --json "$out/bench_train.json"
else
  run_step bench_train "$B/bench_train" --device cuda --rows 409600 --batch 2048 --json "$out/bench_train.json"
fi
if ((smoke)); then
  run_step bench_follow env AIRALIGN_BUILD_DIR="$bin" ./bench/full_size_follow.sh "$out/follow" \
    --config tests/data/pi3_tiny/config.json --size 112 --frames 5 --compare 2 --device cpu \
    --json "$out/bench_follow.json"
else
  run_step bench_follow env AIRALIGN_BUILD_DIR="$bin" ./bench/full_size_follow.sh "$out/follow" --size 448 \
    --frames 100 --compare 20 --device cuda --json "$out/bench_follow.json"
fi
finish
