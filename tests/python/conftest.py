"""Fixtures of the Python module's tests: the CLI of the same build (AIRALIGN_CLI, set by scripts/test-python.sh),
the tiny π³ of tests/data/pi3_tiny, and one small synthetic dataset with its feature stores and training run, made
once per session through the Python API itself (extract, train, predict)."""
import os
import pathlib
import subprocess

import pytest

DATA = pathlib.Path(__file__).resolve().parents[1] / "data"
WEIGHTS = DATA / "pi3_tiny" / "weights.safetensors"
CONFIG = DATA / "pi3_tiny" / "config.json"
IMAGE_SIZE = 56
EPOCHS = 20


def cli() -> str:
    path = os.environ.get("AIRALIGN_CLI")
    if not path or not os.path.exists(path):
        pytest.skip("AIRALIGN_CLI (the airalign binary of this build) is not set")
    return path


def run_cli(*args: str) -> subprocess.CompletedProcess:
    r = subprocess.run([cli(), *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, f"airalign {' '.join(map(str, args))} failed ({r.returncode}):\n{r.stderr}"
    return r


@pytest.fixture(scope="session")
def tiny():
    return {"weights": WEIGHTS, "config": CONFIG}


@pytest.fixture(scope="session")
def scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "data"
    run_cli("-q", "synth", "--out", out, "--train-scenes", 5, "--test-scenes", 1, "--frames", 5, "--image-size",
            64, "--image-format", "ppm", "--supersample", 1)
    return out


@pytest.fixture(scope="session")
def stores(scenes, tmp_path_factory):
    import airalign

    root = tmp_path_factory.mktemp("stores")
    train_store, test_store = root / "train", root / "test"
    common = dict(data=scenes, weights=WEIGHTS, config=CONFIG, image_size=IMAGE_SIZE, dtype="f32", progress=False)
    airalign.extract(out=train_store, split="train", **common)
    airalign.extract(out=test_store, split="test", **common)
    return {"train": train_store, "test": test_store}


@pytest.fixture(scope="session")
def run(stores, tmp_path_factory):
    import airalign

    out = tmp_path_factory.mktemp("runs") / "run"
    airalign.train(features=stores["train"], out=out, folds=5, epochs=EPOCHS, batch=64, hidden=32, progress=False)
    return out
