"""The sim-oracle: a proposer and an assessor that read the simulator's ground truth through an
error model. A test double for the inspection loop (never a default): it answers like a good
VLM would, with known, tunable mistakes, so recall and precision of the loop can be measured.

Error model (:class:`OracleErrorModel`):

* ``miss_rate``: probability that a visible defect gets no proposal, drawn per frame and defect.
* ``false_alarm_rate``: the *expected number* of false alarms per frame (Poisson mean), each a
  box on plain wall (no defect pixels, mostly wall) with a plausible rationale.
* ``jitter``: std of each box edge as a fraction of the box's width (x edges) or height (y).
* ``confidence_noise``: std of Gaussian noise on the reported confidence.
* ``latency_s``: modelled latency of each call (the paper: < 60 s per proposal request).
* ``assess_flip_rate``: probability that the assessor's label is replaced by another one.
* ``rate_limit_rate``: probability that a call is refused as rate limited (HTTP 429, after
  the client's own retries), drawn per request and attempt; the refusal takes
  ``rate_limit_latency_s``. The mission backs off and asks again.

A defect is *visible* in a frame when its truth-mask pixels cover at least
``min_area_fraction`` of the image. Every draw comes from ``rng_for(seed, ...)`` keyed by the
frame's x and the defect or box, never from a shared stream, so a resumed mission gets exactly
the answers of an uninterrupted one.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.core.observation import Camera1Frame, Camera2Frame, WallMosaic
from culvert_vision.core.ports import (
    ASSESSMENT_LABELS,
    AssessmentLabel,
    AssessmentResult,
    ProposalResult,
    RoiProposal,
    VlmFailure,
)
from culvert_vision.geometry.culvert import format_clock, wall_point
from culvert_vision.geometry.transforms import apply_transform, invert_transform
from culvert_vision.mission.revisit import KNOWN_PREFIX
from culvert_vision.seeding import rng_for
from culvert_vision.sim.scene import DEFECT_KINDS, INVERT_KINDS, KIND_PHRASES, Defect, Scene

NAME = "sim-oracle"
MODEL = "sim-oracle/1"


@dataclass(frozen=True)
class OracleErrorModel:
    """How wrong the oracle is (see the module docstring for the exact definitions)."""

    miss_rate: float = 0.0
    false_alarm_rate: float = 0.0
    jitter: float = 0.0
    confidence_noise: float = 0.0
    latency_s: float = 45.0
    assess_flip_rate: float = 0.0
    min_area_fraction: float = 1.5e-4  # of the image, for a defect to count as visible
    confirm_view_fraction: float = 0.7  # of the defect's extent inside a close-up to confirm
    confirm_area_fraction: float = 0.01  # of the close-up the defect must cover to confirm
    rate_limit_rate: float = 0.0
    rate_limit_latency_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("miss_rate", "assess_flip_rate", "rate_limit_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} is a probability in [0, 1], got {v}")
        for name in ("false_alarm_rate", "jitter", "confidence_noise", "latency_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {v}")


def _where(d: Defect) -> str:
    if d.angle_span_rad >= np.pi:
        return (
            f"around the barrel from {format_clock(d.clock_start)} to {format_clock(d.clock_end)}"
        )
    return f"at {format_clock(d.clock_center)}"


def _box_of(
    mask_ids: NDArray[np.int16], W: int, H: int
) -> dict[int, tuple[tuple[float, float, float, float], int]]:
    """Normalised bounding box and pixel count of every id > 0 in the mask."""
    ys, xs = np.nonzero(mask_ids)
    out: dict[int, tuple[tuple[float, float, float, float], int]] = {}
    if ys.size == 0:
        return out
    ids = mask_ids[ys, xs]
    order = np.argsort(ids, kind="stable")
    ids, ys, xs = ids[order], ys[order], xs[order]
    uniq, starts, counts = np.unique(ids, return_index=True, return_counts=True)
    for i, s0, c in zip(uniq, starts, counts, strict=True):
        yy, xx = ys[s0 : s0 + c], xs[s0 : s0 + c]
        box = (
            float(xx.min() / W),
            float(yy.min() / H),
            float((xx.max() + 1) / W),
            float((yy.max() + 1) / H),
        )
        out[int(i)] = (box, int(c))
    return out


def _ring_sector_box(
    mask_ids: NDArray[np.int16], idx: int, W: int, H: int, sectors: int = 12
) -> tuple[float, float, float, float]:
    """Box of the densest sector of a ring-shaped mask (a joint seen down the barrel), as a
    person would box the part of the ring that shows the defect best, not the whole ring."""
    ys, xs = np.nonzero(mask_ids == idx)
    cy, cx = ys.mean(), xs.mean()
    ang = np.arctan2(ys - cy, xs - cx)
    k = np.floor((ang + np.pi) / (2 * np.pi) * sectors).astype(int) % sectors
    best = int(np.argmax(np.bincount(k, minlength=sectors)))
    sel = k == best
    yy, xx = ys[sel], xs[sel]
    return (
        float(xx.min() / W),
        float(yy.min() / H),
        float((xx.max() + 1) / W),
        float((yy.max() + 1) / H),
    )


def _jitter_box(
    box: tuple[float, float, float, float], jitter: float, g: np.random.Generator
) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = box
    if jitter > 0:
        w, h = x1 - x0, y1 - y0
        e = g.standard_normal(4) * jitter
        x0, x1 = x0 + e[0] * w, x1 + e[2] * w
        y0, y1 = y0 + e[1] * h, y1 + e[3] * h
    x0, x1 = sorted((float(np.clip(x0, 0, 1)), float(np.clip(x1, 0, 1))))
    y0, y1 = sorted((float(np.clip(y0, 0, 1)), float(np.clip(y1, 0, 1))))
    # Keep a box a proposer could draw: at least 1 % of the image on each side.
    if x1 - x0 < 0.01:
        c = min(max(0.5 * (x0 + x1), 0.005), 0.995)
        x0, x1 = c - 0.005, c + 0.005
    if y1 - y0 < 0.01:
        c = min(max(0.5 * (y0 + y1), 0.005), 0.995)
        y0, y1 = c - 0.005, c + 0.005
    return (round(x0, 4), round(y0, 4), round(x1, 4), round(y1, 4))


class _Oracle:
    """What the proposer and the assessor share: the scene, the error model and the seed."""

    name = NAME

    def __init__(
        self, scene: Scene, error_model: OracleErrorModel | None = None, seed: int = 0
    ) -> None:
        self.scene = scene
        self.error_model = error_model or OracleErrorModel()
        self.seed = int(seed)
        self._attempts: dict[tuple[Any, ...], int] = {}
        self._lock = threading.Lock()

    def _refused(self, *request: Any) -> VlmFailure | None:
        """A simulated 429 for this attempt at ``request`` (drawn per request and attempt,
        so a resumed mission, which asks again from the first attempt, sees the same)."""
        rate = self.error_model.rate_limit_rate
        if rate <= 0:
            return None
        with self._lock:
            n = self._attempts.get(request, 0)
            self._attempts[request] = n + 1
        if rng_for(self.seed, "oracle", "429", *request, n).random() >= rate:
            return None
        return VlmFailure("rate_limit", "HTTP 429 Too Many Requests (simulated rate limit)")


class SimOracleProposer(_Oracle):
    """Proposes every visible defect of a camera-1 frame's truth mask, through the error
    model. Reads only ``frame.truth``, the scene and the error model."""

    def propose(self, frame: Camera1Frame) -> ProposalResult:
        em = self.error_model
        meta: dict[str, Any] = {"error_model": asdict(em), "seed": self.seed}
        truth = frame.truth
        if not truth or "defect_mask" not in truth:
            return ProposalResult(
                NAME,
                MODEL,
                None,
                "xyxy01",
                failure=VlmFailure(
                    "other",
                    "sim-oracle needs simulator ground truth (frame.truth is None): "
                    "use it with a simulated robot, or pick another proposer backend",
                ),
                latency_s=0.0,
                meta=meta,
            )
        mask = np.asarray(truth["defect_mask"])
        H, W = mask.shape
        xkey = round(float(frame.x_m), 4)
        refused = self._refused("propose", xkey)
        if refused is not None:
            return ProposalResult(
                NAME, MODEL, None, "xyxy01", failure=refused, latency_s=em.rate_limit_latency_s
            )
        boxes = _box_of(mask, W, H)
        rois: list[tuple[RoiProposal, float]] = []
        for idx, (box, count) in sorted(boxes.items()):
            if idx < 1 or idx > len(self.scene.defects):
                continue
            d = self.scene.defects[idx - 1]
            area = count / (H * W)
            if area < em.min_area_fraction:
                continue
            g = rng_for(self.seed, "oracle", "propose", xkey, d.id)
            if g.random() < em.miss_rate:
                continue
            if d.angle_span_rad > np.pi:  # a ring around the barrel: box its clearest part
                box = _ring_sector_box(mask, idx, W, H)
            jb = _jitter_box(box, em.jitter, g)
            conf = 0.55 + 0.06 * d.severity + 0.1 * min(1.0, area / 0.01)
            conf = float(np.clip(conf + g.standard_normal() * em.confidence_noise, 0.05, 0.99))
            dist = d.x_center_m - frame.x_m
            ahead = f"about {dist:.1f} m ahead" if dist >= 0 else f"about {-dist:.1f} m behind"
            rationale = f"{d.phrase} {_where(d)}, {ahead}"
            rois.append(
                (
                    RoiProposal(
                        box=jb,
                        rationale=rationale,
                        follow_up_probability=0.0,
                        confidence=round(conf, 3),
                        label=d.kind,
                        extra={"defect_id": d.id, "false_alarm": False},
                    ),
                    conf * (0.5 + 0.1 * d.severity),
                )
            )
        rois.extend(self._false_alarms(truth, mask, frame, xkey))
        total = sum(w for _, w in rois)
        out = []
        for roi, w in rois:
            p = round(w / total, 4) if total > 0 else 0.0
            out.append(
                RoiProposal(
                    roi.box, roi.rationale, p, roi.confidence, roi.label, roi.warnings, roi.extra
                )
            )
        if out:  # make the rounded probabilities sum to exactly 1
            fix = round(1.0 - sum(r.follow_up_probability for r in out[1:]), 4)
            r0 = out[0]
            out[0] = RoiProposal(
                r0.box, r0.rationale, fix, r0.confidence, r0.label, r0.warnings, r0.extra
            )
        out.sort(key=lambda r: -r.follow_up_probability)
        raw = json.dumps(
            {
                "rois": [
                    {
                        "box": list(r.box),
                        "reason": r.rationale,
                        "confidence": r.confidence,
                        "follow_up_probability": r.follow_up_probability,
                    }
                    for r in out
                ]
            }
        )
        return ProposalResult(
            NAME, MODEL, None, "xyxy01", rois=tuple(out), raw=raw, latency_s=em.latency_s, meta=meta
        )

    def _false_alarms(
        self, truth: dict[str, Any], mask: NDArray[np.int16], frame: Camera1Frame, xkey: float
    ) -> list[tuple[RoiProposal, float]]:
        em = self.error_model
        if em.false_alarm_rate <= 0:
            return []
        g = rng_for(self.seed, "oracle", "false-alarms", xkey)
        n = int(g.poisson(em.false_alarm_rate))
        H, W = mask.shape
        surface = truth.get("surface")
        out: list[tuple[RoiProposal, float]] = []
        wall_kinds = [k for k in DEFECT_KINDS if k not in INVERT_KINDS]
        for j in range(n):
            for _ in range(30):
                w, h = g.uniform(0.05, 0.18), g.uniform(0.05, 0.18)
                x0, y0 = g.uniform(0, 1 - w), g.uniform(0, 1 - h)
                u0, u1, v0, v1 = (
                    int(x0 * W),
                    int((x0 + w) * W) + 1,
                    int(y0 * H),
                    int((y0 + h) * H) + 1,
                )
                if np.mean(mask[v0:v1, u0:u1] > 0) > 0.02:
                    continue
                if surface is not None and np.mean(np.asarray(surface)[v0:v1, u0:u1] == 1) < 0.8:
                    continue
                kind = str(g.choice(wall_kinds))
                clock = float(g.uniform(0.5, 12.0))
                conf = float(
                    np.clip(0.45 + g.standard_normal() * max(em.confidence_noise, 0.05), 0.05, 0.9)
                )
                roi = RoiProposal(
                    box=(round(x0, 4), round(y0, 4), round(x0 + w, 4), round(y0 + h, 4)),
                    rationale=f"{KIND_PHRASES[kind]} at {format_clock(clock)}, faint",
                    follow_up_probability=0.0,
                    confidence=round(conf, 3),
                    label=kind,
                    extra={"defect_id": None, "false_alarm": True, "false_alarm_index": j},
                )
                out.append((roi, conf * 0.5))
                break
        return out


class SimOracleAssessor(_Oracle):
    """Confirms a hypothesis when its defect shows well in a close-up's truth mask, partially
    when only part of it shows, and rejects false alarms; labels flip with the error model's
    ``assess_flip_rate``."""

    def _hypothesis_defect(
        self, hyp: RoiProposal, frame: Camera1Frame | None, closeups: Sequence[Camera2Frame] = ()
    ) -> Defect | None:
        if hyp.extra and str(hyp.extra.get("roi_id", "")).startswith(KNOWN_PREFIX):
            # A revisit's known defect was not proposed from this frame: the inspector looks
            # for it in the middle of its close-ups, where its earlier viewpoint framed it.
            return self._defect_in_middle(closeups)
        did = hyp.extra.get("defect_id") if hyp.extra else None
        if isinstance(did, str):
            try:
                return self.scene.defect(did)
            except KeyError:
                return None
        if hyp.extra and hyp.extra.get("false_alarm"):
            return None
        # A hypothesis from another proposer: the defect that fills most of its box.
        if frame is None or not frame.truth or "defect_mask" not in frame.truth:
            return None
        mask = np.asarray(frame.truth["defect_mask"])
        H, W = mask.shape
        x0, y0, x1, y1 = hyp.box
        sub = mask[
            int(y0 * H) : max(int(y1 * H), int(y0 * H) + 1),
            int(x0 * W) : max(int(x1 * W), int(x0 * W) + 1),
        ]
        counts = np.bincount(sub.ravel(), minlength=len(self.scene.defects) + 1)
        counts[0] = 0
        best = int(np.argmax(counts))
        if best == 0 or counts[best] < 0.05 * sub.size:
            return None
        return self.scene.defects[best - 1]

    def _defect_in_middle(self, closeups: Sequence[Camera2Frame]) -> Defect | None:
        """The defect covering most of the close-ups' middle half (None: plain wall)."""
        counts = np.zeros(len(self.scene.defects) + 1, np.int64)
        total = 0
        for cu in closeups:
            m = (cu.truth or {}).get("defect_mask")
            if m is None:
                continue
            m = np.asarray(m)
            H, W = m.shape
            mid = m[H // 4 : H - H // 4, W // 4 : W - W // 4]
            counts += np.bincount(mid.ravel(), minlength=len(counts))[: len(counts)]
            total += mid.size
        counts[0] = 0
        best = int(np.argmax(counts))
        if best == 0 or counts[best] < 0.01 * max(total, 1):
            return None
        return self.scene.defects[best - 1]

    def _mosaic_view(self, d: Defect, m: WallMosaic) -> tuple[float, float]:
        """Fraction of the defect's extent (a 15 x 15 grid on the wall) a tiled ROI's mosaic
        saw, and the share of the mosaic that part covers."""
        xs = np.linspace(d.x_min_m, d.x_max_m, 15)
        xx, aa = np.meshgrid(xs, np.linspace(d.angle_start_rad, d.angle_end_rad, 15))
        view = float(np.mean(m.seen_at(xx, aa)))
        R = self.scene.circle_S.radius_m
        defect_m2 = (d.x_max_m - d.x_min_m) * (d.angle_end_rad - d.angle_start_rad) * R
        mosaic_m2 = m.valid.size * m.cell_m**2
        return view, min(1.0, view * defect_m2 / max(mosaic_m2, 1e-12))

    def _view_fraction(self, d: Defect, cu: Camera2Frame) -> float:
        """Fraction of the defect's extent (a 7 x 7 grid on the wall) inside the close-up."""
        truth = cu.truth or {}
        T = np.array(cu.T_S_C2, dtype=np.float64)
        T[0, 3] += float(truth.get("x_true_m", cu.x_m)) - cu.x_m
        xs = np.linspace(d.x_min_m, d.x_max_m, 7)
        angs = np.linspace(d.angle_start_rad, d.angle_end_rad, 7)
        xx, aa = np.meshgrid(xs, angs)
        p_S = wall_point(xx.ravel(), aa.ravel(), self.scene.circle_S)
        if d.kind in INVERT_KINDS:
            p_S[:, 2] = np.maximum(p_S[:, 2], self.scene.water_z_m)
        uv, z = cu.camera.project(apply_transform(invert_transform(T), p_S))
        return float(np.mean(cu.camera.in_image(uv) & (z > 0)))

    def assess(
        self,
        hypothesis: RoiProposal,
        closeups: list[Camera2Frame],
        frame: Camera1Frame | None = None,
        mosaic: WallMosaic | None = None,
    ) -> AssessmentResult:
        em = self.error_model
        d = self._hypothesis_defect(hypothesis, frame, closeups)
        xkey = round(
            float(frame.x_m if frame is not None else (closeups[0].x_m if closeups else 0.0)), 4
        )
        box_key = tuple(round(float(b), 4) for b in hypothesis.box)
        refused = self._refused("assess", xkey, *box_key)
        if refused is not None:
            return AssessmentResult(
                NAME, MODEL, None, None, "", failure=refused, latency_s=em.rate_limit_latency_s
            )
        g = rng_for(self.seed, "oracle", "assess", xkey, *box_key)
        meta: dict[str, Any] = {"defect_id": d.id if d else None, "seed": self.seed}
        label: AssessmentLabel
        if not closeups:
            label, desc = "Not Confirmed", "no close-up was taken, nothing to confirm"
        elif all(float(np.mean(c.rgb)) < 6.0 for c in closeups):
            label, desc = "Not Confirmed", "close-ups too dark to judge (were the lights on?)"
        elif d is None:
            label, desc = (
                "Not Confirmed",
                "close-ups show plain wall; no defect at the hypothesised spot",
            )
        else:
            best_n, best_view, best_area = 0, 0.0, 0.0
            idx = self.scene.defects.index(d) + 1
            for cu in closeups:
                m = (cu.truth or {}).get("defect_mask")
                if m is None:
                    continue
                m = np.asarray(m)
                n = int(np.count_nonzero(m == idx))
                area = n / m.size
                view = self._view_fraction(d, cu) if n else 0.0
                if (view, area) > (best_view, best_area):
                    best_n, best_view, best_area = n, view, area
            if mosaic is not None and best_n:  # the tiles together, registered on the wall
                view, area = self._mosaic_view(d, mosaic)
                meta.update(mosaic_view_fraction=round(view, 3))
                best_view, best_area = max((best_view, best_area), (view, area))
            meta.update(view_fraction=round(best_view, 3), area_fraction=round(best_area, 4))
            size = f"about {d.x_max_m - d.x_min_m:.2f} m along the barrel"
            what = f"{d.phrase} {_where(d)}, x {d.x_min_m:.1f}-{d.x_max_m:.1f} m, {size}"
            if (
                best_n
                and best_view >= em.confirm_view_fraction
                and best_area >= em.confirm_area_fraction
            ):
                label, desc = "Confirmed", f"{what}; severity {d.severity} of 5"
            elif best_area >= em.min_area_fraction:
                label, desc = "Partially Confirmed", f"{what}; only part of it is in the close-ups"
            else:
                label, desc = "Not Confirmed", f"the close-ups miss the hypothesised {d.phrase}"
        if em.assess_flip_rate > 0 and g.random() < em.assess_flip_rate:
            others = [lb for lb in ASSESSMENT_LABELS if lb != label]
            label = others[int(g.integers(len(others)))]
            meta["flipped"] = True
        raw = json.dumps({"label": label, "description": desc})
        return AssessmentResult(
            NAME, MODEL, None, label, desc, raw=raw, latency_s=em.latency_s, meta=meta
        )
