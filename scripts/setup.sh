#!/usr/bin/env bash
# Installs the Debian 12 packages airalign needs. Idempotent: packages already present are left alone, so a second
# run costs one dpkg query.
#   scripts/setup.sh          everything: the CLI, the tests, the benchmarks, the sanitizer job (scripts/test.sh)
#   scripts/setup.sh --demo   only what the CLI needs (scripts/demo.sh)
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config
  libtorch-dev libopenblas0-openmp libtcmalloc-minimal4
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev libopencv-videoio-dev
  libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev
  libzip-dev libssl-dev zip ccache
)
if [ "${1:-}" != "--demo" ]; then
  packages+=(
    libgtest-dev libgmock-dev libbenchmark-dev python3-numpy
    clang libclang-rt-14-dev  # the sanitizer job and scripts/fuzz.sh: clang, libFuzzer, ASan, UBSan
    python3-dev python3-venv python3-pip unzip  # the Python module (scripts/test-python.sh)
  )
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all packages present"
fi

# libtorch needs a fast BLAS: make sure the OpenMP OpenBLAS is the selected alternative (the reference BLAS is
# ~60x slower for fp32 GEMM; docs/cpu.md §1).
for alt in libblas.so.3-x86_64-linux-gnu liblapack.so.3-x86_64-linux-gnu; do
  target=$(update-alternatives --list "$alt" 2>/dev/null | grep openblas-openmp | head -n1 || true)
  if [ -n "$target" ]; then
    current=$(readlink -f "/etc/alternatives/$alt" 2>/dev/null || true)
    if [ "$current" != "$(readlink -f "$target")" ]; then
      sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
      $sudo update-alternatives --set "$alt" "$target" >/dev/null
    fi
  fi
done
