"""The offline proposer: candidates of a frame, the two-view evidence, the learned choice."""

from __future__ import annotations

import dataclasses
import hashlib
import threading
import time
from collections import OrderedDict
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from culvert_vision.core.observation import Camera1Frame
from culvert_vision.core.ports import ProposalResult, RoiProposal
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import (
    CulvertCircle,
)
from culvert_vision.geometry.wallpatch import WallPatch, patch_overlap
from culvert_vision.perception.offline.appearance import (
    _appearance,
    _ranged,
    _resize_depth,
    _resize_rgb,
    depth_groups,
    wall_groups,
)
from culvert_vision.perception.offline.components import (
    _Analysis,
    _components,
    _geometry,
    _model,
    pooled_cues,
    ring_cues,
)
from culvert_vision.perception.offline.config import OFFLINE_MODEL, Anomaly, OfflineConfig
from culvert_vision.perception.offline.features import _confidence, _select, with_views
from culvert_vision.perception.offline.wall import (
    WallModel,
    model_groups,
)


def analyse(
    rgb: NDArray[np.uint8],
    depth: NDArray[np.floating] | None = None,
    camera: PinholeCamera | None = None,
    T_S_C1: NDArray[np.float64] | None = None,
    *,
    circle: CulvertCircle | None = None,
    config: OfflineConfig | None = None,
    previous: list[Anomaly] | None = None,
) -> tuple[list[Anomaly], dict[str, Any]]:
    """Find what looks off in one frame.

    ``rgb`` (H, W, 3) uint8; ``depth`` (H', W') float metres registered to it (any size with
    the same aspect; NaN where unknown) or None; ``camera`` the intrinsics of ``rgb`` (needed,
    with ``T_S_C1`` (4, 4), for the geometric cue and metric sizes); ``previous`` the
    candidates of the previous waypoint's frame (:func:`candidates`), for the two-view
    evidence. Returns the anomalies, best first (most probable first once the learned stage
    chose them), and a dict of what was measured about the frame (fit, falloff).
    """
    cfg = config or OfflineConfig()
    found, meta = candidates(rgb, depth, camera, T_S_C1, circle=circle, config=cfg)
    return select(found, meta, cfg, previous), meta


def select(
    found: list[Anomaly],
    meta: dict[str, Any],
    cfg: OfflineConfig,
    previous: list[Anomaly] | None = None,
) -> list[Anomaly]:
    """The proposals among a frame's candidates: in a modelled culvert, with what the previous
    view saw on each one's patch of wall (when ``previous`` is given), chosen by the learned
    stage; a plain photo's candidates are already its proposals. Writes ``meta["candidates"]``."""
    if not meta.get("modelled"):
        return found
    if previous is not None and cfg.cross_view:
        found = with_views(found, previous, cfg)
        meta["previous_view_candidates"] = len(previous)
    if cfg.learned and cfg.select:
        found = _select(found, cfg, meta)
    return found


