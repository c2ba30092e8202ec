"""The Python module against independent references: the CLI of the same build (pi3 dumps, eval --json, align),
the `safetensors` package's own reader, and data pointers for zero-copy."""
import json
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import airalign
from conftest import CONFIG, DATA, EPOCHS, WEIGHTS, run_cli

# ---- π³ -------------------------------------------------------------------------------------------------------


def test_forward_and_features_equal_the_cli_dump_bit_for_bit(tmp_path):
    inputs = DATA / "pi3_tiny" / "outputs.safetensors"
    dump = tmp_path / "dump.safetensors"
    run_cli("-q", "pi3", "--weights", WEIGHTS, "--config", CONFIG, "--dtype", "f32", "--input", inputs, "--dump", dump)
    ref = load_file(str(dump))
    images = load_file(str(inputs))["images"].to(torch.float32)
    pi3 = airalign.Pi3(WEIGHTS, config=CONFIG, dtype="f32")
    assert pi3.dtype == "f32" and pi3.device == "cpu" and pi3.parameters > 0
    out = pi3.forward(images)
    compared = 0
    for key in ("points", "local_points", "conf", "camera_poses"):
        if key in ref:
            assert torch.equal(out[key], ref[key]), key
            compared += 1
    assert compared >= 3, sorted(ref)
    f_cam, f_pts = pi3.features(images)
    B, N = images.shape[:2]
    assert f_cam.shape[0] == B * N and f_pts.shape[0] == B * N
    assert torch.equal(f_cam, ref["cam_more_mlps"].reshape(B * N, -1))
    assert torch.equal(f_pts, ref["point_dec_patch_mean"].reshape(B * N, -1))
    # [N, 3, H, W] is one view-set; numpy arrays go in as well.
    f_cam3, _ = pi3.features(images[0].numpy())
    assert torch.equal(f_cam3, f_cam)


def test_images_are_not_copied_when_dtype_and_device_allow():
    pi3 = airalign.Pi3(WEIGHTS, config=CONFIG, dtype="f32")
    x = torch.rand(1, 2, 3, 56, 42)
    assert pi3.prepared(x).data_ptr() == x.data_ptr()
    a = np.random.rand(2, 3, 56, 42).astype(np.float32)
    assert pi3.prepared(a).data_ptr() == a.ctypes.data
    # Negative strides (a tensor cannot hold them): copied into the caller's order.
    r = a[:, :, ::-1, ::-1]  # [N, 3, H, W]: prepared as one view-set [1, N, 3, H, W]
    assert torch.equal(pi3.prepared(r)[0], torch.from_numpy(r.copy()))
    # Read-only arrays are read (np.frombuffer, np.broadcast_to, read-only maps), never handed back writable.
    ro = np.frombuffer(a.tobytes(), dtype=np.float32).reshape(a.shape)
    assert not ro.flags.writeable
    assert torch.equal(pi3.prepared(ro), pi3.prepared(a)) and pi3.prepared(ro).data_ptr() != ro.ctypes.data
    assert torch.equal(pi3.features(ro)[0], pi3.features(a)[0])
    grey = np.broadcast_to(np.float32(0.5), a.shape)  # stride 0 everywhere
    assert torch.equal(pi3.features(grey)[0], pi3.features(np.full(a.shape, 0.5, np.float32))[0])
    bad = a.copy()
    bad[1, 2, 3, 4] = np.nan
    with pytest.raises(airalign.InputError, match="NaN or infinite"):
        pi3.features(bad)
    d = torch.rand(1, 2, 3, 56, 42, dtype=torch.float64)  # another dtype: converted, so a copy
    assert pi3.prepared(d).data_ptr() != d.data_ptr()
    # Outputs are torch tensors that share the library's memory: the same storage on every access.
    f_cam, _ = pi3.features(x)
    assert f_cam.is_contiguous() and f_cam.dtype == torch.float32
    # An uncopied result keeps the caller's array alive, through its views too: it read freed memory once the array
    # was gone (other arrays' values, or a segfault for a large one).
    held = pi3.prepared(torch.full((2, 3, 448, 448), 0.5))[0, 1:]
    kept = pi3.prepared(np.full((1, 2, 3, 28, 28), 0.5, np.float32))
    others = [np.full((1, 2, 3, 28, 28), 0.25, np.float32) for _ in range(20)] + [torch.zeros(2, 3, 448, 448)]
    assert torch.all(held == 0.5) and torch.all(kept == 0.5) and len(others) == 21
    # Values of another scale are refused, as the Aligner refuses them: 8-bit values as floats ran without a word.
    with pytest.raises(airalign.InputError, match=r"pi3 takes RGB values in \[0, 1\]; these span \[0, 255\]"):
        pi3.features(np.where(a > 0.5, np.float32(255), np.float32(0)))


