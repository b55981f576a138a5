"""The offline assessor: segments the close-up's centre and decides from its own evidence."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from culvert_vision.core.observation import Camera1Frame, Camera2Frame, WallMosaic
from culvert_vision.core.ports import AssessmentLabel, AssessmentResult, RoiProposal
from culvert_vision.perception.offline.appearance import (
    _normalized_blur,
    _normalized_box,
    _resize_rgb,
    colour_name,
    linear_to_lab,
    robust_z,
    srgb_to_linear,
)
from culvert_vision.perception.offline.config import OFFLINE_MODEL

#: What the learned assessor reads about a close-up (:meth:`OfflineAssessor.features`).
CLOSEUP_FEATURES: tuple[str, ...] = (
    "colour_de",
    "lightness_dl",
    "lines_ratio",
    "lines_centre",
    "frame_colour_de",
    "seg_area",
    "seg_centre_dist",
    "seg_z",
    "seg_dark_frac",
    "seg_colour_de",
    "seg_dl",
    "tex_ratio",
    "coherence_centre",
    "periodicity",
    "mean_L",
    "saturated_frac",
)


class OfflineAssessor:
    """Assessment with no model: does the close-up show something where the planner framed
    the ROI (its centre)?

    Stages, each a method: :meth:`contrasts` (centre, the middle 40 %, against the surround,
    the outer 15 %, and against the proposal frame's wall: colour, lightness, thin dark
    lines), :meth:`segment` (the close-up's own anomaly map after its light cone is divided
    out: the connected region at the centre that differs from the rest in lightness, colour
    or thin dark lines, with its area, contrast and colour), :meth:`structure` (orientation
    coherence at the centre and the periodicity of the whole close-up: joints, corrugations
    and masonry courses are straight and repeat, defects are neither), then the decision.

    With the shipped model (``learned``), P(defect) comes from those measurements
    (:data:`CLOSEUP_FEATURES`, trained on generated scenes only); Confirmed needs
    P >= ``confirm_p`` *and* a segmented region at the centre, Partially Confirmed where P
    combined with the proposal's own confidence (Bayes: the model's training base rate
    replaced by that prior) reaches ``partial_p``, else Not Confirmed; a contrast
    ``strong`` times the hand-set threshold, segmented at the centre, confirms whatever the
    model says. Without the
    model, the largest contrast in units of its threshold decides (>= ``confirm``
    Confirmed, >= ``partial`` Partially Confirmed). The description says it was made
    without a VLM, what it saw and measured, and P(defect).
    """

    name = "offline"

    def __init__(
        self,
        *,
        colour_de: float = 5.0,
        lightness_dl: float = 12.0,
        lines_ratio: float = 1.5,
        confirm: float = 1.5,
        partial: float = 1.0,
        work_width: int = 256,
        learned: bool = True,
        confirm_p: float = 0.5,
        partial_p: float = 0.4,
        segment_z: float = 3.0,
        strong: float = 2.0,
    ) -> None:
        self.colour_de = colour_de
        self.lightness_dl = lightness_dl
        self.lines_ratio = lines_ratio
        self.confirm = confirm
        self.partial = partial
        self.work_width = work_width
        self.learned = learned
        self.confirm_p = confirm_p
        self.partial_p = partial_p
        self.segment_z = segment_z
        self.strong = strong

    def _model(self) -> Any:
        if not self.learned:
            return None
        from culvert_vision.perception.offline.learned import load_model

        # A missing, corrupt or mismatched file is a ModelFileError naming it.
        return load_model("assessor", CLOSEUP_FEATURES)

    def contrasts(
        self, lab: NDArray[np.float64], frame_rgb: NDArray[np.uint8] | None = None
    ) -> dict[str, float]:
        """Centre against surround and against the proposal frame's wall (see the class)."""
        H, W = lab.shape[:2]
        centre, ring = _centre_ring(H, W)
        c_lab = np.median(lab[centre], axis=0)
        r_lab = np.median(lab[ring], axis=0)
        d_ab = c_lab[1:] - r_lab[1:]
        frame_de = 0.0
        if frame_rgb is not None:
            f_lab = _lab_small(frame_rgb, 320)
            ok = f_lab[..., 0] > 5  # exposed wall, not the dark far end
            if np.count_nonzero(ok) >= 16:
                d_frame = c_lab[1:] - np.median(f_lab[ok][:, 1:], axis=0)
                frame_de = float(np.hypot(*d_frame))
                if np.hypot(*d_frame) > np.hypot(*d_ab):
                    d_ab = d_frame
        L = lab[..., 0]
        bh = ndimage.grey_closing(L, size=(7, 7)) - L
        lines_c = float(np.mean(bh[centre] > 8.0))
        lines_r = float(np.mean(bh[ring] > 8.0))
        ratio = lines_c / max(lines_r, 0.02) if lines_c >= 0.03 else 0.0
        out = {
            "colour_de": round(float(np.hypot(*d_ab)), 2),
            "lightness_dl": round(float(c_lab[0] - r_lab[0]), 2),
            "lines_ratio": round(ratio, 3),
            "lines_centre": round(lines_c, 4),
            "frame_colour_de": round(frame_de, 2),
            "chroma_a": round(float(d_ab[0]), 2),
            "chroma_b": round(float(d_ab[1]), 2),
        }
        out["evidence_colour"] = round(out["colour_de"] / self.colour_de, 3)
        out["evidence_lightness"] = round(abs(out["lightness_dl"]) / self.lightness_dl, 3)
        out["evidence_structure"] = round(out["lines_ratio"] / self.lines_ratio, 3)
        return out

    def segment(self, lab: NDArray[np.float64]) -> dict[str, float]:
        """The region at the close-up's centre that differs from the rest of it."""
        H, W = lab.shape[:2]
        L = lab[..., 0]
        # The inspection light's cone: divide out a smooth field so the bright centre of the
        # beam is not itself a finding.
        ok = L > 2.0
        field_ = _normalized_blur(L, ok, sigma=max(H, W) / 5.0)
        Ln = L - field_ + float(np.median(L[ok])) if np.any(ok) else L
        mask_all = np.ones((H, W), dtype=bool)
        zs = []
        for v in (Ln, lab[..., 1], lab[..., 2]):
            vp = _normalized_box(v, mask_all, 5)
            zs.append(robust_z(vp, ok))
        zL, za, zb = zs
        bh = ndimage.grey_closing(Ln, size=(7, 7)) - Ln
        zbh = robust_z(_normalized_box(bh, mask_all, 5), ok)
        z = np.maximum.reduce([np.abs(zL), np.hypot(za, zb), zbh])
        z = ndimage.uniform_filter(z, 3)
        mask = (z > self.segment_z) & ok
        labels, n = ndimage.label(mask)
        out = {
            "seg_area": 0.0,
            "seg_centre_dist": 1.0,
            "seg_z": 0.0,
            "seg_dark_frac": 0.0,
            "seg_colour_de": 0.0,
            "seg_dl": 0.0,
        }
        if n == 0:
            return out
        centre, _ = _centre_ring(H, W, 0.25)
        hits = np.bincount(labels[centre], minlength=n + 1)[1:]
        if not np.any(hits):
            return out
        # The segmented region: every component that reaches into the middle half.
        sel = np.isin(labels, np.flatnonzero(hits) + 1)
        yy, xx = np.nonzero(sel)
        bg = ok & ~ndimage.binary_dilation(mask, iterations=2)
        if np.count_nonzero(bg) < 16:
            bg = ok & ~sel
        d_lab = np.median(lab[sel], axis=0) - (
            np.median(lab[bg], axis=0) if np.count_nonzero(bg) else 0.0
        )
        out.update(
            seg_area=round(float(sel.mean()), 4),
            seg_centre_dist=round(float(np.hypot(yy.mean() / H - 0.5, xx.mean() / W - 0.5)), 4),
            seg_z=round(float(np.mean(z[sel])), 3),
            seg_dark_frac=round(float(np.mean(zL[sel] < -self.segment_z)), 3),
            seg_colour_de=round(float(np.hypot(d_lab[1], d_lab[2])), 2),
            seg_dl=round(float(d_lab[0]), 2),
        )
        return out

    def structure(self, lab: NDArray[np.float64]) -> dict[str, float]:
        """Straightness at the centre and repetition over the close-up (structure cues)."""
        H, W = lab.shape[:2]
        L = lab[..., 0]
        gx, gy = ndimage.sobel(L, 1), ndimage.sobel(L, 0)
        jxx, jyy, jxy = (ndimage.gaussian_filter(v, 2.0) for v in (gx * gx, gy * gy, gx * gy))
        coh = np.sqrt((jxx - jyy) ** 2 + 4 * jxy**2) / (jxx + jyy + 1e-9)
        centre, ring = _centre_ring(H, W)
        m1 = ndimage.uniform_filter(L, 5)
        tex = np.sqrt(np.maximum(ndimage.uniform_filter(L * L, 5) - m1 * m1, 0.0))
        per = 0.0
        for prof in (L.mean(axis=0), L.mean(axis=1)):
            p = prof - ndimage.uniform_filter1d(prof, max(5, len(prof) // 8))
            spec = np.abs(np.fft.rfft(p * np.hanning(len(p)))) ** 2
            if len(spec) > 4 and spec[2:].sum() > 0:
                per = max(per, float(spec[2:].max() / spec[2:].sum()))
        return {
            "tex_ratio": round(float(np.median(tex[centre]) / max(np.median(tex[ring]), 1e-3)), 3),
            "coherence_centre": round(float(np.median(coh[centre])), 3),
            "periodicity": round(per, 4),
            "mean_L": round(float(np.mean(L)), 2),
            "saturated_frac": round(float(np.mean(L > 97.0)), 4),
        }

    def measure(
        self, closeup_rgb: NDArray[np.uint8], frame_rgb: NDArray[np.uint8] | None = None
    ) -> dict[str, float]:
        """Every measurement of one close-up (the three stages above)."""
        lab = _lab_small(closeup_rgb, self.work_width)
        return {**self.contrasts(lab, frame_rgb), **self.segment(lab), **self.structure(lab)}

    def features(self, closeup: Camera2Frame, frame: Camera1Frame | None = None) -> list[float]:
        """The measurements the learned stage reads, in :data:`CLOSEUP_FEATURES` order."""
        m = self.measure(closeup.rgb, frame.rgb if frame is not None else None)
        return [float(m[k]) for k in CLOSEUP_FEATURES]

    def _decide(
        self, m: dict[str, float], prior: float | None = None
    ) -> tuple[AssessmentLabel, float, float | None, float | None]:
        """(label, evidence, P(defect | close-up), P(defect | close-up and proposal) or None)
        of one close-up's measurements; ``prior`` is the proposal's own confidence."""
        e = max(m["evidence_colour"], m["evidence_lightness"], m["evidence_structure"])
        model = self._model()
        if model is None:
            lab_: AssessmentLabel = (
                "Confirmed"
                if e >= self.confirm
                else "Partially Confirmed"
                if e >= self.partial
                else "Not Confirmed"
            )
            return lab_, e, None, None
        p = float(model.predict_proba(np.array([[m[k] for k in CLOSEUP_FEATURES]]))[0])
        # The model's P holds at its training base rate (sigmoid of its bias); the proposal's
        # calibrated confidence replaces that prior (Bayes, the two views' evidence taken as
        # independent given the truth). Only Partially Confirmed rests on it: Confirmed needs
        # the close-up's own evidence.
        post = p
        if prior is not None and 0.0 < prior < 1.0:
            q = float(np.clip(prior, 0.02, 0.98))
            lo = np.log(max(p, 1e-6) / max(1 - p, 1e-6)) - model.bias + np.log(q / (1 - q))
            post = float(1.0 / (1.0 + np.exp(-lo)))
        if p >= self.confirm_p and m["seg_area"] > 0:
            return "Confirmed", e, p, post
        # Contrast far beyond the hand-set thresholds, in a region segmented at the centre (or
        # over the whole close-up against the proposal frame's wall), is evidence enough even
        # where the model, which has only seen simulated culverts, is unsure.
        if e >= self.strong * self.confirm and (
            m["seg_area"] > 0 or m["frame_colour_de"] >= self.strong * self.colour_de
        ):
            return "Confirmed", e, p, post
        if post >= self.partial_p:
            return "Partially Confirmed", e, p, post
        return "Not Confirmed", e, p, post

    def assess(
        self,
        hypothesis: RoiProposal,
        closeups: list[Camera2Frame],
        frame: Camera1Frame | None = None,
        mosaic: WallMosaic | None = None,
    ) -> AssessmentResult:
        t0 = time.perf_counter()
        if not closeups:
            from culvert_vision.core.ports import VlmFailure

            return AssessmentResult(
                self.name,
                OFFLINE_MODEL,
                None,
                None,
                "",
                failure=VlmFailure("empty", "no close-ups to assess"),
                latency_s=time.perf_counter() - t0,
            )
        try:
            best: (
                tuple[dict[str, float], AssessmentLabel, float, float | None, float | None] | None
            ) = None
            # A tiled ROI's mosaic is one more view: the whole defect, the tiles registered.
            views = [c.rgb for c in closeups] + ([_filled(mosaic)] if mosaic is not None else [])
            best_view = 0
            for i, rgb in enumerate(views):
                m = self.measure(rgb, frame.rgb if frame is not None else None)
                label, e, p, post = self._decide(m, hypothesis.confidence)
                key = p if p is not None else e
                if best is None or key > (best[3] if best[3] is not None else best[2]):
                    best, best_view = (m, label, e, p, post), i
        except Exception as exc:  # never raise from assess
            from culvert_vision.core.ports import VlmFailure

            return AssessmentResult(
                self.name,
                OFFLINE_MODEL,
                None,
                None,
                "",
                failure=VlmFailure(
                    "other", f"offline assessment failed: {type(exc).__name__}: {exc}"
                ),
                latency_s=time.perf_counter() - t0,
            )
        assert best is not None
        m, label, e, p, post = best
        return AssessmentResult(
            backend=self.name,
            model=OFFLINE_MODEL,
            prompt=None,
            label=label,
            description=_assessment_text(m, e, label, p, post),
            latency_s=time.perf_counter() - t0,
            meta={
                "measurements": m,
                "evidence": round(e, 3),
                "probability": None if p is None else round(p, 4),
                "probability_with_proposal": None if post is None else round(post, 4),
                "hypothesis": hypothesis.rationale,
                "best_view": (
                    "mosaic" if best_view == len(closeups) else f"close-up {best_view + 1}"
                ),
            },
        )


def _filled(m: WallMosaic) -> NDArray[np.uint8]:
    """A mosaic's pixels with what no tile saw (black) set to the median seen wall: black
    would read as a dark defect."""
    rgb = m.rgb.copy()
    if m.valid.any() and not m.valid.all():
        rgb[~m.valid] = np.median(rgb[m.valid], axis=0).astype(np.uint8)
    return rgb


def _centre_ring(H: int, W: int, half: float = 0.2) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The middle (|offset| < half of the frame) and the outer 15 % of an image (H, W)."""
    ry = np.abs((np.arange(H)[:, None] + 0.5) / H - 0.5)
    rx = np.abs((np.arange(W)[None, :] + 0.5) / W - 0.5)
    return (ry < half) & (rx < half), (ry > 0.35) | (rx > 0.35)


def _lab_small(rgb: NDArray[np.uint8], width: int) -> NDArray[np.float64]:
    img = np.ascontiguousarray(np.asarray(rgb)[..., :3])
    w = min(width, img.shape[1])
    h = max(8, round(img.shape[0] * w / img.shape[1]))
    return linear_to_lab(srgb_to_linear(_resize_rgb(img, w, h) / 255.0))


def _assessment_text(
    m: dict[str, float],
    evidence: float,
    label: str,
    p: float | None = None,
    post: float | None = None,
) -> str:
    parts = []
    if m.get("seg_area", 0) > 0:
        name = colour_name(m["seg_dl"], 0.0, 0.0) if m["seg_colour_de"] < 8 else "coloured"
        if m["seg_colour_de"] >= 8:
            name = colour_name(m["seg_dl"], m["chroma_a"], m["chroma_b"])
        article = "an" if name[0] in "aeiou" else "a"
        parts.append(
            f"{article} {name} region covering {m['seg_area']:.0%} of the close-up at its centre "
            f"(dL {m['seg_dl']:+.0f}, dE {m['seg_colour_de']:.0f})"
        )
    if m["evidence_colour"] >= 1.0:
        name = (
            colour_name(0.0, m["chroma_a"], m["chroma_b"])
            if m["colour_de"] >= 8
            else "a different colour"
        )
        parts.append(f"its centre is {name} against the wall (dE {m['colour_de']:.0f})")
    if m["evidence_lightness"] >= 1.0:
        word = "lighter" if m["lightness_dl"] > 0 else "darker"
        parts.append(f"its centre is {word} than its surround (dL {m['lightness_dl']:+.0f})")
    if m["evidence_structure"] >= 1.0:
        parts.append(f"thin dark lines are {m['lines_ratio']:.1f}x as dense in its centre")
    if m.get("periodicity", 0) > 0.3:
        parts.append(f"a repeating pattern (periodicity {m['periodicity']:.2f}: structure?)")
    prob = f", P(defect) {p:.2f} from the close-up" if p is not None else ""
    if post is not None and p is not None and abs(post - p) >= 0.005:
        prob += f", {post:.2f} with the proposal's confidence"
    if not parts:
        return (
            "Offline check (no VLM): the close-up's centre looks like its surround and the "
            f"wall{prob}."
        )
    return f"Offline check (no VLM), {label.lower()}{prob}: " + "; ".join(parts) + "."
