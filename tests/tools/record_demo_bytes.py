#!/usr/bin/env python3
"""Records the SHA-256 of the deterministic files of a `demo --quick` output into tests/data/demo_quick_bytes.json,
the reference that tests/cli/demo_test.cpp (DemoQuick.FilesEqualTheRecordedBytes) compares against.

    AIRALIGN_THREADS=1 BUILD/airalign demo --quick --out OUT
    tests/tools/record_demo_bytes.py OUT BUILD/airalign

Run it only with a build whose outputs are known good (the reference is "the bytes before a change"): the files of
data/ (the synthetic scenes) must be the same on every machine and are recorded once; the features, the training run
and the predictions depend on the libtorch, the CPU's kernels and the BLAS, so they are recorded per machine key
(`airalign info --json`: libtorch, torch_capability, openblas core, sanitized). Left out: files holding times or
absolute paths (the rules are in SKIPPED below, and the test applies the same ones).
"""
import fnmatch
import hashlib
import json
import os
import subprocess
import sys

SKIPPED = ["data/.airalign-index-*.bin", "run/fold_*/config.json", "run/fold_*/last.safetensors", "run/log.csv",
           "run/run.json", "predict/predict.json", "predict/submission.zip", "report/index.html", "summary.json",
           "approach/follow.jsonl", "pi3-small-random.safetensors",
           "run/fold_*/best.safetensors"]  # its metadata records the heads and t range it was trained with


def machine_key(cli):
    j = json.loads(subprocess.run([cli, "info", "--json"], check=True, capture_output=True, text=True).stdout)
    core = j["blas"].get("openblas_core") or "none"
    return "libtorch %s, %s, openblas %s, sanitized %s" % (
        j["libtorch"], j["cpu"]["torch_capability"], core, "true" if j["build"]["sanitized"] else "false")


def hashes(out):
    portable, machine = {}, {}
    for root, _, files in os.walk(out):
        for f in files:
            rel = os.path.relpath(os.path.join(root, f), out)
            if any(fnmatch.fnmatch(rel, p) for p in SKIPPED):
                continue
            h = hashlib.sha256(open(os.path.join(root, f), "rb").read()).hexdigest()
            (portable if rel.startswith("data/") else machine)[rel] = h
    return dict(sorted(portable.items())), dict(sorted(machine.items()))


def main():
    out, cli = sys.argv[1], sys.argv[2]
    ref = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "data", "demo_quick_bytes.json")
    rec = json.load(open(ref)) if os.path.exists(ref) else {}
    portable, machine = hashes(out)
    rec["about"] = ("SHA-256 of the deterministic files of `airalign demo --quick` (AIRALIGN_THREADS=1), recorded "
                    "by tests/tools/record_demo_bytes.py before a change that must not alter them")
    rec["skipped"] = SKIPPED
    if rec.get("portable") not in (None, portable):
        sys.exit("record_demo_bytes: data/ differs from the recorded portable files: not recording")
    rec["portable"] = portable
    rec.setdefault("machines", {})[machine_key(cli)] = machine
    tmp = ref + ".tmp"
    with open(tmp, "w") as f:
        json.dump(rec, f, indent=1, sort_keys=True)
        f.write("\n")
    os.replace(tmp, ref)
    print("record_demo_bytes: %d portable + %d files for %s" % (len(portable), len(machine), machine_key(cli)))


if __name__ == "__main__":
    main()