# ---- the feature store ----------------------------------------------------------------------------------------------


def test_store_reads_equal_the_safetensors_package(stores):
    store = airalign.FeatureStore(stores["train"])
    manifest = store.manifest
    assert manifest["format"] == "airalign-feature-store"
    names = store.shards
    assert names
    rows = []
    for name in names:
        mine = store.shard(name)
        ref = load_file(os.path.join(stores["train"], "shards", name + ".safetensors"))
        for key in ("pair_index", "f_cam", "f_pts", "heading", "range"):
            assert torch.equal(mine[key], ref[key]), (name, key)
        as_np = store.shard(name, as_numpy=True)
        assert isinstance(as_np["f_cam"], np.ndarray)
        assert np.array_equal(as_np["f_cam"], ref["f_cam"].numpy())
        rows.append(ref)
    whole = store.features()
    order = torch.argsort(torch.cat([r["pair_index"] for r in rows]))
    for key in ("pair_index", "f_cam", "f_pts", "heading", "range"):
        assert torch.equal(whole[key], torch.cat([r[key] for r in rows])[order]), key
    pairs = store.pairs
    assert sorted(pairs["pair_index"]) == whole["pair_index"].tolist()
    assert set(pairs) == {"pair_index", "scene", "json_path", "image_a", "image_b"}
    test_store = airalign.FeatureStore(stores["test"]).features()
    assert test_store["heading"] is None and test_store["f_cam"].shape[0] > 0


def test_a_store_is_read_against_the_manifest_it_was_opened_with(stores, tmp_path):
    # Read and checked once, when opened: a manifest changed on disk afterwards is neither re-read by features()
    # (it was, and refused the store midway) nor shown by .manifest; a store opened anew reads the new one.
    copy = tmp_path / "store"
    shutil.copytree(stores["train"], copy)
    store = airalign.FeatureStore(copy)
    whole = store.features()
    m = json.loads((copy / "manifest.json").read_text())
    m["format_version"] = 99
    (copy / "manifest.json").write_text(json.dumps(m))
    assert torch.equal(store.features()["f_cam"], whole["f_cam"])
    assert store.manifest["format_version"] != 99
    with pytest.raises(airalign.InputError, match="99"):
        airalign.FeatureStore(copy)


# ---- the metric -------------------------------------------------------------------------------------------------


def test_metric_equals_eval_json(run, stores, tmp_path):
    pred = run / "heldout_predictions.csv"
    for truth in (stores["train"],):
        ref = json.loads(run_cli("-q", "eval", "--pred", pred, "--truth", truth, "--json").stdout)
        mine = airalign.metric(pred, truth)
        assert dict(mine) == ref
        assert (mine.dist, mine.ang, mine.score) == (ref["dist"], ref["ang"], ref["score"])
    # In-memory rows give the same numbers as the files they came from.
    p = airalign.read_predictions_csv(pred)
    t = airalign.FeatureStore(stores["train"]).features()
    by_index = {int(i): k for k, i in enumerate(t["pair_index"])}
    th = [float(t["heading"][by_index[i]]) for i in p["pair_index"]]
    tr = [float(t["range"][by_index[i]]) for i in p["pair_index"]]
    rule = json.load(open(run / "summary.json"))["rule"]
    arrays = airalign.metric((p["heading"], p["range"]), (th, tr), rule=rule)
    assert arrays.score == pytest.approx(ref["score"], rel=0, abs=0)
    assert arrays.dist == ref["dist"] and arrays.ang == ref["ang"]
    # result.txt files both ways.
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("10.000000 5.000000\n-20.000000 -3.000000\n")
    b.write_text("12.000000 4.000000\n-20.000000 -6.000000\n")
    ref = json.loads(run_cli("-q", "eval", "--pred", a, "--truth", b, "--json").stdout)
    assert dict(airalign.metric(a, b)) == ref
    assert airalign.read_result_txt(a) == ([10.0, -20.0], [5.0, -3.0])
    assert airalign.metric(np.array([[10, 5], [-20, -3]]), np.array([[12, 4], [-20, -6]])).score == ref["score"]
    # Two tuples of two numbers are two rows or two columns: refused, not scored as one of them silently.
    with pytest.raises(airalign.UsageError, match="either two rows or two columns"):
        airalign.metric(((10.0, 5.0), (-20.0, -3.0)), ((12.0, 4.0), (-20.0, -6.0)))
    assert airalign.metric(([10.0, -20.0], [5.0, -3.0]), {"heading": [12, -20], "range": [4, -6]}).score == ref["score"]


