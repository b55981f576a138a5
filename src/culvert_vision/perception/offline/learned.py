"""The learned stages of the offline proposer and assessor: gradient-boosted trees on
hand-made features, shipped as ONNX and run by onnxruntime (the runtime of every learned
model of the project).

Why trees on features rather than a network: the features (cue strengths, wall residual,
colour difference, range, place on the wall) are few and meaningful, the data are a few
thousand regions from generated scenes, and a forest of depth-3 trees is a few kilobytes and
runs in microseconds.

The models are trained by ``tools/offline_training.py`` (scikit-learn's
``HistGradientBoostingClassifier``, from the ``[train]`` extra, converted by skl2onnx) on
generated scenes only (seeds listed in the model's metadata) and shipped as ``*.onnx`` beside
this module; the benchmark (``benchmarks/offline_inspection.py``) evaluates them on
``culvert-110`` and on generated scenes of other seeds. Each file carries, in its metadata,
the features it reads (in order), where it was trained, and scikit-learn's probabilities on a
few rows of its training data, so that the shipped file can be checked against the model it
was converted from without scikit-learn. :func:`load_classifier` is the only function that
reads a file; a missing or unreadable one is a :class:`~culvert_vision.errors.ModelFileError`
naming it, never a silent fallback.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.errors import ModelFileError

MODEL_FILES = {"proposer": "proposer_model.onnx", "assessor": "assessor_model.onnx"}
#: ``metadata_props`` keys of a model file (written by tools/offline_training.py).
META_FORMAT, META_FEATURES, META_INFO = "culvert_vision_format", "features", "trained"
FORMAT = "culvert-vision-classifier-v2"
#: What onnxruntime cannot take: NaN and infinities become these (as in training).
_NAN, _BIG = 0.0, 1e6
_RETRAIN = "retrain it with tools/offline_training.py fit, or reinstall culvert-vision"


@dataclass(frozen=True)
class OnnxClassifier:
    """A binary classifier in an ONNX file: P(y = 1 | x) for rows of ``features``."""

    path: str
    features: tuple[str, ...]
    meta: dict[str, Any] = field(compare=False)
    session: Any = field(compare=False, repr=False)  # onnxruntime.InferenceSession

    @property
    def bias(self) -> float:
        """The log-odds of the training base rate (the trees' starting point): the prior the
        model's probabilities hold at."""
        return float(self.meta["bias"])

    def predict_proba(self, X: NDArray[np.floating]) -> NDArray[np.float64]:
        """X (N, F) with F = len(features) -> probabilities (N,)."""
        Xa = np.asarray(X, dtype=np.float64)
        if Xa.ndim != 2 or Xa.shape[1] != len(self.features):
            raise ValueError(
                f"features must be (N, {len(self.features)}), got {Xa.shape}: "
                f"expected {', '.join(self.features)}"
            )
        if len(Xa) == 0:
            return np.zeros(0)
        x32 = prepare(Xa)
        name = self.session.get_inputs()[0].name
        (proba,) = self.session.run(["probabilities"], {name: x32})
        return np.asarray(proba, dtype=np.float64)[:, 1]


def prepare(X: NDArray[np.floating]) -> NDArray[np.float32]:
    """Features as the model reads them, in training and at run time: float32, NaN -> 0,
    infinities -> +-1e6."""
    Xa = np.nan_to_num(np.asarray(X, dtype=np.float64), nan=_NAN, posinf=_BIG, neginf=-_BIG)
    return np.ascontiguousarray(Xa, dtype=np.float32)


def load_classifier(path: str | Path) -> OnnxClassifier:
    """The classifier in ``path`` (an ONNX file written by tools/offline_training.py).
    Raises ModelFileError naming the file when it is missing, unreadable or not ours."""
    p = Path(path)
    if not p.is_file():
        raise ModelFileError(f"model file {p} is missing: {_RETRAIN}")
    try:
        import onnxruntime as ort
    except ImportError as exc:  # a core dependency: only a broken install lacks it
        raise ModelFileError(
            f"model file {p} needs onnxruntime, which is not installed: pip install onnxruntime"
        ) from exc
    opts = ort.SessionOptions()
    # A few dozen rows a frame: one thread, no pool to spin up or contend for.
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        session = ort.InferenceSession(str(p), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own types for a corrupt file
        raise ModelFileError(
            f"model file {p} is not a readable ONNX model ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0][:200]}): {_RETRAIN}"
        ) from exc
    props = session.get_modelmeta().custom_metadata_map
    if props.get(META_FORMAT) != FORMAT or META_FEATURES not in props:
        raise ModelFileError(
            f"model file {p} is an ONNX model but not a culvert-vision classifier (metadata "
            f"{META_FORMAT!r} is {props.get(META_FORMAT)!r}, expected {FORMAT!r}): {_RETRAIN}"
        )
    if "probabilities" not in {o.name for o in session.get_outputs()}:
        raise ModelFileError(f"model file {p} has no 'probabilities' output: {_RETRAIN}")
    features = tuple(json.loads(props[META_FEATURES]))
    meta = json.loads(props.get(META_INFO, "{}"))
    if not isinstance(meta.get("bias"), float | int):
        raise ModelFileError(f"model file {p} lacks its base rate ('bias'): {_RETRAIN}")
    return OnnxClassifier(str(p), features, meta, session)


def model_path(role: str) -> Path:
    """Where the shipped model of ``role`` ("proposer" or "assessor") lies."""
    name = MODEL_FILES.get(role)
    if name is None:
        raise ValueError(f"unknown model role {role!r}; known: {', '.join(MODEL_FILES)}")
    return Path(str(resources.files(__package__ or "").joinpath(name)))


@cache
def load_model(role: str, expected_features: tuple[str, ...] | None = None) -> OnnxClassifier:
    """The shipped model of ``role``; with ``expected_features``, a ModelFileError unless the
    file reads exactly those (a model of other features would be fed the wrong columns)."""
    m = load_classifier(model_path(role))
    if expected_features is not None and m.features != tuple(expected_features):
        raise ModelFileError(
            f"model file {m.path} reads features {', '.join(m.features)}; this version of the "
            f"code computes {', '.join(expected_features)}: {_RETRAIN}"
        )
    return m


def reliability_table(
    p: NDArray[np.floating], y: NDArray[np.integer] | NDArray[np.bool_], n_bins: int = 5
) -> list[dict[str, float | int]]:
    """Observed hit rate per band of predicted probability: what a calibrated confidence
    must match (bands of equal width in [0, 1]; empty bands are left out)."""
    pa, ya = np.asarray(p, dtype=np.float64), np.asarray(y, dtype=np.float64)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    out: list[dict[str, float | int]] = []
    for lo, hi in itertools.pairwise(edges):
        m = (pa >= lo) & ((pa < hi) | (hi >= 1.0))
        if np.any(m):
            out.append(
                {
                    "lo": float(lo),
                    "hi": float(hi),
                    "n": int(m.sum()),
                    "mean_predicted": float(pa[m].mean()),
                    "observed": float(ya[m].mean()),
                }
            )
    return out


def expected_calibration_error(
    p: NDArray[np.floating], y: NDArray[np.integer] | NDArray[np.bool_], n_bins: int = 5
) -> float:
    """The row-weighted mean gap between predicted and observed rate over
    :func:`reliability_table`'s bands."""
    rows = reliability_table(p, y, n_bins)
    n = sum(int(r["n"]) for r in rows)
    if n == 0:
        return float("nan")
    return float(
        sum(int(r["n"]) * abs(float(r["observed"]) - float(r["mean_predicted"])) for r in rows) / n
    )
