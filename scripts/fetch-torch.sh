#!/usr/bin/env bash
# Installs PyTorch's libtorch from the `torch` wheel on PyPI, with the NVIDIA runtime wheels that wheel pins, into
# PREFIX, laid out as pip lays out site-packages (PREFIX/torch/{include,lib,share}, PREFIX/nvidia/<lib>/lib), so
# that the RPATH libtorch ships with ($ORIGIN/../../nvidia/...) finds cuDNN, NCCL, cuBLAS and the rest.
# Only what a C++ build needs is unpacked (no Python modules, no triton). Called by scripts/build-cuda.sh.
#
#   scripts/fetch-torch.sh VERSION PREFIX
#
# The wheels are kept in WHEELS (default: the folder `wheels` beside PREFIX; $AIRALIGN_WHEEL_CACHE), so that a
# second unpack (another clone, another PREFIX) downloads nothing. Each wheel is checked by SHA-256 before it is
# unpacked: pip checks a new download, and a wheel pip finds already in WHEELS, against the SHA-256 that PyPI
# publishes for it (re-downloading one that differs); the SHA-256 of each wheel used is written to
# WHEELS/<wheel>.sha256 and to PREFIX/.wheels, and without PyPI (an offline rerun) a cached wheel is used only when it
# still matches its .sha256. PREFIX/.complete is written last (it holds torch's version string): a folder without it
# is incomplete and is unpacked again. Needs python3 with pip (apt: python3-pip) and, for a first download, PyPI.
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

wheels=${AIRALIGN_WHEEL_CACHE:-$(dirname "$prefix")/wheels}
mkdir -p "$wheels" "$(dirname "$prefix")"
# One fetch at a time per cache (clones and CI runs of one machine share it).
exec 9>"$wheels/.lock"
flock 9
if [ -f "$prefix/.complete" ]; then
  log "PyTorch $(cat "$prefix/.complete") is already in $prefix (unpacked while this run waited)"
  exit 0
fi
rm -rf "$prefix" "$prefix.part"
start=$(date +%s)
offline=0
# The wheels one `pip download` resolved, from its own lines ("Saved PATH", "File was already downloaded PATH").
resolved() { sed -n -e 's/^ *Saved \(.*\.whl\)$/\1/p' -e 's/^ *File was already downloaded \(.*\.whl\)$/\1/p' "$1"; }
log "torch==$version: wheels in $wheels (pip downloads what is missing and checks what is there against PyPI's SHA-256)"
if python3 -m pip download --no-deps --only-binary=:all: -d "$wheels" "torch==$version" >"$prefix.pip.log" 2>&1; then
  torch_whl=$(resolved "$prefix.pip.log" | head -n1)
else
  offline=1
  log "pip could not reach PyPI ($(tail -n1 "$prefix.pip.log")): using cached wheels whose recorded SHA-256 still match"
  torch_whl=$(ls "$wheels"/torch-"$version"-*.whl 2>/dev/null | head -n1 || true)
fi
[ -n "$torch_whl" ] && [ -f "$torch_whl" ] ||
  die "no torch==$version wheel in $wheels and pip could not download it (is PyPI reachable?)"

# The runtime libraries this wheel was built against: its Requires-Dist lines for nvidia-* and cuda-toolkit
# (exact pins, with the extras that name the libraries), without the Python-only ones (triton, cuda-bindings).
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
use=("$torch_whl")
if ((${#reqs[@]} == 0)); then
  log "torch==$version pins no CUDA runtime wheels (a CPU-only build?)"
elif ((offline == 0)); then
  log "its CUDA runtime: ${reqs[*]}"
  python3 -m pip download --only-binary=:all: -d "$wheels" "${reqs[@]}" >"$prefix.pip.log" 2>&1 ||
    die "pip could not download the CUDA runtime wheels ${reqs[*]}: $(tail -n3 "$prefix.pip.log")"
  mapfile -t -O 1 use < <(resolved "$prefix.pip.log")
  for w in "${use[@]:1}"; do basename "$w"; done >"$wheels/.runtime-of-torch-$version"
else
  [ -f "$wheels/.runtime-of-torch-$version" ] ||
    die "PyPI is not reachable and $wheels has no record of torch==$version's CUDA runtime wheels"
  mapfile -t -O 1 use < <(sed "s|^|$wheels/|" "$wheels/.runtime-of-torch-$version")
fi
rm -f "$prefix.pip.log"
: >"$prefix.sums"
for w in "${use[@]}"; do
  sum=$(sha256sum "$w" | cut -d' ' -f1)
  if ((offline)); then
    [ -f "$w.sha256" ] || die "$w: no recorded SHA-256 and PyPI is not reachable to check it"
    [ "$(cat "$w.sha256")" = "$sum" ] || die "$w: SHA-256 $sum differs from the one recorded at its download ($(cat "$w.sha256")): remove it and run again with PyPI reachable"
  else
    echo "$sum" >"$w.sha256"
  fi
  echo "$sum  $(basename "$w")" >>"$prefix.sums"
done
mkdir -p "$prefix.part"
log "unpacking into $prefix"
unzip -q -o "$torch_whl" 'torch/include/*' 'torch/lib/*' 'torch/share/*' 'torch/version.py' -d "$prefix.part" ||
  die "$torch_whl: cannot unpack"
for w in "${use[@]:1}"; do
  case $(basename "$w") in
    nvidia_*) unzip -q -o "$w" 'nvidia/*' -d "$prefix.part" || die "$w: cannot unpack" ;;
    *) ;;  # meta packages (cuda_toolkit) carry no libraries
  esac
done
find "$prefix.part/nvidia" \( -name '*.py' -o -name __pycache__ \) -prune -exec rm -rf {} + 2>/dev/null || true
full=$(sed -n "s/^__version__ = '\(.*\)'/\1/p" "$prefix.part/torch/version.py")
[ -n "$full" ] || die "the torch wheel has no torch/version.py"
mv "$prefix.sums" "$prefix.part/.wheels"
mv "$prefix.part" "$prefix"
echo "$full" >"$prefix/.complete"
log "PyTorch $full ready in $prefix ($(du -sh "$prefix" | cut -f1), $(($(date +%s) - start)) s)"
