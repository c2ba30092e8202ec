#!/usr/bin/env bash
# Builds airalign's libFuzzer targets (tests/fuzz/fuzz_<name>.cpp; clang, ASan + UBSan) and runs them one after
# another, each for a bounded time over its seed corpus (tests/fuzz/<name>/, read-only) plus a work corpus kept in
# the build tree (BUILD/fuzz/corpus/<name>/, so later runs start from what earlier ones found).
#
#   scripts/fuzz.sh                      every target, 600 s each
#   scripts/fuzz.sh --seconds 60 labels  only fuzz_labels, 60 s
#
# Environment: AIRALIGN_FUZZ_BUILD_DIR (default build-san), AIRALIGN_FUZZ_JOBS (ninja -j, default 2).
# Per target it prints executions, exec/s, corpus size (units/bytes in libFuzzer's corpus, and how many files the
# work corpus holds) and whether a crash artifact was written; logs go to
# BUILD/fuzz/logs/<name>.log and artifacts (crash-*, leak-*, timeout-*, oom-*) to BUILD/fuzz/artifacts/<name>/.
# Exit status: 1 when any target found something, 2 on a usage error.
set -euo pipefail

cd "$(dirname "$0")/.."
root=$(pwd)
seconds=600
targets=()
while (($#)); do
  case "$1" in
    --seconds)
      [[ $# -ge 2 && "$2" =~ ^[0-9]+$ && "$2" -gt 0 ]] || { echo "fuzz.sh: --seconds needs a positive integer" >&2; exit 2; }
      seconds=$2
      shift 2
      ;;
    -h | --help)
      sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'
      exit 0
      ;;
    -*)
      echo "fuzz.sh: unknown option $1" >&2
      exit 2
      ;;
    *)
      targets+=("${1#fuzz_}")
      shift
      ;;
  esac
done

all=()
for src in tests/fuzz/fuzz_*.cpp; do
  n=$(basename "$src" .cpp)
  all+=("${n#fuzz_}")
done
((${#targets[@]})) || targets=("${all[@]}")
for t in "${targets[@]}"; do
  [ -f "tests/fuzz/fuzz_$t.cpp" ] || { echo "fuzz.sh: no target \"$t\" (have: ${all[*]})" >&2; exit 2; }
done

./scripts/setup.sh

build=${AIRALIGN_FUZZ_BUILD_DIR:-build-san}
cxx=$(command -v clang++ || command -v clang++-14 || true)
cc=$(command -v clang || command -v clang-14 || true)
[ -n "$cxx" ] && [ -n "$cc" ] || { echo "fuzz.sh: clang not found (scripts/setup.sh installs clang)" >&2; exit 2; }
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
if [ ! -f "$build/build.ninja" ]; then
  cmake -S . -B "$build" -G Ninja "${launcher[@]}" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER="$cxx" \
    -DCMAKE_C_COMPILER="$cc" -DAIRALIGN_FUZZ=ON -DAIRALIGN_BUILD_BENCH=OFF
fi
ninja -C "$build" -j "${AIRALIGN_FUZZ_JOBS:-2}" "${targets[@]/#/fuzz_}"

# The sanitizer settings of the CTest run (CMakeLists.txt, AIRALIGN_SANITIZER_ENV).
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:strict_string_checks=1:malloc_context_size=6:quarantine_size_mb=64}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$root/tests/sanitizers/lsan.supp:print_suppressions=0}

found=0
summary=()
for t in "${targets[@]}"; do
  bin="$build/fuzz/fuzz_$t"
  corpus="$build/fuzz/corpus/$t"
  artifacts="$build/fuzz/artifacts/$t"
  log="$build/fuzz/logs/$t.log"
  mkdir -p "$corpus" "$artifacts" "$(dirname "$log")"
  dict=()
  [ -f "tests/fuzz/$t.dict" ] && dict=(-dict="tests/fuzz/$t.dict")
  before=$(ls "$artifacts" | sort)
  echo "fuzz.sh: fuzz_$t for ${seconds}s (log $log)"
  rc=0
  "$bin" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="$artifacts/" "${dict[@]}" "$corpus" "tests/fuzz/$t" >"$log" 2>&1 || rc=$?
  new=$(comm -13 <(echo "$before") <(ls "$artifacts" | sort) | sed '/^$/d' || true)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -n1)
  corp=$(grep -o 'corp: [0-9]*/[0-9A-Za-z]*' "$log" | tail -n1 | cut -d' ' -f2 || true)
  saved=$(find "$corpus" -type f | wc -l)
  if [ -n "$new" ] || [ "$rc" -ne 0 ]; then
    found=1
    what="FOUND (exit $rc): $(echo "$new" | sed "s|^|$artifacts/|" | tr '\n' ' ')"
  else
    what="no crash"
  fi
  line=$(printf '%-16s %11s execs %7s exec/s  corpus %-12s (%s in %s)  %s' "$t" "${execs:-?}" "${rate:-?}" \
    "${corp:-?}" "$saved" "$corpus" "$what")
  echo "$line"
  summary+=("$line")
done

echo
echo "fuzz.sh: ${seconds}s per target, build $build"
printf '%s\n' "${summary[@]}"
exit "$found"
