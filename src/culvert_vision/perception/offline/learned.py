"""The learned stages of the offline proposer and assessor: small gradient-boosted trees on
hand-made features, fitted and evaluated in plain numpy.

Why trees on features rather than a network: the features (cue strengths, wall residual,
colour difference, range, place on the wall) are few and meaningful, the data are a few
thousand regions from generated scenes, and a forest of depth-3 trees is a few kilobytes,
runs in microseconds and needs nothing beyond numpy.

The models are trained by ``tools/offline_training.py`` on generated scenes only (seeds
listed in the model file) and shipped as JSON beside this module; the benchmark
(``benchmarks/offline_inspection.py``) evaluates them on ``culvert-110`` and on generated
scenes of other seeds. Pure numpy; :func:`load_model` is the only function that reads a file.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

MODEL_FILES = {"proposer": "proposer_model.json", "assessor": "assessor_model.json"}


@dataclass(frozen=True)
class Tree:
    """One regression tree in flat arrays: node i splits on ``feature[i]`` at
    ``threshold[i]`` (x <= t goes to ``left[i]``), or is a leaf (``feature[i] < 0``) with
    ``value[i]``."""

    feature: NDArray[np.int64]
    threshold: NDArray[np.float64]
    left: NDArray[np.int64]
    right: NDArray[np.int64]
    value: NDArray[np.float64]

    def predict(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        node = np.zeros(len(X), dtype=np.int64)
        for _ in range(64):  # depth bound; trees are shallow
            f = self.feature[node]
            inner = f >= 0
            if not np.any(inner):
                break
            xi = X[np.arange(len(X)), np.maximum(f, 0)]
            go_left = xi <= self.threshold[node]
            node = np.where(inner, np.where(go_left, self.left[node], self.right[node]), node)
        return self.value[node]


@dataclass(frozen=True)
class BoostedTrees:
    """A binary classifier: P(y = 1 | x) = sigmoid(bias + sum of the trees' outputs)."""

    features: tuple[str, ...]
    bias: float
    trees: tuple[Tree, ...]
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def predict_proba(self, X: NDArray[np.floating]) -> NDArray[np.float64]:
        """X (N, F) with F = len(features) -> probabilities (N,)."""
        Xa = np.asarray(X, dtype=np.float64)
        if Xa.ndim != 2 or Xa.shape[1] != len(self.features):
            raise ValueError(
                f"features must be (N, {len(self.features)}), got {Xa.shape}: "
                f"expected {', '.join(self.features)}"
            )
        Xa = np.nan_to_num(Xa, nan=0.0, posinf=1e6, neginf=-1e6)
        t = np.full(len(Xa), self.bias)
        for tr in self.trees:
            t += tr.predict(Xa)
        return 1.0 / (1.0 + np.exp(-t))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "culvert-vision-boosted-trees-v1",
            "features": list(self.features),
            "bias": self.bias,
            "trees": [
                {
                    "feature": t.feature.tolist(),
                    "threshold": [round(float(v), 6) for v in t.threshold],
                    "left": t.left.tolist(),
                    "right": t.right.tolist(),
                    "value": [round(float(v), 6) for v in t.value],
                }
                for t in self.trees
            ],
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BoostedTrees:
        if d.get("format") != "culvert-vision-boosted-trees-v1":
            raise ValueError(f"not a boosted-trees model (format {d.get('format')!r})")
        trees = tuple(
            Tree(
                np.asarray(t["feature"], dtype=np.int64),
                np.asarray(t["threshold"], dtype=np.float64),
                np.asarray(t["left"], dtype=np.int64),
                np.asarray(t["right"], dtype=np.int64),
                np.asarray(t["value"], dtype=np.float64),
            )
            for t in d["trees"]
        )
        return cls(tuple(d["features"]), float(d["bias"]), trees, dict(d.get("meta", {})))


def fit_boosted_trees(
    X: NDArray[np.floating],
    y: NDArray[np.integer] | NDArray[np.bool_],
    features: tuple[str, ...],
    *,
    n_trees: int = 120,
    depth: int = 3,
    learning_rate: float = 0.1,
    min_leaf: int = 8,
    l2: float = 1.0,
    n_bins: int = 24,
    meta: dict[str, Any] | None = None,
) -> BoostedTrees:
    """Newton boosting of depth-``depth`` trees on the log loss (split candidates at feature
    quantiles). X (N, F), y (N,) in {0, 1}. Deterministic."""
    Xa = np.nan_to_num(np.asarray(X, dtype=np.float64), nan=0.0, posinf=1e6, neginf=-1e6)
    ya = np.asarray(y, dtype=np.float64)
    if Xa.ndim != 2 or Xa.shape[1] != len(features) or len(ya) != len(Xa):
        raise ValueError(f"X must be (N, {len(features)}) and y (N,), got {Xa.shape}, {ya.shape}")
    p0 = float(np.clip(ya.mean(), 1e-3, 1 - 1e-3))
    bias = float(np.log(p0 / (1 - p0)))
    cuts = [
        np.unique(np.quantile(Xa[:, j], np.linspace(0, 1, n_bins + 1)[1:-1]))
        for j in range(Xa.shape[1])
    ]
    t = np.full(len(Xa), bias)
    trees: list[Tree] = []
    for _ in range(n_trees):
        p = 1.0 / (1.0 + np.exp(-t))
        g, h = p - ya, np.maximum(p * (1 - p), 1e-6)
        tree = _fit_tree(Xa, g, h, cuts, depth, min_leaf, l2, learning_rate)
        trees.append(tree)
        t += tree.predict(Xa)
    return BoostedTrees(tuple(features), bias, tuple(trees), dict(meta or {}))


def _fit_tree(
    X: NDArray[np.float64],
    g: NDArray[np.float64],
    h: NDArray[np.float64],
    cuts: list[NDArray[np.float64]],
    depth: int,
    min_leaf: int,
    l2: float,
    lr: float,
) -> Tree:
    feature: list[int] = []
    threshold: list[float] = []
    left: list[int] = []
    right: list[int] = []
    value: list[float] = []

    def leaf(idx: NDArray[np.intp]) -> int:
        feature.append(-1)
        threshold.append(0.0)
        left.append(-1)
        right.append(-1)
        value.append(float(-lr * g[idx].sum() / (h[idx].sum() + l2)))
        return len(value) - 1

    def grow(idx: NDArray[np.intp], d: int) -> int:
        if d == 0 or len(idx) < 2 * min_leaf:
            return leaf(idx)
        G, Hs = g[idx].sum(), h[idx].sum()
        base = G * G / (Hs + l2)
        best = (0.0, -1, 0.0)
        for j, cj in enumerate(cuts):
            if len(cj) == 0:
                continue
            xj = X[idx, j]
            b = np.searchsorted(cj, xj, side="left")  # x <= cj[k] -> bin <= k
            gl = np.bincount(b, weights=g[idx], minlength=len(cj) + 1).cumsum()[:-1]
            hl = np.bincount(b, weights=h[idx], minlength=len(cj) + 1).cumsum()[:-1]
            nl = np.bincount(b, minlength=len(cj) + 1).cumsum()[:-1]
            ok = (nl >= min_leaf) & (len(idx) - nl >= min_leaf)
            if not np.any(ok):
                continue
            gain = gl**2 / (hl + l2) + (G - gl) ** 2 / (Hs - hl + l2) - base
            gain = np.where(ok, gain, -np.inf)
            k = int(np.argmax(gain))
            if gain[k] > best[0]:
                best = (float(gain[k]), j, float(cj[k]))
        if best[1] < 0:
            return leaf(idx)
        j, thr = best[1], best[2]
        node = len(value)
        feature.append(j)
        threshold.append(thr)
        left.append(-1)
        right.append(-1)
        value.append(0.0)
        m = X[idx, j] <= thr
        left[node] = grow(idx[m], d - 1)
        right[node] = grow(idx[~m], d - 1)
        return node

    grow(np.arange(len(X)), depth)
    return Tree(
        np.asarray(feature, dtype=np.int64),
        np.asarray(threshold),
        np.asarray(left, dtype=np.int64),
        np.asarray(right, dtype=np.int64),
        np.asarray(value),
    )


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


@cache
def load_model(role: str) -> BoostedTrees | None:
    """The shipped model of ``role`` ("proposer" or "assessor"), None when it is not there
    (the hand-set scores are used then)."""
    name = MODEL_FILES.get(role)
    if name is None:
        raise ValueError(f"unknown model role {role!r}; known: {', '.join(MODEL_FILES)}")
    try:
        text = resources.files(__package__ or "").joinpath(name).read_text("utf-8")
    except FileNotFoundError:
        return None
    return BoostedTrees.from_dict(json.loads(text))
