#!/usr/bin/env bash
# The README's cost table in one run: the same benchmarks on both libtorch stacks, one after the other on this
# machine, each against its own GEMM rate measured in the same process:
#   bench_device  full-size pi3 (random weights) at 448: one decoder block (frame and global), the full forward
#                 per pair and the feature path per unordered pair, bf16 and f32, median of 3 (bench/bench_device.cpp)
#   bench_train   head training at the paper's sizes, samples/s and the projected schedule (bench/bench_train.cpp)
#   bench_pi3     (--with-load) a real checkpoint load from a 3.8 GB file and the first pair after it against a
#                 warm one, on the PyTorch stack (bench/bench_pi3.cpp)
# bf16 is measured only where the CPU runs it natively (avx512_bf16 or AMX; elsewhere it is emulated, several times
# slower than f32, and --dtype auto never picks it): --dtypes bf16,f32 forces it.
# It needs build/ and build-cuda/ with the benchmarks (./scripts/test.sh builds both) and python3 for the table.
# Results: OUT/*.json, OUT/*.log and OUT/table.md (default bench-stacks/). Run it on an otherwise idle machine:
# every other process shows up in the figures. OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE are left as they are set.
#   scripts/bench-stacks.sh [--out DIR] [--with-load] [--batches 1,4] [--dtypes bf16,f32]
set -euo pipefail
cd "$(dirname "$0")/.."
out=bench-stacks
with_load=0
batches=1
dtypes=""
while (($#)); do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --with-load) with_load=1; shift ;;
    --batches) batches=$2; shift 2 ;;
    --dtypes) dtypes=$2; shift 2 ;;
    -h | --help) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench-stacks: unknown option $1" >&2; exit 2 ;;
  esac
done
declare -A dirs=([1.13]=build [2.x]=build-cuda)
for s in 1.13 2.x; do
  for b in bench_device bench_train; do
    [ -x "${dirs[$s]}/bench/$b" ] || {
      echo "bench-stacks: ${dirs[$s]}/bench/$b is missing: build both stacks with the benchmarks (./scripts/test.sh)" >&2
      exit 1
    }
  done
done
command -v python3 >/dev/null || { echo "bench-stacks: python3 is needed for the table" >&2; exit 1; }
mkdir -p "$out"
if [ -z "$dtypes" ]; then
  if grep -qwE 'avx512_bf16|amx_bf16' /proc/cpuinfo; then dtypes=bf16,f32; else
    dtypes=f32
    echo "bench-stacks: this CPU has no native bf16 (no avx512_bf16, no AMX): f32 only (--dtypes bf16,f32 forces bf16)"
  fi
fi
first=${dtypes%%,*}
echo "bench-stacks: $(date -u +%FT%TZ), $(nproc) CPUs, load $(cut -d' ' -f1-3 /proc/loadavg)," \
  "OPENBLAS_CORETYPE=${OPENBLAS_CORETYPE:-(unset)} OPENBLAS_L2_SIZE=${OPENBLAS_L2_SIZE:-(unset)}"
for s in 1.13 2.x; do
  d=${dirs[$s]}
  echo "bench-stacks: == libtorch $s ($d)"
  "$d/bench/bench_device" --config full --batches "$batches" --dtypes "$dtypes" --reps 3 --json "$out/device-$s.json" | tee "$out/device-$s.log"
  "$d/bench/bench_train" --json "$out/train-$s.json" 2>&1 | tee "$out/train-$s.log"
done
if ((with_load)); then
  echo "bench-stacks: == checkpoint load and first pair (build-cuda)"
  build-cuda/bench/bench_pi3 --dtype "$first" --benchmark_filter='Gemm' 2>&1 | tee "$out/load-2.x.log"
fi
python3 - "$out" <<'EOF'
import json, os, sys
out = sys.argv[1]
rows = ["| step | dtype | " + " | ".join(f"libtorch {s}" for s in ("1.13", "2.x")) + " |", "| --- | --- | --- | --- |"]
dev = {s: json.load(open(os.path.join(out, f"device-{s}.json"))) for s in ("1.13", "2.x")}
def cell(s, pick):
    r = pick(dev[s])
    if r is None or "error" in r: return "failed" if r else "-"
    g = dev[s]["gemm_tflops"][r["dtype"]]
    return f"{r['seconds']:.3f} s, {1e3 * r['tflops']:.0f} GFLOP/s = {100 * r['tflops'] / g:.0f}% of GEMM"
for dt in [d for d in ("bf16", "f32") if any(r["dtype"] == d for r in dev["2.x"]["runs"])]:
    rows.append(f"| GEMM of the decoder MLP's shape (x·[1024 x 4096]) | {dt} | " +
                " | ".join(f"{1e3 * dev[s]['gemm_tflops'][dt]:.0f} GFLOP/s" for s in dev) + " |")
    for kind in ("frame", "global"):
        rows.append(f"| one decoder block, {kind} attention | {dt} | " + " | ".join(
            cell(s, lambda j: next((b for b in j["blocks"] if b["dtype"] == dt and b["kind"] == kind), None))
            for s in dev) + " |")
    for what, label in (("forward", "full π³ forward, per pair"), ("features", "feature path, per unordered pair")):
        for B in sorted({r["batch_pairs"] for j in dev.values() for r in j["runs"]}):
            rows.append(f"| {label} (batch {B}) | {dt} | " + " | ".join(
                cell(s, lambda j: next((r for r in j["runs"] if r["dtype"] == dt and r["what"] == what
                                        and r["batch_pairs"] == B), None)) for s in dev) + " |")
tr = {s: json.load(open(os.path.join(out, f"train-{s}.json"))) for s in ("1.13", "2.x")}
def flat(j, pre=""):
    for k, v in j.items():
        if isinstance(v, dict): yield from flat(v, pre + k + ".")
        else: yield pre + k, v
for key in sorted({k for j in tr.values() for k, v in flat(j) if "samples_per_s" in k or "projected" in k}):
    vals = [dict(flat(tr[s])).get(key) for s in tr]
    fmt = lambda v: "-" if v is None else (f"{v:,.0f}" if isinstance(v, (int, float)) else str(v))
    rows.append(f"| head training: {key} | f32 | " + " | ".join(fmt(v) for v in vals) + " |")
cpu = dev["2.x"]["device_name"]
text = f"CPU: {cpu}, {dev['2.x']['threads']} threads; full-size π³ (random weights) at {dev['2.x']['image_size']}².\n\n" + "\n".join(rows) + "\n"
open(os.path.join(out, "table.md"), "w").write(text)
print(text)
EOF