# ---- the Aligner --------------------------------------------------------------------------------------------------


def read_ppm(path):
    data = pathlib.Path(path).read_bytes()
    m = re.match(rb"P6\s+(\d+)\s+(\d+)\s+(\d+)\s", data)
    w, h = int(m.group(1)), int(m.group(2))
    return np.frombuffer(data[m.end():m.end() + w * h * 3], dtype=np.uint8).reshape(h, w, 3).copy()


def test_aligner_equals_the_cli_and_its_stream_form(run, scenes):
    images = sorted((scenes / "train_tour").rglob("*.ppm"))
    src, tgt = images[0], images[2]
    ref = json.loads(run_cli("-q", "align", "--weights", WEIGHTS, "--config", CONFIG, "--model", run, src, tgt,
                             "--json").stdout)
    a = airalign.Aligner(WEIGHTS, run, config=CONFIG)
    r = a.align(src, tgt)
    assert r.heading_deg == ref["heading_deg"] and r.range_m == ref["range_m"]
    assert r.total_ms > 0 and "encoder_ms" in r.timings
    a.set_target(tgt)
    assert a.has_target
    s = a.align(src)
    assert (s.heading_deg, s.range_m) == (r.heading_deg, r.range_m)
    m = a.align(read_ppm(src))  # in memory: the same pixels, the same numbers
    assert (m.heading_deg, m.range_m) == (r.heading_deg, r.range_m)
    a.set_target(read_ppm(tgt))
    assert a.align(read_ppm(src)).heading_deg == r.heading_deg
    bgr = read_ppm(src)[:, :, ::-1].copy()
    assert a.align(bgr, order="bgr").range_m == r.range_m
    # Any numpy layout of the same pixels gives the same numbers: a reversed view (negative strides), the first three
    # channels of a 4-channel array (pixels not packed), an upside-down view flipped back.
    rgb = read_ppm(src)
    assert a.align(rgb[:, :, ::-1], order="bgr").range_m == r.range_m
    rgba = np.concatenate([rgb, np.zeros_like(rgb[:, :, :1])], axis=2)
    assert a.align(rgba[:, :, :3]).range_m == r.range_m
    assert a.align(rgb[::-1][::-1]).range_m == r.range_m
    assert a.align(rgb[::-1]).range_m != r.range_m  # upside down: other pixels, other numbers
    frozen = rgb.copy()
    frozen.setflags(write=False)
    assert a.align(frozen).range_m == r.range_m
    chw = torch.from_numpy(rgb).permute(2, 0, 1).float() / 255
    chw[0, 0, 0] = float("inf")
    with pytest.raises(airalign.InputError, match="NaN or infinite"):
        a.align(chw)
    assert a.models == 5 and a.provenance["models"] == 5
    with pytest.raises(TypeError):  # two images in memory: the stream form is the way
        a.align(read_ppm(src), tgt)


# ---- errors -------------------------------------------------------------------------------------------------------


