"""airalign: AirAlign's relative-pose alignment (π³ features + trained heads) from Python.

The same C++ library as the `airalign` command line, bound with nanobind (docs/python.md). Tensors are torch tensors
(numpy arrays where asked for), shared with the library without a copy where dtype and device allow.

    import airalign
    pi3 = airalign.Pi3("model.safetensors")
    f_cam, f_pts = pi3.features(images)          # images [B, N, 3, H, W] or [N, 3, H, W] in [0, 1]
    airalign.train(features="store", out="run", epochs=120)
    aligner = airalign.Aligner("model.safetensors", "run")
    r = aligner.align("source.jpg", "target.jpg")
    print(r.heading_deg, r.range_m)
"""
from __future__ import annotations

import json as _json
import os as _os
from typing import Any, Callable, Dict, Optional, Sequence, Tuple, Union

import torch as _torch  # first: the module links the libtorch this torch loads (one libtorch per process)


def _release(version: str) -> str:
    return version.split("+", 1)[0]


from . import _airalign as _core  # noqa: E402

if _release(_torch.__version__) != _release(_core.torch_version):
    raise ImportError(
        f"airalign was built against torch {_core.torch_version} but this Python has torch {_torch.__version__}: "
        "rebuild it in this environment (pip install --force-reinstall --no-deps .)"
    )

__version__: str = _core.version
#: The torch version the module was built against.
built_with_torch: str = _core.torch_version

#: Bad input (a malformed file, a value out of range, a mismatched store): a ValueError, with the CLI's message.
InputError = _core.InputError
#: Bad usage (a missing or malformed option): a ValueError, with the CLI's message.
UsageError = _core.UsageError

PathLike = Union[str, "_os.PathLike[str]"]
Progress = Callable[[str, int, int, str, bool], None]

def set_log_level(level: str) -> None:
    """The library's log lines on stderr: "debug", "info" (the default), "warning", "error" or "off"."""
    _core.set_log_level(level)


__all__ = [
    "set_log_level",
    "Pi3", "Aligner", "AlignResult", "FeatureStore", "Metrics", "metric", "read_result_txt", "read_predictions_csv",
    "extract", "train", "predict", "InputError", "UsageError", "built_with_torch",
]


def _path(p: Optional[PathLike], what: str, must_exist: bool = True, optional: bool = False) -> str:
    """A path argument as text. An optional one may be None or "" (not given); a required one may not (None became
    "" and the library then asked for a command-line flag, "--weights is required")."""
    if p is None or (optional and _os.fspath(p) == ""):
        if optional:
            return ""
        raise TypeError(f"{what}: a path is required, got None")
    s = _os.fspath(p)
    if not s:
        raise ValueError(f"{what}: a path is required, got an empty one")
    if must_exist and s and not _os.path.exists(s):
        raise FileNotFoundError(2, f"{what}: no such file or folder", s)
    return s


def _progress(progress: Union[None, bool, Progress]) -> Any:
    """None/True: tqdm when installed, else the library's own bar on stderr; False: the library's bar; a callable:
    called as progress(label, done, total, unit, final)."""
    if callable(progress):
        return progress
    if progress is False:
        return None
    try:
        from tqdm.auto import tqdm  # type: ignore
    except ImportError:
        return None
    bars: Dict[str, Any] = {}

    def show(label: str, done: int, total: int, unit: str, final: bool) -> None:
        bar = bars.get(label)
        if bar is None:
            bar = bars[label] = tqdm(total=total, desc=label, unit=f" {unit}", dynamic_ncols=True)
        bar.total = total
        bar.n = done
        bar.refresh()
        if final:
            bar.close()
            bars.pop(label, None)

    return show


# ---- π³ ------------------------------------------------------------------------------------------------------------


