#!/usr/bin/env bash
# Builds airalign against PyTorch's own libtorch 2.x with CUDA compiled in, into build-cuda/ (the CLI lands at
# build-cuda/airalign, the same two binaries as build/). Extra arguments go to CMake.
#
# Which libtorch, first match wins:
#   AIRALIGN_TORCH_PREFIX=DIR   an installed PyTorch: DIR is the torch package folder (the one holding
#                               share/cmake/Torch), the site-packages folder above it, or an unpacked libtorch
#   python3 -c 'import torch'   the PyTorch of the python3 on PATH, when it has CUDA (GPU machines)
#   CACHE/torch-<pin>/          otherwise PyTorch <pin> from PyPI, unpacked once per machine into a cache outside
#                               the clone (CACHE: $AIRALIGN_CACHE, else /var/cache/airalign for root, else
#                               $XDG_CACHE_HOME/airalign or ~/.cache/airalign), so that every clone and CI run of
#                               this machine shares it (root's home is closed to the other users that must load
#                               the libraries, such as the test suite's commands run as nobody): the
#                               torch wheel (headers, libraries, CMake config) and the NVIDIA runtime wheels it pins
#                               (cuDNN, NCCL, cuBLAS, ...), laid out as pip lays out site-packages, so that libtorch's
#                               own RPATH finds them and nobody sets LD_LIBRARY_PATH. The wheels stay in
#                               CACHE/wheels/ and are checked against their SHA-256 before each unpack
#                               (scripts/fetch-torch.sh). A clone's own .deps/torch-<pin>/ (older layout) still wins.
#
# The pin is PyTorch 2.11.0: its PyPI wheel is built for CUDA 13.0, the toolkit of these machines and of the GPU
# machines (which carry 2.11.0+cu130 themselves), and with the C++11 ABI that Debian's libraries use.
# Environment: AIRALIGN_TORCH_VERSION (default 2.11.0), AIRALIGN_CUDA_BUILD_DIR (default build-cuda),
# AIRALIGN_CUDA_ARCHS (default "8.0;9.0": A100, H100/H200), AIRALIGN_BUILD_JOBS, AIRALIGN_BUILD_TARGETS.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

pin=${AIRALIGN_TORCH_VERSION:-2.11.0}
build_dir=${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}
log() { echo "build-cuda: $*" >&2; }
die() { echo "build-cuda: error: $*" >&2; exit 1; }

# The torch package folder (holding share/cmake/Torch/TorchConfig.cmake) for a user-given DIR.
torch_dir_of() {
  local d=$1
  for c in "$d" "$d/torch" "$d/libtorch"; do
    [ -f "$c/share/cmake/Torch/TorchConfig.cmake" ] && { (cd "$c" && pwd); return 0; }
  done
  return 1
}

torch_dir=""
if [ -n "${AIRALIGN_TORCH_PREFIX:-}" ]; then
  torch_dir=$(torch_dir_of "$AIRALIGN_TORCH_PREFIX") ||
    die "AIRALIGN_TORCH_PREFIX=$AIRALIGN_TORCH_PREFIX holds no share/cmake/Torch/TorchConfig.cmake (give the torch package folder, the site-packages folder above it, or an unpacked libtorch)"
  log "libtorch from AIRALIGN_TORCH_PREFIX: $torch_dir"
elif command -v python3 >/dev/null &&
  info=$(python3 -c 'import torch, os; print(os.path.dirname(torch.__file__)); print(torch.__version__); print(torch.version.cuda or "")' 2>/dev/null); then
  py_dir=$(sed -n 1p <<<"$info"); py_ver=$(sed -n 2p <<<"$info"); py_cuda=$(sed -n 3p <<<"$info")
  if [ -z "$py_cuda" ]; then
    log "python3's torch $py_ver ($py_dir) has no CUDA: using the pinned PyTorch $pin instead"
  elif [ "${py_ver%%.*}" -lt 2 ]; then
    log "python3's torch $py_ver is older than 2.x: using the pinned PyTorch $pin instead"
  else
    torch_dir=$(torch_dir_of "$py_dir") || die "python3's torch at $py_dir has no CMake config (share/cmake/Torch)"
    log "libtorch from python3's PyTorch $py_ver (CUDA $py_cuda): $torch_dir"
  fi
fi

if [ -z "$torch_dir" ]; then
  # root's home is closed to other users, who must still be able to load a build's libraries (the test suite runs
  # commands as nobody): root caches in /var/cache, everybody else in their own cache folder.
  if [ "$(id -u)" -eq 0 ]; then default_cache=/var/cache/airalign; else default_cache=${XDG_CACHE_HOME:-$HOME/.cache}/airalign; fi
  cache=${AIRALIGN_CACHE:-$default_cache}
  prefix="$cache/torch-$pin"
  [ -f "$root/.deps/torch-$pin/.complete" ] && prefix="$root/.deps/torch-$pin"
  if [ ! -f "$prefix/.complete" ]; then
    "$root/scripts/fetch-torch.sh" "$pin" "$prefix"
  fi
  torch_dir="$prefix/torch"
  log "libtorch: PyTorch $(cat "$prefix/.complete") in $prefix"
fi

# nvcc: torch's CMake config enables the CUDA language. The toolkit is in /usr/local/cuda on these machines.
if ! command -v nvcc >/dev/null; then
  for c in /usr/local/cuda/bin /usr/local/cuda-*/bin; do
    [ -x "$c/nvcc" ] && { export PATH="$c:$PATH"; break; }
  done
fi
command -v nvcc >/dev/null || die "nvcc not found: PyTorch's CMake config needs the CUDA toolkit (nvcc on PATH or in /usr/local/cuda)"

generator=()
command -v ninja >/dev/null && generator=(-G Ninja)
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
archs=${AIRALIGN_CUDA_ARCHS:-8.0;9.0}
export TORCH_CUDA_ARCH_LIST="$archs"
if [ ! -f "$build_dir/CMakeCache.txt" ] || ! grep -q "^Torch_DIR:PATH=$torch_dir/share/cmake/Torch$" "$build_dir/CMakeCache.txt"; then
  rm -f "$build_dir/CMakeCache.txt"
  # Torch_DIR alone is not enough where Debian's libtorch-dev is installed too: TorchConfig.cmake looks for Caffe2
  # and for libtorch.so with find_package/find_library, which try the system paths before its own folder. The
  # prefix path puts PyTorch's first, and Caffe2_DIR pins its config.
  cmake -S . -B "$build_dir" "${generator[@]}" "${launcher[@]}" -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_PREFIX_PATH="$torch_dir" -DTorch_DIR="$torch_dir/share/cmake/Torch" \
    -DCaffe2_DIR="$torch_dir/share/cmake/Caffe2" -DAIRALIGN_REQUIRE_CUDA=ON "$@"
elif [ $# -gt 0 ]; then
  cmake -S . -B "$build_dir" "$@"
fi
jobs=${AIRALIGN_BUILD_JOBS:-$(nproc)}
targets=()
for t in ${AIRALIGN_BUILD_TARGETS:-}; do targets+=(--target "$t"); done
cmake --build "$build_dir" -j "$jobs" "${targets[@]}"