def test_errors_become_python_exceptions_with_the_cli_messages(tmp_path, stores):
    bad = tmp_path / "bad_store"
    bad.mkdir()
    (bad / "manifest.json").write_text("{ not json")
    with pytest.raises(airalign.InputError) as e:
        airalign.FeatureStore(bad)
    assert isinstance(e.value, ValueError) and "manifest.json" in str(e.value)
    with pytest.raises(FileNotFoundError):
        airalign.FeatureStore(tmp_path / "missing")
    assert issubclass(FileNotFoundError, OSError)
    with pytest.raises(airalign.UsageError) as e:
        airalign.extract(data=tmp_path, weights=WEIGHTS, out=tmp_path / "o", batch=0)
    assert "--batch" in str(e.value) and isinstance(e.value, ValueError)
    with pytest.raises(airalign.UsageError, match='device "gpu": expected cpu, cuda or cuda:N'):  # as the CLI says
        airalign.Pi3(WEIGHTS, config=CONFIG, device="gpu")
    with pytest.raises(airalign.InputError) as e:
        airalign.train(features=stores["test"], out=tmp_path / "r", epochs=2)  # a store without labels
    assert "label" in str(e.value)
    assert not (tmp_path / "r").exists()
    with pytest.raises(airalign.UsageError, match='a list of "key=value" strings, got the string'):
        airalign.train(features=stores["train"], out=tmp_path / "r", set="epochs=1")  # it read "e", "p", ...
    assert not (tmp_path / "r").exists()
    garbage = tmp_path / "w.safetensors"
    garbage.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{}")
    with pytest.raises(airalign.InputError) as e:
        airalign.Pi3(garbage, config=CONFIG)
    assert str(garbage) in str(e.value)
    with pytest.raises(airalign.UsageError):
        airalign.metric(np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(airalign.InputError, match="no rows"):  # as `airalign eval` on empty files
        airalign.metric((np.zeros(0), np.zeros(0)), (np.zeros(0), np.zeros(0)))
    with pytest.raises(airalign.UsageError) as e:
        airalign.set_log_level("loud")
    assert "loud" in str(e.value)
    airalign.set_log_level("warning")
    airalign.set_log_level("info")
    # a required path given as None or "" is refused as that argument (None became "" and the library asked for
    # a command-line flag, "--weights is required"); an optional config of None or "" is "not given"
    with pytest.raises(TypeError, match="weights: a path is required, got None"):
        airalign.Aligner(None, tmp_path)
    with pytest.raises(ValueError, match="model: a path is required, got an empty one"):
        airalign.Aligner(WEIGHTS, "")
    with pytest.raises(TypeError, match="out: a path is required"):
        airalign.train(features=stores["train"], out=None)
    assert airalign.Pi3(WEIGHTS, config=CONFIG).parameters == airalign.Pi3(WEIGHTS, config=str(CONFIG)).parameters
    with pytest.raises(airalign.InputError, match="config"):  # the tiny fixture needs its config: "" is none
        airalign.Pi3(WEIGHTS, config="")



# ---- long calls: progress, Ctrl-C and resume, the GIL --------------------------------------------------------------


def test_a_long_call_stopped_by_ctrl_c_resumes(stores, run, tmp_path):
    # The reference: the session's run, trained uninterrupted with the same options.
    ref = json.loads((run / "summary.json").read_text())
    # Ctrl-C from outside, once the job is under way (after its first progress step): a SIGINT sent by another
    # thread while the main thread is inside C++ with the GIL released.
    out = tmp_path / "run"
    started, seen = threading.Event(), []

    def on_progress(*e):
        seen.append(e)
        started.set()

    def interrupt():
        started.wait(60)
        os.kill(os.getpid(), signal.SIGINT)

    # Python raises KeyboardInterrupt on SIGINT only with its own handler installed, which it leaves out when started
    # with SIGINT ignored (a job started in the background by a non-interactive shell, as some CI runners do).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    killer = threading.Thread(target=interrupt)
    killer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            airalign.train(features=stores["train"], out=out, epochs=EPOCHS, hidden=32, batch=64, progress=on_progress)
    finally:
        killer.join()
        signal.signal(signal.SIGINT, previous)
    assert seen and seen[-1][1] < seen[-1][2] and not seen[-1][4], seen[-1]  # stopped part-way, never finished
    assert (out / "run.json").exists()
    assert not (out / "summary.json").exists()
    resumed = airalign.train(features=stores["train"], out=out, epochs=EPOCHS, hidden=32, batch=64, progress=False)
    assert resumed == ref


def test_other_python_threads_run_while_a_call_is_inside_cpp(stores, tmp_path):
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(time.monotonic())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    # Calls into C++ until they have lasted half a second in all (one on a slow machine; a fast one trains these
    # 20 epochs in under that).
    windows = []
    for i in range(50):
        t0 = time.monotonic()
        airalign.train(features=stores["train"], out=tmp_path / f"run{i}", epochs=20, hidden=32, batch=64,
                       progress=False)
        windows.append((t0, time.monotonic()))
        if sum(b - a for a, b in windows) > 0.5:
            break
    stop.set()
    t.join()
    inside_s = sum(b - a for a, b in windows)
    inside = [x for x in ticks if any(a < x < b for a, b in windows)]
    assert inside_s > 0.5, "50 calls took under half a second: too short to measure"
    # The counter kept ticking during the calls (with the GIL held it could not run at all).
    assert len(inside) > 0.2 * inside_s / 0.002, (len(inside), inside_s, len(windows))


def test_two_threads_long_calls_each_report_to_their_own_callback(stores, tmp_path):
    # The progress hook was one for the process: a second thread's call replaced the first's callback (the first
    # call's events went to the second's), the first call's end removed the second's, and the second's end put back
    # a callback whose call had ended.
    seen = {20: [], 30: []}
    errors = []

    def job(epochs):
        try:
            airalign.train(features=stores["train"], out=tmp_path / f"run{epochs}", epochs=epochs, hidden=32,
                           batch=64, progress=lambda *e: seen[epochs].append(e))
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=job, args=(n,)) for n in seen]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for n, events in seen.items():
        assert events and events[-1][4] is True, (n, events[-5:])  # each got its final event
        assert len({e[2] for e in events if e[0] == "train"}) == 1, (n, {e[2] for e in events})  # one job's total
    assert {e[2] for e in seen[20] if e[0] == "train"} != {e[2] for e in seen[30] if e[0] == "train"}