class Pi3:
    """The frozen π³ backbone, loaded from a checkpoint as published (model.safetensors).

    `config`: a π³ config JSON (default: from the checkpoint, docs/pi3.md §9). `dtype`: "auto" (bf16 where the
    device runs it natively, else f32), "f32", "bf16", "f16", "f64". `device`: "cpu" or "cuda[:N]".
    """

    def __init__(self, weights: PathLike, config: Optional[PathLike] = None, device: str = "cpu",
                 dtype: str = "auto") -> None:
        self._m = _core.Pi3(_path(weights, "weights"), _path(config, "config", optional=True), device, dtype)

    def forward(self, images: Any) -> Dict[str, _torch.Tensor]:
        """π³'s outputs: points [B, N, H, W, 3], local_points, conf [B, N, H, W, 1], camera_poses [B, N, 4, 4].
        `images`: a float tensor or numpy array [B, N, 3, H, W] or [N, 3, H, W] in [0, 1]."""
        return self._m.forward(images)

    def features(self, images: Any) -> Tuple[_torch.Tensor, _torch.Tensor]:
        """AirAlign's per-view features (f_cam [B·N, 512], f_pts [B·N, 1024] at full size), one row per view."""
        return self._m.features(images)

    def prepared(self, images: Any) -> _torch.Tensor:
        """The images as the model receives them (the caller's memory, uncopied, when dtype and device match)."""
        return self._m.prepared(images)

    @property
    def config(self) -> Dict[str, Any]:
        return _json.loads(self._m.config_json)

    @property
    def config_source(self) -> str:
        return self._m.config_source

    @property
    def device(self) -> str:
        return self._m.device

    @property
    def dtype(self) -> str:
        return self._m.dtype

    @property
    def parameters(self) -> int:
        return self._m.parameters


# ---- the Aligner --------------------------------------------------------------------------------------------------


class AlignResult:
    """One alignment: heading_deg, range_m, their spread across the fold models, per-stage milliseconds."""

    __slots__ = ("heading_deg", "range_m", "heading_spread_deg", "range_std", "total_ms", "self_pair", "timings")

    def __init__(self, r: Any) -> None:
        self.heading_deg: float = r.heading_deg
        self.range_m: float = r.range_m
        self.heading_spread_deg: float = r.heading_spread_deg
        self.range_std: float = r.range_std
        self.total_ms: float = r.total_ms
        self.self_pair: bool = r.self_pair
        self.timings: Dict[str, float] = _json.loads(r.timings_json)

    def __repr__(self) -> str:
        return (f"AlignResult(heading_deg={self.heading_deg:.3f}, range_m={self.range_m:.3f}, "
                f"heading_spread_deg={self.heading_spread_deg:.3f}, range_std={self.range_std:.3f}, "
                f"total_ms={self.total_ms:.1f})")


def _is_path(x: Any) -> bool:
    return isinstance(x, (str, _os.PathLike))


class Aligner:
    """The backbone and the fold models of a training run, loaded once (as `airalign align` / `follow` use them).

    `model`: a training run folder (the `out` of `train`). `dtype`: None for the training store's.
    Calls on one Aligner must come from one thread at a time.
    """

    def __init__(self, weights: PathLike, model: PathLike, config: Optional[PathLike] = None, device: str = "cpu",
                 dtype: Optional[str] = None, verify_weights: bool = False) -> None:
        self._a = _core.Aligner(_path(weights, "weights"), _path(model, "model"),
                                _path(config, "config", optional=True), device, dtype or "", verify_weights)

    def set_target(self, image: Any, order: str = "rgb") -> Dict[str, float]:
        """The goal image, decoded, resized and encoded once: a path, an 8-bit [H, W, 3] array (`order` "rgb" or
        "bgr"; any strides, packed pixel rows read in place, other layouts copied) or a float [3, H, W] RGB tensor in
        [0, 1]. Returns its milliseconds per stage."""
        if _is_path(image):
            return _json.loads(self._a.set_target_path(_path(image, "target")))
        return _json.loads(self._a.set_target_array(image, order))

    def align(self, source: Any, target: Any = None, order: str = "rgb") -> AlignResult:
        """align(source, target): the two-image form on two paths. align(frame): one frame (a path or an image as
        set_target takes it) against the target set by set_target."""
        if target is not None:
            if not (_is_path(source) and _is_path(target)):
                raise TypeError("align(source, target) takes two paths; for in-memory images use set_target(image) "
                                "then align(frame)")
            return AlignResult(self._a.align_paths(_path(source, "source"), _path(target, "target")))
        if _is_path(source):
            return AlignResult(self._a.align_frame_path(_path(source, "frame")))
        return AlignResult(self._a.align_frame_array(source, order))

    @property
    def has_target(self) -> bool:
        return self._a.has_target

    @property
    def provenance(self) -> Dict[str, Any]:
        return _json.loads(self._a.provenance_json)

    @property
    def load_timings(self) -> Dict[str, float]:
        return _json.loads(self._a.load_timings_json)

    @property
    def models(self) -> int:
        return self._a.models


