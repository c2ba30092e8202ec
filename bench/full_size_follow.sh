#!/usr/bin/env bash
# The full-size π³ figure of docs/follow.md §3: how long one camera frame takes through the Aligner's stream form
# with the published π³ size, on this machine. No published checkpoint is needed: the weights are seeded random ones
# in the published layout (`make-weights --preset full`, 3.8 GB), the heads a short training run on a small
# synthetic train split extracted with them. Random weights cost what the real ones cost; the numbers they give
# mean nothing.
#
#   bench/full_size_follow.sh WORK [SIZE=448] [FRAMES=3] [COMPARE=4]
#
# WORK keeps the checkpoint, the data, the store and the run, so a second call only reruns the benchmark (every step
# resumes). SIZE is π³'s input side (a multiple of 14), FRAMES the timed frames after 3 warm-up ones, COMPARE the
# interleaved two-image / stream-form rounds. Needs build/ with -DAIRALIGN_BUILD_BENCH=ON (AIRALIGN_BUILD_DIR to use
# another build). Run it alone on the machine; at 448 px on a 2-core CPU it takes about half an hour.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:?usage: bench/full_size_follow.sh WORK [SIZE] [FRAMES] [COMPARE]}
size=${2:-448}
frames=${3:-3}
compare=${4:-4}
build=${AIRALIGN_BUILD_DIR:-build}
A=$build/airalign
[ -x "$A" ] && [ -x "$build/bench/bench_follow" ] ||
  { echo "full_size_follow: needs $A and $build/bench/bench_follow (scripts/build.sh -DAIRALIGN_BUILD_BENCH=ON)" >&2; exit 2; }
mkdir -p "$work"
weights=$work/pi3-full-random.safetensors
t0=$(date +%s)
[ -f "$weights" ] || "$A" make-weights --preset full --seed 7 --out "$weights"
# 4 train buildings of 4 frames, 3 ordered pairs each: enough for 2 folds of a few rows; no test split is needed.
"$A" synth --out "$work/data" --train-scenes 4 --test-scenes 0 --frames 4 --image-size 512 --seed 7
"$A" extract --data "$work/data" --split train --weights "$weights" --out "$work/features-$size" \
  --image-size "$size" --pairs-per-scene 3
"$A" train --features "$work/features-$size" --out "$work/run-$size" --folds 2 --epochs 5 --batch 8 --hidden 32
echo "full_size_follow: checkpoint, store and run ready in $(($(date +%s) - t0)) s"
"$build/bench/bench_follow" --weights "$weights" --model "$work/run-$size" --frames "$frames" --compare "$compare" \
  --json "$work/follow-$size.json"
echo "full_size_follow: figures in $work/follow-$size.json"
