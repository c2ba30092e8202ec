"""Prints the folder of the torch package (the one holding share/cmake/Torch) of this interpreter's environment.

Run by CMake when the Python module is built (CMakeLists.txt, AIRALIGN_BUILD_PYTHON). Inside pip's isolated build
environment the environment's own packages are hidden from `import`, so the environment's site-packages (and the
folders its .pth files add) are searched as well.
"""
import os
import sys
import sysconfig


def candidates():
    try:
        import torch  # noqa: F401

        yield os.path.dirname(torch.__file__)
    except Exception:
        pass
    seen = set()
    for key in ("purelib", "platlib"):
        site = sysconfig.get_paths().get(key)
        if not site or site in seen or not os.path.isdir(site):
            continue
        seen.add(site)
        yield os.path.join(site, "torch")
        for name in sorted(os.listdir(site)):
            if not name.endswith(".pth"):
                continue
            with open(os.path.join(site, name), encoding="utf-8", errors="replace") as f:
                for line in f:
                    line = line.strip()
                    if line and not line.startswith(("#", "import")):
                        yield os.path.join(line if os.path.isabs(line) else os.path.join(site, line), "torch")


for c in candidates():
    if os.path.isfile(os.path.join(c, "share", "cmake", "Torch", "TorchConfig.cmake")):
        print(os.path.realpath(c))
        sys.exit(0)
sys.exit(1)