# ---- the feature store --------------------------------------------------------------------------------------------


class FeatureStore:
    """A feature store (the `out` of `extract`), read with the same validation as `train` and `predict`. Its
    manifest and pairs.tsv are read and checked once, when it is opened."""

    def __init__(self, path: PathLike) -> None:
        self.path = _path(path, "feature store")
        self._s = _core.FeatureStore(self.path)
        with open(_os.path.join(self.path, "manifest.json"), encoding="utf-8") as f:
            self._manifest = f.read()

    @property
    def manifest(self) -> Dict[str, Any]:
        """manifest.json as it was when the store was opened (and validated), not as it is on disk now."""
        return _json.loads(self._manifest)

    @property
    def pairs(self) -> Dict[str, list]:
        """pairs.tsv as columns: pair_index, scene, json_path, image_a, image_b."""
        return self._s.pairs

    @property
    def shards(self) -> list:
        """The shard names of the manifest's plan."""
        return self._s.shards

    def features(self, as_numpy: bool = False) -> Dict[str, Any]:
        """The whole store, rows sorted by pair_index: f_cam, f_pts (store dtype), heading, range (float64, None
        without labels), pair_index (int64)."""
        return self._s.features(as_numpy)

    def shard(self, name: str, as_numpy: bool = False) -> Dict[str, Any]:
        """One shard, validated, its tensors memory-mapped from the file where alignment allows."""
        return self._s.shard(name, as_numpy)


# ---- the metric ---------------------------------------------------------------------------------------------------


class Metrics(dict):
    """The challenge metric as `airalign eval --json` prints it; dist, ang, score also as attributes."""

    @property
    def dist(self) -> float:
        return self["dist"]

    @property
    def ang(self) -> float:
        return self["ang"]

    @property
    def score(self) -> float:
        return self["score"]


def _columns(x: Any, what: str) -> Tuple[Any, Any]:
    if isinstance(x, tuple) and len(x) == 2:
        # Two tuples of two numbers read as (heading, range) columns and as two (heading, range) rows alike.
        if all(isinstance(c, tuple) and len(c) == 2 for c in x):
            raise UsageError(f"{what}: two pairs of two numbers are either two rows or two columns; pass a dict "
                             f"with heading and range, or an [n, 2] array of rows")
        return x
    if isinstance(x, dict):
        return x["heading"], x["range"]
    t = _torch.as_tensor(x, dtype=_torch.float64)
    if t.dim() != 2 or t.shape[1] != 2:
        raise UsageError(f"{what}: expected a path, (heading, range), a dict with heading and range, or an [n, 2] "
                         f"array; got shape {tuple(t.shape)}")
    return t[:, 0].contiguous(), t[:, 1].contiguous()


def _f64(x: Any) -> Any:
    return _torch.as_tensor(x, dtype=_torch.float64).contiguous()


def metric(pred: Any, truth: Any, rule: Optional[str] = None) -> Metrics:
    """Scores predictions against truths with the challenge metric, as `airalign eval` does.

    `pred`, `truth`: paths of what `eval --pred/--truth` take (result.txt, predictions.csv, a labelled store), or
    in-memory rows (heading, range) / [n, 2] arrays / dicts with heading and range, row i against row i.
    `rule`: default | lamp | clamp1; None: the predictions' training run's rule for a path, else default."""
    if _is_path(pred) and _is_path(truth):
        return Metrics(_json.loads(_core.metric_files(_path(pred, "pred"), _path(truth, "truth"), rule)))
    ph, pr = _columns(pred, "pred")
    th, tr = _columns(truth, "truth")
    return Metrics(_json.loads(_core.metric_arrays(_f64(ph), _f64(pr), _f64(th), _f64(tr), rule or "default")))


def read_result_txt(path: PathLike) -> Tuple[list, list]:
    """A result.txt (`heading range` per line): (headings, ranges), validated as `eval` reads it."""
    return _core.read_result_txt(_path(path, "result.txt"))


def read_predictions_csv(path: PathLike) -> Dict[str, list]:
    """A predictions.csv as columns: pair_index, heading, range, heading_spread_deg, range_std."""
    return _core.read_predictions_csv(_path(path, "predictions.csv"))


# ---- the long jobs ------------------------------------------------------------------------------------------------

_EXTRACT_DEFAULTS = _json.loads(_core.default_extract_options())
_PREDICT_DEFAULTS = _json.loads(_core.default_predict_options())


