#!/usr/bin/env bash
# The installed package works outside the build tree: `cmake --install` of a build into a temporary prefix, the
# example consumer examples/align_pair configured against that prefix alone (find_package(airalign)), built, and run
# on a pair of the quick demo made by the *installed* CLI, with the demo's tiny random-weight π³ and its trained
# run. The example's numbers must equal, bit for bit, the ones the demo's own Aligner wrote (summary.json). Also: the
# example configured with Torch_DIR given finds that libtorch's libraries; with a second libtorch on the machine, a
# project that found it first is refused by name, and one asking for COMPONENTS core alone builds beside it.
# Called by scripts/test.sh; AIRALIGN_BUILD_DIR picks the build (default build/).
set -euo pipefail
cd "$(dirname "$0")/.."
build=${AIRALIGN_BUILD_DIR:-build}
work=$(mktemp -d "${TMPDIR:-/tmp}/airalign-install.XXXXXX")
trap 'rm -rf "$work"' EXIT
prefix=$work/prefix

cmake --install "$build" --prefix "$prefix" >"$work/install.log"
echo "test-install: installed into $prefix: $(find "$prefix" -type f | wc -l) files"
for f in bin/airalign bin/airalign-torch include/airalign/airalign.h include/airalign/version.h \
  lib/cmake/airalign/airalignConfig.cmake lib/cmake/airalign/airalignConfigVersion.cmake; do
  [ -e "$prefix/$f" ] || { echo "test-install: $prefix/$f missing" >&2; exit 1; }
