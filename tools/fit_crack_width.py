"""Fit the crack model's width calibration (``crackmodel.WIDTH_GAIN``,
``crackmodel.WIDTH_INTERCEPT_PX``) on generated walls, whose drawn crack widths are known:
every centreline pixel the model finds inside a generated crack gives (the probability
integrated across the crack, the drawn width there); a least-squares line over integrals of
1.5-16 px maps the one to the other. No real photograph is used.

    OMP_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python tools/fit_crack_width.py \
        [--crack-model FILE] [--samples 400] [--size 256] [--seed 20]

Prints the binned medians, the fit, and the constants to paste into crackmodel.py. Seeded:
the same arguments give the same walls and the same fit."""

from __future__ import annotations

import argparse

import numpy as np

from culvert_vision.condition.crackgen import generate_measured_sample
from culvert_vision.condition.crackmodel import (
    OnnxCrackModel,
    _component_centrelines,
    _run_width_px,
    crack_segmenter,
    profile_width_px,
)
from culvert_vision.condition.segment import _SRGB_LUT


def pairs(model: OnnxCrackModel, samples: int, size: int, seed: int) -> np.ndarray:
    """(integral, drawn width) (N, 2) at the model's centreline pixels inside generated
    cracks."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(samples):
        g, mask, width = generate_measured_sample(rng, size, p_crack=1.0)
        prob = model.probability(_SRGB_LUT[g].astype(np.float32))
        rc, normal, _, kept = _component_centrelines(prob > model.threshold, 20.0)
        if rc.shape[0] == 0:
            continue
        raw = profile_width_px(prob, rc, normal, _run_width_px(kept, rc, normal))
        inside = mask[rc[:, 0], rc[:, 1]]
        out.append(np.stack([raw[inside], width[rc[inside, 0], rc[inside, 1]]], -1))
    return np.concatenate(out) if out else np.zeros((0, 2))


def fit(xy: np.ndarray, lo: float = 1.5, hi: float = 16.0) -> tuple[float, float]:
    """Least-squares (gain, intercept) of drawn width on integral over integrals in [lo, hi]."""
    s = (xy[:, 0] >= lo) & (xy[:, 0] <= hi)
    A = np.stack([xy[s, 0], np.ones(int(s.sum()))], -1)
    gain, intercept = np.linalg.lstsq(A, xy[s, 1], rcond=None)[0]
    return float(gain), float(intercept)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--crack-model", default=None, help="ONNX file (default: the shipped one)")
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--seed", type=int, default=20)
    a = ap.parse_args()
    model = crack_segmenter(a.crack_model)
    if not isinstance(model, OnnxCrackModel):
        raise SystemExit("no crack model installed (onnxruntime and the model file)")
    xy = pairs(model, a.samples, a.size, a.seed)
    print(f"{xy.shape[0]} centreline pixels inside generated cracks ({a.samples} walls)")
    for b in np.arange(1.0, 16.0, 1.0):
        s = (xy[:, 0] >= b) & (xy[:, 0] < b + 1)
        if s.sum() >= 20:
            print(f"  integral {b:4.1f}-{b + 1:4.1f} px: {int(s.sum()):5d} px, drawn width "
                  f"median {np.median(xy[s, 1]):.2f}")  # fmt: skip
    gain, intercept = fit(xy)
    print(f"WIDTH_GAIN = {gain:.2f}\nWIDTH_INTERCEPT_PX = {intercept:.2f}")


if __name__ == "__main__":
    main()