def test_predict_writes_what_the_cli_writes(run, stores, tmp_path):
    mine = airalign.predict(features=stores["test"], model=run, out=tmp_path / "py", progress=False)
    run_cli("-q", "predict", "--features", stores["test"], "--model", run, "--out", tmp_path / "cli")
    assert mine["rows"] > 0 and mine["wrote_result_txt"]
    for name in ("result.txt", "predictions.csv"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    # predict reports progress like extract and train (a callable was never called), batch by batch
    calls = []
    again = airalign.predict(features=stores["test"], model=run, out=tmp_path / "py2", batch=7,
                             progress=lambda *a: calls.append(a))
    assert len(calls) >= 2 and calls[-1][0] == "predict" and calls[-1][4] is True
    assert calls[-1][1] == calls[-1][2] == again["rows"] and calls[-1][3] == "pairs"


def test_built_against_this_torch():
    assert airalign.built_with_torch.split("+")[0] == torch.__version__.split("+")[0]
    code = ("import sys, types, torch; torch.__version__ = '1.0.0'; import airalign")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=os.path.dirname(__file__))
    assert r.returncode != 0 and "built against torch" in r.stderr and "1.0.0" in r.stderr


def test_the_worked_example_of_docs_python_md_runs_as_written(run, scenes, stores, tmp_path):
    doc = (pathlib.Path(__file__).resolve().parents[2] / "docs" / "python.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", doc, re.S)
    assert blocks, "docs/python.md has no python block"
    example = tmp_path / "example.py"
    example.write_text(blocks[0])
    env = dict(os.environ, AIRALIGN_WEIGHTS=str(WEIGHTS), AIRALIGN_CONFIG=str(CONFIG), AIRALIGN_DATA=str(scenes),
               AIRALIGN_IMAGE_SIZE="56", AIRALIGN_EPOCHS="10")
    r = subprocess.run([sys.executable, str(example)], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "score" in r.stdout and "heading" in r.stdout
