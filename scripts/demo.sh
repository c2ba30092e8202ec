#!/usr/bin/env bash
# The main job on its built-in default: installs what the build needs (apt), builds, and runs `airalign demo`
# (synthetic PairUAV-style scenes -> pi3 features -> 5-fold heads -> test predictions -> score). Arguments go to
# `airalign demo` (e.g. --quick, --weights model.safetensors, --out DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
./scripts/build.sh
exec build/airalign demo "$@"