def candidates(
    rgb: NDArray[np.uint8],
    depth: NDArray[np.floating] | None = None,
    camera: PinholeCamera | None = None,
    T_S_C1: NDArray[np.float64] | None = None,
    *,
    circle: CulvertCircle | None = None,
    config: OfflineConfig | None = None,
) -> tuple[list[Anomaly], dict[str, Any]]:
    """Every candidate region of one frame, best score first, before any choice (arguments as
    :func:`analyse`). In a modelled culvert (``meta["modelled"]``) up to ``max_candidates`` of
    them; in a plain photo those the hand-set score keeps (``max_rois`` at most)."""
    cfg = config or OfflineConfig()
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
        raise ValueError(f"rgb must be a uint8 array (H, W, 3), got {img.dtype} {img.shape}")
    img = img[..., :3]
    H, W = img.shape[:2]
    meta: dict[str, Any] = {"image_size": [W, H]}
    w = min(cfg.work_width, W)
    h = max(8, round(H * w / W))
    meta["work_px"] = w * h
    rgb_w = _resize_rgb(np.ascontiguousarray(img), w, h)
    rgb_fine = (
        _resize_rgb(np.ascontiguousarray(img), 2 * w, 2 * h)
        if cfg.fine_lines and 2 * w <= W and 2 * h <= H
        else None
    )
    depth_w = None
    if depth is not None:
        dep = np.asarray(depth)
        if dep.ndim != 2:
            raise ValueError(f"depth must be (H, W), got {dep.shape}")
        if abs(dep.shape[1] / dep.shape[0] - W / H) > 0.02:
            meta["warnings"] = [
                f"depth {dep.shape[1]}x{dep.shape[0]} does not match the image's "
                f"aspect {W}x{H}: depth ignored"
            ]
        else:
            depth_w = _resize_depth(dep, w, h)
    if depth_w is None:
        cfg = cfg.for_photo()  # a plain photo: the photo_* settings
    pts_S = None
    offset = None
    model: WallModel | None = None
    range_m: NDArray[np.float64] | None = None
    gcues: dict[str, NDArray[np.float64]] = {}
    groups = depth_groups(depth_w, cfg.depth_bins, cfg.depth_range_m)
    if depth_w is not None and camera is not None and T_S_C1 is not None:
        cam_w = camera.scaled(w, h)
        T = np.asarray(T_S_C1, float)
        pts_S, circle, offset, gcues = _geometry(depth_w, cam_w, T, circle, cfg, meta)
        if circle is not None:
            model, range_m = _model(depth_w, pts_S, cam_w, T, circle, cfg, meta)
            groups = model_groups(
                model,
                range_m,
                _ranged(depth_w, cfg),
                cfg.depth_bins,
                cfg.waterline_band_m,
            )
            if groups is None:
                groups = wall_groups(depth_w, cam_w, T, circle, cfg)
    meta["appearance_groups"] = 0 if groups is None else len(np.unique(groups[groups >= 0]))
    lab, assess, cues = _appearance(rgb_w, depth_w, groups, cfg, meta, model, range_m, rgb_fine)
    cues.update(gcues)
    weight = None
    if cfg.close_range_m is not None:
        r = range_m if range_m is not None else depth_w
        if r is not None:
            with np.errstate(invalid="ignore", divide="ignore"):
                weight = np.where(
                    np.isfinite(r) & (r > cfg.close_range_m), (cfg.close_range_m / r) ** 2, 1.0
                )
    an = _Analysis(
        lab=lab,
        assess=assess,
        cues=cues,
        points_S=pts_S,
        depth=depth_w,
        circle=circle,
        offset_m=offset,
        weight=weight,
        range_m=range_m if range_m is not None else depth_w,
        model=model,
        background_lab=(
            tuple(float(v) for v in np.median(lab[assess], axis=0))  # type: ignore[arg-type]
            if np.count_nonzero(assess) >= 16
            else None
        ),
        meta=meta,
    )
    anomalies = _components(an, cfg)
    if cfg.ring_residual and model is not None and offset is not None and pts_S is not None:
        # Rings of wall off by 1-3 cm (joint offsets), found apart and added as candidates
        # of their own: the regions above stay as they were.
        assert circle is not None
        ring_an = dataclasses.replace(an, cues=ring_cues(offset, pts_S, circle, cfg, meta))
        if any(np.any(v > 0) for v in ring_an.cues.values()):
            anomalies += _novel(_components(ring_an, cfg), anomalies)
    if cfg.pooled_residual and model is not None and offset is not None and depth_w is not None:
        fit = meta.get("culvert_fit", {})
        rms = float(fit.get("rms_m", 0.0) or 0.0)
        pooled_an = dataclasses.replace(an, cues=pooled_cues(offset, depth_w, cfg, rms))
        if any(np.any(v > 0) for v in pooled_an.cues.values()):
            anomalies += _novel(_components(pooled_an, cfg), anomalies)
    anomalies.sort(key=lambda a: -a.score)
    anomalies = anomalies[: cfg.max_candidates]
    meta["modelled"] = model is not None
    meta["circle"] = (
        None
        if circle is None
        else {
            "radius_m": circle.radius_m,
            "center_y_m": circle.center_y_m,
            "center_z_m": circle.center_z_m,
        }
    )
    return anomalies, meta


def _novel(extra: list[Anomaly], kept: list[Anomaly]) -> list[Anomaly]:
    """The regions of ``extra`` that are not already among ``kept``: one whose patch of wall
    lies half inside a kept one's (intersection over the smaller), or, where either has no
    patch of wall (the water's has no area), one whose box centre lies in a kept box, is the
    same find again (the pooled residual re-finds what the per-patch cue found) and would
    only take a slot. A ring boxed on the joint, beside a kept box that stops short of it,
    is new."""

    def patch(a: Anomaly) -> WallPatch | None:
        p = a.measurements.get("patch")
        return None if p is None else WallPatch(*p)

    def same(a: Anomaly, b: Anomaly) -> bool:
        pa, pb = patch(a), patch(b)
        if pa is not None and pb is not None and pa.area > 0 and pb.area > 0:
            return patch_overlap(pa, pb)[1] >= 0.5
        cx, cy = (a.box[0] + a.box[2]) / 2, (a.box[1] + a.box[3]) / 2
        return b.box[0] <= cx <= b.box[2] and b.box[1] <= cy <= b.box[3]

    out: list[Anomaly] = []
    for a in extra:
        if not any(same(a, b) or same(b, a) for b in [*kept, *out]):
            out.append(a)
    return out


