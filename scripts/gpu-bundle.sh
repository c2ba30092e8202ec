#!/usr/bin/env bash
# Prepares, on a Debian 12 machine that reaches Debian's mirrors, the build dependencies scripts/gpu-check.sh needs
# on a GPU machine that reaches nothing (PyTorch and the CUDA toolkit installed, no apt): the Debian packages of the
# header libraries and the test/benchmark frameworks, downloaded into .deps/gpu-bundle/ (git-ignored, ~1.6 MB).
# gpu-check.sh unpacks them there with `dpkg -x` when the machine lacks them. OpenCV is not bundled (its Debian
# build pulls GDAL and ~400 MB of libraries): without it gpu-check.sh builds with -DAIRALIGN_WITH_OPENCV=OFF and
# says which tests and benchmarks that leaves out.
#
#   scripts/gpu-bundle.sh      then carry .deps/gpu-bundle to the GPU machine with the checkout
set -euo pipefail
cd "$(dirname "$0")/.."
dest=.deps/gpu-bundle
packages=(nlohmann-json3-dev libcli11-dev libspdlog-dev libspdlog1.10 libfmt-dev libfmt9 libgtest-dev libgmock-dev
  libbenchmark-dev libbenchmark1debian)
rm -rf "$dest.part"
mkdir -p "$dest.part"
(cd "$dest.part" && apt-get download "${packages[@]}")
rm -rf "$dest"
mv "$dest.part" "$dest"
echo "gpu-bundle: $(ls "$dest" | wc -l) packages, $(du -sh "$dest" | cut -f1) in $dest"
