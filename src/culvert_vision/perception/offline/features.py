"""What the learned stage reads about a candidate (its measurements and the previous view's),
and the choice it makes."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.wallpatch import WallPatch, patch_overlap
from culvert_vision.perception.offline.config import APPEARANCE_CUES, Anomaly, OfflineConfig


def with_views(
    anomalies: list[Anomaly], previous: list[Anomaly], cfg: OfflineConfig
) -> list[Anomaly]:
    """Each candidate with what the previous view saw on its patch of wall
    (``measurements["views"]``): how many of the previous frame's candidates overlap it (both
    patches grown by the placement tolerance), the best overlap (intersection over the smaller
    patch) and the highest score among them. ``previous``: the previous frame's candidates,
    unselected (:func:`candidates`)."""

    def grown(m: dict[str, Any]) -> WallPatch | None:
        p = m.get("patch")
        if p is None:
            return None
        t, r = cfg.cross_view_tol_m, cfg.cross_view_tol_rad
        return WallPatch.normalised(p[0] - t, p[1] + t, p[2] - r, p[3] + r)

    prev = [(q, grown(q.measurements)) for q in previous]
    prev_ok = [(q, g) for q, g in prev if g is not None]
    out = []
    for a in anomalies:
        g = grown(a.measurements)
        n, best, score = 0, 0.0, 0.0
        if g is not None:
            for q, gq in prev_ok:
                ov = patch_overlap(g, gq)[1]
                if ov > 0:
                    n += 1
                    best = max(best, ov)
                    score = max(score, q.score)
        views = {"prev_n": n, "prev_overlap": round(best, 4), "prev_score": round(score, 4)}
        out.append(dataclasses.replace(a, measurements={**a.measurements, "views": views}))
    return out


#: What the learned stage reads about a region (perception/offline/learned.py), in order.
REGION_FEATURES: tuple[str, ...] = (
    "log_score",
    *(f"cue_{c}" for c in ("colour", "bright", "dark", "texture", "lines")),
    "cue_behind_wall",
    "cue_protrudes",
    "geo_share",
    "log_area",
    "fill",
    "box_w",
    "box_h",
    "radius_frac",
    "range_m",
    "ranged_frac",
    "water_frac",
    "waterline_m",
    "peak_excess",
    "wall_offset_m",
    "dL",
    "size_along_m",
    "size_around_m",
    "clock_cos",
    "clock_sin",
    "rank",
    "arc_deg",
    "view_prev_n",
    "view_prev_overlap",
    "view_prev_log_score",
)


def region_features(anomalies: list[Anomaly], n_px: int = 1) -> NDArray[np.float64]:
    """Features (N, len(REGION_FEATURES)) of a frame's candidate regions, best score first.
    Missing measurements (a region stereo did not range, one on the water) get fixed
    out-of-range values the trees can split on."""
    rows = []
    for rank, a in enumerate(anomalies):
        m = a.measurements
        c = a.cues
        app = sum(c.get(k, 0.0) for k in APPEARANCE_CUES)
        geo = c.get("behind_wall", 0.0) + c.get("protrudes", 0.0)
        size = m.get("size_m") or [0.0, 0.0]
        clock = m.get("clock")
        ang = 0.0 if clock is None else float(clock) / 12.0 * 2 * np.pi
        per = 1000.0 / max(m.get("n_px", n_px), 1)
        views = m.get("views")

        def num(key: str, default: float, m: dict[str, Any] = m) -> float:
            v = m.get(key)
            return default if v is None else float(v)

        rows.append(
            [
                float(np.log10(max(a.score, 1e-3))),
                *(float(np.log1p(c.get(k, 0.0) * per)) for k in APPEARANCE_CUES[:5]),
                float(np.log1p(c.get("behind_wall", 0.0) * per)),
                float(np.log1p(c.get("protrudes", 0.0) * per)),
                geo / max(app + geo, 1e-9),
                float(np.log10(max(num("area_frac", 0.0), 1e-6))),
                num("fill", 0.5),
                a.box[2] - a.box[0],
                a.box[3] - a.box[1],
                num("radius_frac", 0.3),
                num("range_m", -1.0),
                num("ranged_frac", -1.0),
                num("water_frac", -1.0),
                num("waterline_m", 9.0),
                num("peak_excess", 0.0),
                num("wall_offset_m", 0.0),
                num("dL", 0.0),
                float(size[0]),
                float(size[1]),
                float(np.cos(ang)) if clock is not None else 0.0,
                float(np.sin(ang)) if clock is not None else 0.0,
                float(rank),
                num("arc_deg", -1.0),
                # No previous view (the first waypoint, or one too far back): -1 / -4.
                float(views["prev_n"]) if views else -1.0,
                float(views["prev_overlap"]) if views else -1.0,
                (float(np.log10(max(views["prev_score"], 1e-3))) if views else -4.0),
            ]
        )
    return np.asarray(rows, dtype=np.float64).reshape(-1, len(REGION_FEATURES))


def _proposer_model(cfg: OfflineConfig) -> Any:
    """The shipped proposer model (onnxruntime), None with ``learned=False``; a missing,
    corrupt or mismatched file is a ModelFileError naming it, never a silent fallback."""
    if not cfg.learned:
        return None
    from culvert_vision.perception.offline.learned import load_model

    return load_model("proposer", REGION_FEATURES)


def _select(anomalies: list[Anomaly], cfg: OfflineConfig, meta: dict[str, Any]) -> list[Anomaly]:
    """The learned stage: P(defect) for every candidate, those at ``min_probability`` or
    above, most probable first, ``max_rois`` at most. With ``learned=False``: those scoring
    ``min_score`` or more, best first, ``max_rois`` at most."""
    model = _proposer_model(cfg)
    if model is None or not anomalies:
        # learned=False: the hand-set score decides.
        best = sorted((a for a in anomalies if a.score >= cfg.min_score), key=lambda a: -a.score)
        return best[: cfg.max_rois]
    n_px = int(meta.get("work_px", 1))
    p = model.predict_proba(region_features(anomalies, n_px))
    meta["candidates"] = len(anomalies)
    order = np.argsort(-p, kind="stable")
    out: list[Anomaly] = []
    for i in order:
        if p[i] < cfg.min_probability or len(out) >= cfg.max_rois:
            break
        out.append(dataclasses.replace(anomalies[i], probability=float(p[i])))
    return out


# Logistic calibration of the score: P(the region covers a defect) = sigmoid(a + b log10 s),
# fitted on the ROIs of the simulated benchmark scenes (culvert-110 and two generated ones;
# TP rates 0.05 / 0.15 / 0.3 / 0.75 at scores 2 / 5 / 18 / 55).
_CONF_A, _CONF_B = -3.7, 2.6


def _confidence(score: float) -> float:
    """Calibrated confidence that a region of this score shows a defect (see above)."""
    t = _CONF_A + _CONF_B * float(np.log10(max(score, 1e-6)))
    return float(np.clip(1.0 / (1.0 + np.exp(-t)), 0.02, 0.98))