def extract(*, data: PathLike, weights: PathLike, out: PathLike, split: str = _EXTRACT_DEFAULTS["split"],
            config: Optional[PathLike] = None, image_size: int = _EXTRACT_DEFAULTS["image_size"],
            resize: str = _EXTRACT_DEFAULTS["resize"], dtype: str = _EXTRACT_DEFAULTS["dtype"],
            store_dtype: str = _EXTRACT_DEFAULTS["store_dtype"], device: str = _EXTRACT_DEFAULTS["device"],
            batch: Union[int, str] = _EXTRACT_DEFAULTS["batch"], shard: str = "",
            scenes: Sequence[str] = (), pairs_per_scene: int = _EXTRACT_DEFAULTS["pairs_per_scene"],
            subsample: str = _EXTRACT_DEFAULTS["subsample"], seed: int = _EXTRACT_DEFAULTS["seed"],
            on_bad_image: str = _EXTRACT_DEFAULTS["on_bad_image"], shard_pairs: int = _EXTRACT_DEFAULTS["shard_pairs"],
            loader_threads: int = _EXTRACT_DEFAULTS["loader_threads"], overlap: bool = True,
            verify_weights: bool = False, progress: Union[None, bool, Progress] = None) -> Dict[str, Any]:
    """`airalign extract`: π³ features of a PairUAV split into a feature store; a rerun resumes. Keywords as the
    CLI's flags (`batch="auto"` as --batch auto). Returns the worker's summary."""
    if batch == "auto":
        batch = 0
    elif not isinstance(batch, int) or isinstance(batch, bool) or not 1 <= batch <= 4096:
        raise UsageError(f'--batch: "{batch}" is neither a number of pairs (1..4096) nor auto')
    return _json.loads(_core.extract(_path(data, "data"), _path(weights, "weights"),
                             _path(out, "out", must_exist=False), split, _path(config, "config", optional=True),
                             image_size, resize, dtype, store_dtype, device, batch, shard, list(scenes),
                             pairs_per_scene, subsample, seed, on_bad_image, shard_pairs, loader_threads, overlap,
                             verify_weights, _progress(progress)))


def _fmt_set(key: str, value: Any) -> str:
    if isinstance(value, bool):
        return f"{key}={'true' if value else 'false'}"
    if isinstance(value, float):
        return f"{key}={value!r}"
    return f"{key}={value}"


def train(*, features: PathLike, out: PathLike, config: Optional[PathLike] = None, set: Sequence[str] = (),
          folds: Optional[int] = None, epochs: Optional[int] = None, lr: Optional[float] = None,
          batch: Optional[int] = None, seed: Optional[int] = None, device: Optional[str] = None,
          hidden: Optional[int] = None, fold_batched: Optional[bool] = None,
          progress: Union[None, bool, Progress] = None) -> Dict[str, Any]:
    """`airalign train`: K-fold training of the heads on a labelled store; a rerun resumes by epoch. `config` and
    `set` ("key=value") as --config / --set, then each named option given (None: not given). Returns summary.json."""
    if isinstance(set, (str, bytes)):  # iterated, it would be one key per character
        raise UsageError(f"set: a list of \"key=value\" strings, got the string {set!r}")
    sets = [str(s) for s in set]
    named = {"folds": folds, "epochs": epochs, "lr": lr, "batch": batch, "seed": seed, "device": device,
             "hidden": hidden, "fold_batched": fold_batched}
    sets += [_fmt_set(k, v) for k, v in named.items() if v is not None]
    return _json.loads(_core.train(_path(features, "features"), _path(out, "out", must_exist=False),
                             _path(config, "config", optional=True), sets, _progress(progress)))


def predict(*, features: PathLike, model: PathLike, out: PathLike, snap: str = "",
            snap_sigma_heading: float = 0.0, snap_sigma_range: float = 0.0,
            device: str = _PREDICT_DEFAULTS["device"], batch: int = _PREDICT_DEFAULTS["batch"],
            progress: Union[None, bool, Progress] = None) -> Dict[str, Any]:
    """`airalign predict`: the fold ensemble on a store into `out` (predictions.csv; result.txt for a test store).
    Returns rows, self_pairs, wrote_result_txt and the score on a labelled store."""
    return _json.loads(_core.predict(_path(features, "features"), _path(model, "model"),
                                     _path(out, "out", must_exist=False), snap, snap_sigma_heading, snap_sigma_range,
                                     device, batch, _progress(progress)))
