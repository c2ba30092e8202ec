#!/usr/bin/env bash
# The full-size π³ figures of docs/follow.md §3: how long one camera frame takes through the Aligner's stream form
# with the published π³ size, on this machine. No published checkpoint is needed: the weights are seeded random ones
# in the published layout (`make-weights --preset full`, 3.8 GB), the heads a short training run on a small
# synthetic train split extracted with them. Random weights cost what the real ones cost; the numbers they give
# mean nothing.
#
#   bench/full_size_follow.sh WORK [--size 448] [--frames 3] [--compare 4] [--device cpu] [--dtype auto]
#                             [--config PI3.json] [--json OUT]
#
# WORK keeps the checkpoint, the data, the store and the run, so a second call only reruns the benchmark (every step
# resumes). --size: π³'s input side (a multiple of 14). --frames: timed frames after 3 warm-up ones. --compare: the
# interleaved two-image / stream-form rounds. --device: where π³ and the heads run. --dtype: π³'s compute dtype for
# the store, and so for the Aligner (auto: bf16 where the device runs it natively, else f32). --config: another π³
# size than the published one, written into the checkpoint (scripts/gpu-check.sh --cpu-smoke passes the tiny test
# config). --json: where the figures go (default WORK/follow-SIZE.json). Needs a build with
# -DAIRALIGN_BUILD_BENCH=ON (AIRALIGN_BUILD_DIR, default the checkout's build/). Run it alone on the machine; at
# 448 px on a 2-core CPU it takes about a quarter of an hour.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
usage="usage: bench/full_size_follow.sh WORK [--size N] [--frames N] [--compare N] [--device D] [--dtype T]"
usage+=" [--config F] [--json F]"
work=${1:?$usage}
shift
size=448 frames=3 compare=4 device=cpu dtype=auto config="" json=""
while (($#)); do
  (($# >= 2)) || { echo "full_size_follow: $1 needs a value; $usage" >&2; exit 2; }
  case "$1" in
    --size) size=$2 ;;
    --frames) frames=$2 ;;
    --compare) compare=$2 ;;
    --device) device=$2 ;;
    --dtype) dtype=$2 ;;
    --config) config=$2 ;;
    --json) json=$2 ;;
    *) echo "full_size_follow: unknown argument $1; $usage" >&2; exit 2 ;;
  esac
  shift 2
done
build=${AIRALIGN_BUILD_DIR:-$root/build}
A=$build/airalign
[ -x "$A" ] && [ -x "$build/bench/bench_follow" ] ||
  { echo "full_size_follow: needs $A and $build/bench/bench_follow (scripts/build.sh -DAIRALIGN_BUILD_BENCH=ON)" >&2
    exit 2; }
mkdir -p "$work"
json=${json:-$work/follow-$size.json}
t0=$(date +%s)
if [ -n "$config" ]; then
  weights=$work/pi3-$(basename "$config" .json)-random.safetensors
  [ -f "$weights" ] || "$A" make-weights --config "$config" --seed 7 --out "$weights"
else
  weights=$work/pi3-full-random.safetensors
  [ -f "$weights" ] || "$A" make-weights --preset full --seed 7 --out "$weights"
fi
# 4 train buildings of 4 frames, 3 ordered pairs each: enough for 2 folds of a few rows; no test split is needed.
"$A" synth --out "$work/data" --train-scenes 4 --test-scenes 0 --frames 4 --image-size 512 --seed 7
store=$work/features-$size-$dtype-${device//:/}
run=$work/run-$size-$dtype-${device//:/}
"$A" extract --data "$work/data" --split train --weights "$weights" --out "$store" \
  --image-size "$size" --pairs-per-scene 3 --device "$device" --dtype "$dtype"
"$A" train --features "$store" --out "$run" --folds 2 --epochs 5 --batch 8 --hidden 32 --device "$device"
echo "full_size_follow: checkpoint, store and run ready in $(($(date +%s) - t0)) s"
"$build/bench/bench_follow" --weights "$weights" --model "$run" --device "$device" \
  --frames "$frames" --compare "$compare" --json "$json"
echo "full_size_follow: figures in $json"
