#!/usr/bin/env bash
# Installs PyTorch's libtorch from the `torch` wheel on PyPI, with the NVIDIA runtime wheels that wheel pins, into
# PREFIX, laid out as pip lays out site-packages (PREFIX/torch/{include,lib,share}, PREFIX/nvidia/<lib>/lib), so
# that the RPATH libtorch ships with ($ORIGIN/../../nvidia/...) finds cuDNN, NCCL, cuBLAS and the rest.
# Only what a C++ build needs is unpacked (no Python modules, no triton). Called by scripts/build-cuda.sh.
#
#   scripts/fetch-torch.sh VERSION PREFIX
#
# PREFIX/.complete is written last (it holds torch's version string): a folder without it is incomplete and is
# unpacked again. Needs python3 with pip (apt: python3-pip) and PyPI.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: scripts/fetch-torch.sh VERSION PREFIX" >&2; exit 2; }
version=$1
prefix=$2
log() { echo "fetch-torch: $*" >&2; }
die() { echo "fetch-torch: error: $*" >&2; exit 1; }

python3 -m pip --version >/dev/null 2>&1 || {
  log "python3 has no pip: installing python3-pip (apt)"
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends python3-pip >/dev/null
}

wheels="$prefix.wheels"
rm -rf "$prefix" "$wheels"
mkdir -p "$wheels"
start=$(date +%s)
log "downloading torch==$version (PyPI)"
python3 -m pip download -q --no-deps --only-binary=:all: -d "$wheels" "torch==$version" ||
  die "pip could not download torch==$version (is PyPI reachable?)"
torch_whl=$(ls "$wheels"/torch-*.whl)

# The runtime libraries this wheel was built against: its Requires-Dist lines for nvidia-* and cuda-toolkit
# (exact pins), without the Python-only ones (triton, cuda-bindings).
mapfile -t reqs < <(python3 - "$torch_whl" <<'EOF'
import sys, zipfile, email.parser
z = zipfile.ZipFile(sys.argv[1])
meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
msg = email.parser.Parser().parsestr(z.read(meta).decode())
for req in msg.get_all("Requires-Dist") or []:
    spec, _, marker = req.partition(";")
    spec = spec.strip()
    name = spec.split("[")[0].split("=")[0].split("<")[0].split(">")[0].strip().lower()
    if "extra ==" in marker:
        continue
    if name.startswith("nvidia-") or name == "cuda-toolkit":
        print(spec.replace(" ", ""))
EOF
)
if ((${#reqs[@]})); then
  log "downloading its CUDA runtime: ${reqs[*]}"
  python3 -m pip download -q --only-binary=:all: -d "$wheels" "${reqs[@]}" ||
    die "pip could not download the CUDA runtime wheels ${reqs[*]}"
else
  log "torch==$version pins no CUDA runtime wheels (a CPU-only build?)"
fi

mkdir -p "$prefix.part"
log "unpacking into $prefix"
unzip -q -o "$torch_whl" 'torch/include/*' 'torch/lib/*' 'torch/share/*' 'torch/version.py' -d "$prefix.part"
for w in "$wheels"/nvidia_*.whl; do
  [ -e "$w" ] || continue
  unzip -q -o "$w" 'nvidia/*' -d "$prefix.part"
done
find "$prefix.part/nvidia" \( -name '*.py' -o -name __pycache__ \) -prune -exec rm -rf {} + 2>/dev/null || true
full=$(sed -n "s/^__version__ = '\(.*\)'/\1/p" "$prefix.part/torch/version.py")
[ -n "$full" ] || die "the torch wheel has no torch/version.py"
mv "$prefix.part" "$prefix"
rm -rf "$wheels"
echo "$full" >"$prefix/.complete"
log "PyTorch $full ready in $prefix ($(du -sh "$prefix" | cut -f1), $(($(date +%s) - start)) s)"