class OfflineProposer:
    """Proposer with no model: :func:`analyse` of each camera-1 frame (depth used when given).

    The default with no VLM and the fallback when the VLM fails. ``circle``, when known (e.g.
    from the mission's own culvert fit), replaces the per-frame fit.
    """

    name = "offline"

    def __init__(
        self,
        config: OfflineConfig | None = None,
        *,
        circle: CulvertCircle | None = None,
        **overrides: Any,
    ) -> None:
        base = config or OfflineConfig()
        self.config = (
            OfflineConfig.model_validate({**base.model_dump(), **overrides}) if overrides else base
        )
        self.circle = circle
        # The candidates of the last frames analysed, by content: the previous waypoint's
        # are wanted again for the next one. Only a cache; what is proposed is a function of
        # the two frames alone, so a resumed mission (frames read back from the run folder)
        # proposes exactly what an uninterrupted one did.
        self._cache: OrderedDict[bytes, tuple[list[Anomaly], dict[str, Any]]] = OrderedDict()
        self._lock = threading.Lock()

    #: The mission passes the previous waypoint's frame (``core.ports.TwoViewProposer``).
    uses_previous_frame: Literal[True] = True

    def candidates(self, frame: Camera1Frame) -> tuple[list[Anomaly], dict[str, Any]]:
        """Every candidate region of ``frame`` (:func:`candidates`) and a copy of its meta."""
        h = hashlib.blake2b(digest_size=16)
        h.update(np.ascontiguousarray(frame.rgb).data)
        if frame.depth is not None:
            h.update(np.ascontiguousarray(frame.depth).data)
        h.update(np.ascontiguousarray(frame.T_S_C1, dtype=np.float64).data)
        key = h.digest()
        with self._lock:
            hit = self._cache.get(key)
        if hit is None:
            cam = frame.camera
            H, W = frame.rgb.shape[:2]
            if (cam.width, cam.height) != (W, H):
                cam = cam.scaled(W, H)
            hit = candidates(
                frame.rgb, frame.depth, cam, frame.T_S_C1, circle=self.circle, config=self.config
            )
            with self._lock:
                self._cache[key] = hit
                while len(self._cache) > 4:
                    self._cache.popitem(last=False)
        return list(hit[0]), dict(hit[1])

    def previous_view(
        self, frame: Camera1Frame, previous: Camera1Frame | None
    ) -> list[Anomaly] | None:
        """The previous frame's candidates when it is a view of the same wall from behind
        (at most ``cross_view_max_gap_m`` back), else None."""
        if previous is None or not self.config.cross_view:
            return None
        gap = float(frame.x_m) - float(previous.x_m)
        if not 0.0 < gap <= self.config.cross_view_max_gap_m:
            return None
        return self.candidates(previous)[0]

    def propose(self, frame: Camera1Frame, previous: Camera1Frame | None = None) -> ProposalResult:
        """ROIs of ``frame``; ``previous``: the previous waypoint's frame, whose candidates
        on the same patch of wall count as a second view."""
        t0 = time.perf_counter()
        try:
            found, meta = self.candidates(frame)
            prev = self.previous_view(frame, previous)
            anomalies = select(found, meta, self.config, prev)
        except Exception as exc:  # never raise from propose: the mission must go on
            from culvert_vision.core.ports import VlmFailure

            return ProposalResult(
                backend=self.name,
                model=OFFLINE_MODEL,
                prompt=None,
                box_format="normalized",
                failure=VlmFailure(
                    "other", f"offline analysis failed: {type(exc).__name__}: {exc}"
                ),
                latency_s=time.perf_counter() - t0,
            )
        # Confidence: the learned P(defect) where the model scored the region, else the
        # score's logistic fit; the follow-up probabilities share it out over the frame.
        conf = [
            a.probability if a.probability is not None else _confidence(a.score) for a in anomalies
        ]
        total = sum(conf)
        rois = tuple(
            RoiProposal(
                box=a.box,
                rationale=a.rationale,
                follow_up_probability=c / total if total > 0 else 1.0 / len(anomalies),
                confidence=c,
                label=None,
                warnings=(),
                extra={
                    "cues": {k: round(v, 2) for k, v in a.cues.items()},
                    "score": round(a.score, 3),
                    "probability": None if a.probability is None else round(a.probability, 4),
                    "measurements": a.measurements,
                },
            )
            for a, c in zip(anomalies, conf, strict=True)
        )
        if not rois:
            n = int(meta.get("candidates", 0))
            meta["note"] = (
                f"{n} candidate region(s), none with P(defect) >= {self.config.min_probability}"
                if n
                else f"nothing in the frame stands out above z = {self.config.z_threshold}"
            )
        return ProposalResult(
            backend=self.name,
            model=OFFLINE_MODEL,
            prompt=None,
            box_format="normalized",
            rois=rois,
            raw=None,
            latency_s=time.perf_counter() - t0,
            meta=meta,
        )
