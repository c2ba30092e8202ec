#!/usr/bin/env bash
# The Python module's test step (scripts/test.sh runs it after the build-cuda/ suite): `pip install .` into a
# virtual environment whose torch is the very PyTorch build-cuda/ was built against, then the pytest suite
# (tests/python) and the worked example of docs/python.md.
#
# One download serves both: when build-cuda/ uses the pinned PyTorch unpacked by scripts/fetch-torch.sh (C++ parts
# only), the Python parts of the same cached wheel are unpacked beside them once (checked against the SHA-256
# recorded at its download), and the environment imports torch from there through a .pth file. An installed PyTorch
# (AIRALIGN_TORCH_PREFIX, or python3's own) is used as it is.
#
# `pip install .` reuses build-cuda/ as its build folder (-Cbuild-dir), so only the module itself is compiled: the
# libraries are build-cuda's, already built position-independent. Extra arguments go to pytest.
# Environment: AIRALIGN_CUDA_BUILD_DIR (default build-cuda), AIRALIGN_PY_VENV (default BUILD/python-venv).
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${AIRALIGN_CUDA_BUILD_DIR:-build-cuda}
venv=${AIRALIGN_PY_VENV:-$build_dir/python-venv}
log() { echo "test-python: $*" >&2; }
die() { echo "test-python: error: $*" >&2; exit 1; }

[ -f "$build_dir/CMakeCache.txt" ] || die "$build_dir is not configured: run scripts/build-cuda.sh first"
torch_cmake=$(sed -n 's/^Torch_DIR:[A-Z]*=//p' "$build_dir/CMakeCache.txt" | head -n1)
[ -n "$torch_cmake" ] || die "$build_dir/CMakeCache.txt names no Torch_DIR"
torch_dir=$(cd "$torch_cmake/../../.." && pwd)  # .../torch (share/cmake/Torch below it)
site=$(dirname "$torch_dir")

if [ ! -f "$torch_dir/__init__.py" ]; then
  # The pinned PyTorch of scripts/fetch-torch.sh: add the Python parts of its own wheel, once.
  [ -f "$site/.wheels" ] || die "$torch_dir has no Python package and $site/.wheels names no wheel to take it from"
  wheel_name=$(awk '$2 ~ /^torch-/ {print $2; exit}' "$site/.wheels")
  wheel_sum=$(awk '$2 ~ /^torch-/ {print $1; exit}' "$site/.wheels")
  wheel="${AIRALIGN_WHEEL_CACHE:-$(dirname "$site")/wheels}/$wheel_name"
  [ -f "$wheel" ] || die "$wheel (the wheel $site was unpacked from) is gone: remove $site and run scripts/build-cuda.sh"
  exec 9>"$(dirname "$wheel")/.lock"
  flock 9
  if [ ! -f "$site/.python" ]; then
    log "checking $wheel_name against the SHA-256 recorded at its download"
    [ "$(sha256sum "$wheel" | cut -d' ' -f1)" = "$wheel_sum" ] || die "$wheel: SHA-256 differs from $site/.wheels"
    log "unpacking torch's Python modules from $wheel_name into $site"
    rm -rf "$site/.python.part" && mkdir -p "$site/.python.part"
    unzip -q -o "$wheel" -x 'torch/include/*' 'torch/lib/*' 'torch/share/*' -d "$site/.python.part" ||
      die "$wheel: cannot unpack"
    cp -a "$site/.python.part/." "$site/" && rm -rf "$site/.python.part"
    date -u +%FT%TZ >"$site/.python"
  fi
  exec 9>&-
fi

# The environment: torch from $site (no second copy), the build and test tools from PyPI.
if [ ! -x "$venv/bin/python" ]; then
  log "creating $venv"
  python3 -m venv "$venv"
fi
py="$(cd "$venv" && pwd)/bin/python"
purelib=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
echo "$site" >"$purelib/airalign-torch.pth"
# torch's own pure-Python requirements (from its metadata: no CUDA wheels, no triton), and the tools.
mapfile -t torch_reqs < <("$py" - "$site" <<'PY'
import sys, glob, email.parser
meta = glob.glob(sys.argv[1] + "/torch-*.dist-info/METADATA")
msg = email.parser.Parser().parsestr(open(meta[0]).read()) if meta else None
for req in (msg.get_all("Requires-Dist") or []) if msg else []:
    spec, _, marker = req.partition(";")
    name = spec.split("[")[0].split("=")[0].split("<")[0].split(">")[0].split("!")[0].split("~")[0].strip().lower()
    if "extra ==" in marker or name.startswith(("nvidia-", "cuda-", "triton")):
        continue
    print(spec.strip().replace(" ", ""))
PY
)
log "installing the build and test tools (and torch's ${#torch_reqs[@]} pure-Python requirements)"
"$py" -m pip install -q --disable-pip-version-check "${torch_reqs[@]}" numpy pytest safetensors tqdm \
  "scikit-build-core>=0.10" "nanobind>=2.0"
"$py" -c 'import torch; print("test-python: torch", torch.__version__, "from", torch.__file__)'

# Without build isolation: pip's isolated environment moves at every install, and scikit-build-core then clears the
# build folder's CMake cache (a fresh configure, without scripts/build-cuda.sh's settings, rebuilds everything).
# The tests and benchmarks stay switched on, as build-cuda/ has them; afterwards the folder is set back to a plain
# build-cuda/ (the module's target off), so that scripts/build-cuda.sh does not need this environment.
# scikit-build-core also clears the cache when its own install moved since the last build in this folder (another
# environment): its record of that is removed, the folder is build-cuda's, not scikit-build-core's.
rm -f "$build_dir/.skbuild-info.json"
log "pip install . (build folder $build_dir: only the module compiles)"
t0=$(date +%s)
"$py" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation . -Cbuild-dir="$build_dir" \
  -Ccmake.define.AIRALIGN_BUILD_TESTS=ON -Ccmake.define.AIRALIGN_BUILD_BENCH=ON
log "installed in $(($(date +%s) - t0)) s"
cmake -S . -B "$build_dir" -DAIRALIGN_BUILD_PYTHON=OFF >"$build_dir/python-reset.log" 2>&1 || { cat "$build_dir/python-reset.log" >&2; die "could not set $build_dir back (cmake)"; }

export AIRALIGN_CLI="$(cd "$build_dir" && pwd)/airalign"
export AIRALIGN_THREADS=${AIRALIGN_THREADS:-1}
# Run from the tests folder, so that `import airalign` finds the installed package, not the source folder.
(cd tests/python && "$py" -m pytest -q -p no:cacheprovider "$@")