done
# Only the public headers are installed.
if [ -n "$(find "$prefix/include" -type f ! -path "$prefix/include/airalign/*.h" | head -n1)" ] ||
  [ -d "$prefix/include/airalign/pipeline" ]; then
  echo "test-install: more than the public headers were installed" >&2
  exit 1
fi

launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
# The example sees the prefix and the system only: no path into this source tree or its build.
cmake -S examples/align_pair -B "$work/example" -G Ninja -DCMAKE_BUILD_TYPE=Release "${launcher[@]}" \
  -DCMAKE_PREFIX_PATH="$prefix" >"$work/configure.log" || { cat "$work/configure.log" >&2; exit 1; }
cmake --build "$work/example" >"$work/build.log" || { cat "$work/build.log" >&2; exit 1; }
# The same with Torch_DIR given, as the package's messages advise: its Caffe2 and libraries must come from that
# libtorch too (Torch_DIR alone found the other libtorch's libtorch.so where two are installed).
own_dir=$(sed -n 's/^Torch_DIR:[A-Z]*=//p' "$build/CMakeCache.txt" | head -n1)
cmake -S examples/align_pair -B "$work/example_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release "${launcher[@]}" \
  -DCMAKE_PREFIX_PATH="$prefix" -DTorch_DIR="$own_dir" >"$work/configure_dir.log" 2>&1 ||
  { cat "$work/configure_dir.log" >&2; exit 1; }
own_lib=$(realpath "$own_dir/../../..")
if ! grep -q "^TORCH_LIBRARY:FILEPATH=$own_lib/" "$work/example_dir/CMakeCache.txt"; then
  echo "test-install: with Torch_DIR=$own_dir the example found another libtorch.so:" >&2
  grep "^TORCH_LIBRARY\|^Caffe2_DIR" "$work/example_dir/CMakeCache.txt" >&2
  exit 1
fi
if grep -F -e "$PWD/src" -e "$PWD/$build" "$work/example/build.ninja" >/dev/null; then
  echo "test-install: the example's build refers to this source tree or its build" >&2
  exit 1
fi
echo "test-install: examples/align_pair built against the installed package"

# A project that found another libtorch first is refused when it configures, naming both (it failed at link time
# with hundreds of undefined symbols). The other libtorch: Debian's or the PyTorch build's, whichever this is not.
torch_dir_of() { sed -n 's/^Torch_DIR:[A-Z]*=//p' "$1/CMakeCache.txt" 2>/dev/null | head -n1; }
own=$(torch_dir_of "$build")
other=""
for d in /usr/lib/*/cmake/Torch "$(torch_dir_of "${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}")"; do
  if [ -n "$d" ] && [ -f "$d/TorchConfig.cmake" ] && [ "$(realpath "$d")" != "$(realpath "$own")" ]; then
    other=$d
    break
  fi
done
if [ -n "$other" ]; then
  mkdir -p "$work/mismatch"
  cat >"$work/mismatch/CMakeLists.txt" <<'CMAKE'
cmake_minimum_required(VERSION 3.18)
project(mismatch LANGUAGES CXX)
find_package(Torch REQUIRED)
find_package(airalign REQUIRED)
CMAKE
  other_prefix=$(realpath "$other/../../..")
  if cmake -S "$work/mismatch" -B "$work/mismatch/build" -DTorch_DIR="$other" -DCaffe2_DIR="$other/../Caffe2" \
    -DCMAKE_PREFIX_PATH="$other_prefix;$prefix" >"$work/mismatch.log" 2>&1; then
    echo "test-install: a project on the libtorch at $other configured against this package" >&2
    exit 1
  fi
  if ! tr -s ' \n' ' ' <"$work/mismatch.log" | grep -q "airalign was built against libtorch .* but this project found libtorch"; then
    echo "test-install: a project on another libtorch failed without naming both libtorches:" >&2
    cat "$work/mismatch.log" >&2
    exit 1
  fi
  echo "test-install: a project on the libtorch at $other is refused by name"
  # ... while the torch-free part alone (COMPONENTS core) builds beside that libtorch and links none of ours
  mkdir -p "$work/core_only"
  cat >"$work/core_only/CMakeLists.txt" <<'CMAKE'
cmake_minimum_required(VERSION 3.18)
project(core_only LANGUAGES CXX)
find_package(Torch REQUIRED)
find_package(airalign REQUIRED COMPONENTS core)
add_executable(core_only main.cpp)
target_link_libraries(core_only PRIVATE airalign::core)
CMAKE
  cat >"$work/core_only/main.cpp" <<'CPP'
#include <airalign/metric.h>
#include <cstdio>
int main() {
  const auto m = airalign::eval::evaluate({10.0}, {5.0}, {20.0}, {4.0});
  std::printf("%.6f\n", m.score);
  return m.score > 0 ? 0 : 1;
}
CPP
  cmake -S "$work/core_only" -B "$work/core_only/build" -DTorch_DIR="$other" -DCaffe2_DIR="$other/../Caffe2" \
    -DCMAKE_PREFIX_PATH="$other_prefix;$prefix" "${launcher[@]}" >"$work/core_only.log" 2>&1 &&
    cmake --build "$work/core_only/build" >>"$work/core_only.log" 2>&1 && "$work/core_only/build/core_only" >/dev/null ||
    { echo "test-install: COMPONENTS core beside the libtorch at $other failed:" >&2; cat "$work/core_only.log" >&2; exit 1; }
  echo "test-install: COMPONENTS core builds and runs beside the libtorch at $other"
else
  echo "test-install: no second libtorch found (Debian's, or the PyTorch build's): the mismatch checks are not run" \
    "here (the test command runs them for the PyTorch build's package)"
fi

# A trained run to align with: the quick demo, made by the installed CLI.
AIRALIGN_HASH_CACHE=$work/hash-cache.json "$prefix/bin/airalign" demo --quick --out "$work/demo" >"$work/demo.log" 2>&1 ||
  { tail -n 30 "$work/demo.log" >&2; exit 1; }
read -r source target < <(python3 -c '
import json, sys
e = json.load(open(sys.argv[1]))["align_example"]
print(e["source"], e["target"])' "$work/demo/summary.json")
AIRALIGN_HASH_CACHE=$work/hash-cache.json "$work/example/align_pair" --weights "$work/demo/pi3-small-random.safetensors" \
  --model "$work/demo/run" "$work/demo/data/$source" "$work/demo/data/$target" >"$work/align.json"
python3 - "$work/align.json" "$work/demo/summary.json" "$work/demo/features/train/manifest.json" <<'PY'
import json, sys
got = json.load(open(sys.argv[1]))
want = json.load(open(sys.argv[2]))["align_example"]
assert got["stream_form_equal"] is True, got
for k_got, k_want in (("heading_deg", "heading_deg"), ("range_m", "range_m"),
                      ("heading_spread_deg", "heading_spread_deg"), ("range_std_m", "range_std")):
    assert got[k_got] == want[k_want], (k_got, got[k_got], want[k_want])
assert got["models"] >= 2, got
# The typed provenance (airalign/aligner.h) prints what the training store was made with, and where pi3 ran.
store = json.load(open(sys.argv[3]))
assert (got["resize"], got["dtype"]) == (store["resize_method"], store["compute_dtype"]), (got, store)
assert got["device"] == "cpu", got
print("test-install: align_pair equals the demo's Aligner: heading %.6f deg, range %.6f m (%d models, libtorch %s)"
      % (got["heading_deg"], got["range_m"], got["models"], got["libtorch"]))
PY
