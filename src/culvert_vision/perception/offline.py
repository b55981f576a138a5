"""The offline proposer: "what looks off" with no model and no network (paper, Limitations).

Two kinds of cue, each scored against the frame's *own* robust background statistics, so
nothing is tuned to one culvert or one defect taxonomy:

- appearance: colour (CIELAB chroma), brightness, texture (local spread) and edge density,
  after undoing the light's falloff with depth (a fitted power law, where depth is given) or
  with a large-scale illumination field (where it is not);
- geometry (depth only): residuals of the surface against the fitted culvert wall
  (:func:`~culvert_vision.geometry.fit_culvert`, :func:`~culvert_vision.geometry.radial_offset`):
  material missing behind the wall (spalling, section loss, open joints) or protruding into the
  culvert (debris, deformation, joint offsets). A cue a VLM does not have.

In a culvert (depth, a pose and a wall fit) the scene is modelled first
(:mod:`culvert_vision.perception.offline_wall`): the water plane from where the ranged wall
stops, and for every pixel the surface it shows (wall or water), its range (measured, or
modelled where stereo has holes), its place on the wall and its distance from the water line.
That model is what keeps the usual false alarms out:

- statistics per (range band x wall sector x ranged or not), with the water and the wet band
  along the water line as groups of their own, and no texture or line cue on that band;
- colour and lightness judged with each patch's own sensor noise (the dark far end is noise
  once the falloff is undone) and trusted in proportion to the raw signal;
- daylight through a portal and water that mirrors the far end are not judged at all;
- structure that repeats around the culvert (ring joints, corrugations, masonry courses) or
  along it (seams) is subtracted from the texture and line cues, and straight coherent lines
  (block joints) count less than meandering ones (cracks);
- a region's score falls as (close_range_m / range)^2 beyond close_range_m (the next waypoint
  sees it closer), weak regions (score < min_score) are not proposed, and a geometric ring
  (a joint offset seen on both walls) is proposed once.

Anomalous pixels become connected components, components become boxes, and each box gets a
rationale written from what was measured (colour, size in metres and clock position when
depth places it on the wall, frame-relative words when not).

A region that runs round the culvert (a ring joint, a joint offset) is boxed on one piece of
the ring, where the box's edge lies on the ring: the box of the whole ring is mostly nearer
wall and far interior, and the ROI placed from it would land in front of the joint.

Two views: the mission passes the previous waypoint's frame (``propose(frame, previous=...)``,
at most ``cross_view_max_gap_m`` back). Each candidate's patch of wall (the modelled surface of
its pixels, in the culvert frame S through ``T_S_C1``) is matched with the previous frame's
candidates: a patch that looks off from both waypoints counts more, a glint or a reflection on
the water moves with the lamps and is seen once. The proposal is a function of the two frames
alone (the candidates of the previous one are cached, not remembered), so a resumed mission,
which reads both frames back from its run folder, proposes what an uninterrupted one did.

In a modelled culvert a learned stage then decides (:mod:`culvert_vision.perception.
offline_learned`): every candidate region (up to ``max_candidates``) is described by
:data:`REGION_FEATURES` (cue strengths, wall residual, size, fill, range, place on the wall and
against the water line, how far round the wall it runs, what the previous view saw there) and
a small boosted-tree model, trained on generated scenes only (``tools/offline_training.py``),
gives P(the region's wall patch matches a true defect).
Regions at ``min_probability`` or above are proposed, most probable first; P is the ROI's
confidence (calibrated: see the reliability table of ``benchmarks/offline_inspection.py``) and
the follow-up probabilities share it out over the frame. A plain photo (no depth, no wall fit)
is judged by the hand-set score and its logistic fit, as the model has never seen one.

The assessor (:class:`OfflineAssessor`) segments the close-up's centre and decides from the
close-up's own evidence, with a model of its own. Pure numpy/SciPy; no I/O beyond reading
the shipped model files; deterministic.
"""

from __future__ import annotations

import dataclasses
import hashlib
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator
from scipy import ndimage

from culvert_vision.core.observation import Camera1Frame, Camera2Frame
from culvert_vision.core.ports import AssessmentLabel, AssessmentResult, ProposalResult, RoiProposal
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import (
    CulvertCircle,
    CulvertFitError,
    estimate_water_z,
    fit_culvert,
    format_clock,
    radial_offset,
    wall_angle,
)
from culvert_vision.geometry.transforms import apply_transform
from culvert_vision.geometry.wallpatch import WallPatch, patch_overlap
from culvert_vision.perception.fusion import ray_cylinder_depth
from culvert_vision.perception.offline_wall import (
    WallModel,
    model_groups,
    repeated_structure,
    wall_model,
)

OFFLINE_MODEL = "offline-anomaly-v1"
APPEARANCE_CUES = ("colour", "bright", "dark", "texture", "lines", "edges")


class OfflineConfig(BaseModel):
    """Settings of the offline proposer. Defaults are scale-free (fractions of the frame,
    robust z-scores), so they carry over between cameras and culverts."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    work_width: int = Field(default=320, ge=32)  # analysis resolution (px); keeps it fast
    z_threshold: float = Field(default=3.0, gt=0)  # robust z above which a pixel is anomalous
    min_area_fraction: float = Field(default=0.0006, gt=0, lt=1)  # smallest component kept
    max_rois: int = Field(default=3, ge=1)  # the paper saw 3-4 ROIs per waypoint
    # A region's score (range-weighted summed excess z per 1000 frame pixels) below which it
    # is not proposed: in the simulated benchmark scenes no region scoring under 2 covered a
    # defect (see benchmarks/offline_proposer.py), and such weak regions only fill slots.
    min_score: float = Field(default=2.0, ge=0)
    # The learned stage (perception/offline_learned.py): regions scoring at least
    # candidate_min_score (up to max_candidates, best first) are scored by the shipped model
    # of P(the region is a defect) from their measurements; those at min_probability or above
    # are proposed, max_rois at most, and the probability is their confidence. Without the
    # model file, or with learned=False, min_score and the logistic fit below decide.
    learned: bool = True
    candidate_min_score: float = Field(default=0.3, ge=0)
    max_candidates: int = Field(default=20, ge=1)
    min_probability: float = Field(default=0.10, ge=0, le=1)
    select: bool = True  # False: every candidate, unselected (what the training reads)
    merge_gap_fraction: float = Field(default=0.015, ge=0)  # boxes closer than this merge
    max_merged_area_fraction: float = Field(default=0.2, gt=0, le=1)  # unless they grow past
    pad_fraction: float = Field(default=0.01, ge=0)  # margin added around each box
    # A region running more than ring_arc_deg round the wall (a ring joint, an offset) is
    # boxed on its strongest ring_piece_deg of wall, so that its ROI frames the ring.
    ring_arc_deg: float = Field(default=100.0, gt=0)
    ring_piece_deg: float = Field(default=45.0, gt=0, le=360)
    # Two views (the previous waypoint's frame, at most cross_view_max_gap_m behind): each
    # candidate's wall patch is matched with the previous frame's candidates, grown by
    # cross_view_tol_m along and cross_view_tol_rad around (the two placements' noise). A
    # patch of wall that looks off from both counts more; a glint or a reflection moves.
    cross_view: bool = True
    cross_view_max_gap_m: float = Field(default=3.0, gt=0)
    cross_view_tol_m: float = Field(default=0.15, ge=0)
    cross_view_tol_rad: float = Field(default=0.15, ge=0)
    # Under-exposed: linear luminance below dark_floor, or (without depth, where the dark far
    # end of a culvert cannot be told from a dark stain) below dark_relative x the median.
    dark_floor: float = Field(default=0.003, ge=0)
    dark_relative: float = Field(default=0.05, ge=0, lt=1)
    saturated: float = Field(default=0.97, gt=0, le=1)  # all channels above: glare
    # Geometry: residual against the fitted wall above max(base, k * z^2, n * rms) counts.
    wall_residual_base_m: float = Field(default=0.02, gt=0)
    wall_residual_k_per_m: float = Field(
        default=0.008, ge=0
    )  # 3 sigma of stereo per z^2, per pixel
    wall_residual_rms_factor: float = Field(default=4.0, gt=0)
    geometry_max_depth_m: float = Field(default=8.0, gt=0)
    # Appearance statistics per band of equal depth (0: one set for the frame); beyond
    # appearance_max_depth_m the wall is not judged (the next waypoint sees it closer).
    depth_bins: int = Field(default=6, ge=0)
    patch_px: int = Field(default=5, ge=1)  # colour/lightness judged over patches this wide
    # Appearance cues in use, of: colour, bright, dark, texture, lines (thin dark lines, black-
    # hat), edges (density of strong edges: off by default, it fires on corrugations, joints
    # and water lines as much as on defects; see benchmarks/offline_proposer.py).
    appearance_cues: tuple[str, ...] = ("colour", "bright", "dark", "texture", "lines")
    smooth_px: float = Field(default=1.5, ge=0)  # Gaussian on the anomaly map before thresholding
    score_floor: float = Field(default=0.5, ge=0)  # smoothed excess z a region must reach
    appearance_max_depth_m: float | None = Field(default=14.0, gt=0)
    # Beyond close_range_m a region's score falls as (close_range_m / range)^2: the next
    # waypoint sees it closer (lowered, not dropped, so a lone far anomaly is still reported).
    close_range_m: float | None = Field(default=7.0, gt=0)
    # The wet band along the water line (either side of it, metres): its own statistics, and
    # no texture or line cue there (the edge of the water is no crack).
    waterline_band_m: float = Field(default=0.10, ge=0)
    # Subtract structure that repeats around or along the culvert (corrugations, ring joints,
    # masonry courses, seams) from the texture, line and edge cues.
    suppress_repeats: bool = True
    line_window_px: int = Field(default=7, ge=1)  # thin-line density window (working px)
    min_signal_L: float = Field(default=6.0, ge=0)  # raw CIELAB L below which colour is noise
    # Weight taken off coherent straight structure (joints) in the texture and line cues,
    # in a culvert modelled from depth.
    straight_suppression: float = Field(default=1.0, ge=0, le=1)
    outside_light_factor: float = Field(default=3.0, gt=1)  # unranged and this much brighter
    fine_lines: bool = True  # thin dark lines looked for at twice work_width (hairline cracks)
    depth_range_m: tuple[float, float] = (0.3, 20.0)
    fit_points: int = Field(default=2000, ge=100)  # depth points given to the wall fit
    fit_iterations: int = Field(default=200, ge=10)
    seed: int = 0

    @field_validator("appearance_cues")
    @classmethod
    def _known_cues(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = sorted(set(v) - set(APPEARANCE_CUES))
        if bad:
            raise ValueError(f"unknown cue(s) {bad}; known: {', '.join(APPEARANCE_CUES)}")
        return v


@dataclass(frozen=True)
class Anomaly:
    """One anomalous region: box in [0, 1] (x first), its score and what was measured."""

    box: tuple[float, float, float, float]
    score: float
    cues: dict[str, float]  # cue name -> summed excess z over the region
    rationale: str
    measurements: dict[str, Any] = field(default_factory=dict)
    probability: float | None = None  # the learned stage's P(defect), None without it


# -- colour -----------------------------------------------------------------------------------
_M_RGB_XYZ = np.array(
    [
        [0.4124564, 0.3575761, 0.1804375],
        [0.2126729, 0.7151522, 0.0721750],
        [0.0193339, 0.1191920, 0.9503041],
    ]
)
_WHITE_D65 = np.array([0.95047, 1.0, 1.08883])


def srgb_to_linear(rgb01: NDArray[np.floating]) -> NDArray[np.float64]:
    """sRGB in [0, 1] (..., 3) -> linear RGB (..., 3)."""
    c = np.asarray(rgb01, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_lab(lin: NDArray[np.floating]) -> NDArray[np.float64]:
    """Linear RGB (..., 3) -> CIELAB (..., 3) under D65."""
    xyz = np.asarray(lin, dtype=np.float64) @ _M_RGB_XYZ.T / _WHITE_D65
    f = np.where(xyz > 0.008856, np.cbrt(np.maximum(xyz, 0.0)), 7.787 * xyz + 16.0 / 116.0)
    L = 116.0 * f[..., 1] - 16.0
    a = 500.0 * (f[..., 0] - f[..., 1])
    b = 200.0 * (f[..., 1] - f[..., 2])
    return np.stack([L, a, b], -1)


def colour_name(dL: float, a: float, b: float) -> str:
    """Plain words for a colour difference from the background (CIELAB a*, b* of the region,
    dL its lightness minus the background's)."""
    chroma = float(np.hypot(a, b))
    if chroma < 8.0:
        if dL > 8:
            return "pale, whitish"
        if dL < -8:
            return "dark"
        return "grey"
    hue = float(np.degrees(np.arctan2(b, a))) % 360.0
    if hue < 25 or hue >= 330:
        name = "reddish"
    elif hue < 70:
        name = "orange-brown"
    elif hue < 105:
        name = "yellowish"
    elif hue < 200:
        name = "greenish"
    elif hue < 290:
        name = "bluish"
    else:
        name = "purplish"
    if dL < -15:
        name = "dark " + name
    return name


# -- robust statistics ------------------------------------------------------------------------
def robust_z(v: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """(v - median) / (1.4826 MAD) with the statistics taken over ``mask`` only."""
    vals = v[mask]
    if vals.size < 16:
        return np.zeros_like(v)
    # The scale is floored with a fraction of the standard deviation: a cue that is zero over
    # most of the frame (edge density on a smooth wall) has MAD = 0 and would flag every blip.
    med, scale = _robust_stats(vals)
    return (v - med) / scale


def _robust_stats(vals: NDArray[np.float64]) -> tuple[float, float]:
    med = float(np.median(vals))
    mad = float(np.median(np.abs(vals - med)))
    return med, max(1.4826 * mad, 0.5 * float(np.std(vals)), 1e-6 + 1e-3 * max(abs(med), 1.0))


class GroupIndex:
    """Pixel indices of each group (e.g. bands of equal depth), built once per frame so that
    every cue's per-group statistics cost one gather each."""

    def __init__(
        self, groups: NDArray[np.int_] | None, mask: NDArray[np.bool_], min_pixels: int = 200
    ):
        self.parts: list[tuple[NDArray[np.intp], NDArray[np.intp]]] = []
        if groups is None:
            return
        flat = groups.ravel()
        m = mask.ravel()
        order = np.argsort(flat, kind="stable")
        sorted_g = flat[order]
        starts = np.flatnonzero(np.r_[True, sorted_g[1:] != sorted_g[:-1]])
        ends = np.r_[starts[1:], len(order)]
        for a, b in zip(starts, ends, strict=True):
            if sorted_g[a] < 0:
                continue
            idx = order[a:b]
            sel = idx[m[idx]]
            if len(sel) >= min_pixels:
                self.parts.append((idx, sel))

    def __len__(self) -> int:
        return len(self.parts)


def grouped_robust_z(
    v: NDArray[np.float64],
    mask: NDArray[np.bool_],
    groups: GroupIndex | None,
    se: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """:func:`robust_z` with statistics per group (so texture and light that change with
    range are compared like with like). Pixels outside every big enough group use the
    statistics of the whole ``mask``. ``se`` (same shape as ``v``), when given, is each
    value's own standard error (sensor noise of a patch mean), added in quadrature to the
    group's scale: a dark, noisy patch needs a larger difference to count."""
    vals = v[mask]
    if vals.size < 16:
        return np.zeros_like(v)
    med0, scale0 = _robust_stats(vals)
    flat_v = v.ravel()
    flat_se = None if se is None else se.ravel()
    flat_o = np.empty(flat_v.shape)

    def put(idx: NDArray[np.intp] | slice, med: float, scale: float) -> None:
        den = scale if flat_se is None else np.hypot(scale, flat_se[idx])
        flat_o[idx] = (flat_v[idx] - med) / den

    put(slice(None), med0, scale0)
    for idx, sel in groups.parts if groups else ():
        med, scale = _robust_stats(flat_v[sel])
        put(idx, med, scale)
    return flat_o.reshape(v.shape)


def depth_groups(
    depth_w: NDArray[np.float64] | None, n_bins: int, depth_range_m: tuple[float, float]
) -> NDArray[np.int_] | None:
    """Bands of equal pixel count in log depth (0..n_bins-1); n_bins for pixels without depth."""
    if depth_w is None or n_bins < 2:
        return None
    lo, hi = depth_range_m
    ok = np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
    if np.count_nonzero(ok) < 200 * n_bins:
        return None
    ld = np.log(np.where(ok, depth_w, 1.0))
    edges = np.quantile(ld[ok], np.linspace(0, 1, n_bins + 1)[1:-1])
    g = np.searchsorted(edges, ld).astype(np.int_)
    return np.where(ok, g, n_bins)


def wall_groups(
    depth_w: NDArray[np.float64],
    camera_w: PinholeCamera,
    T_S_C1: NDArray[np.float64],
    circle: CulvertCircle,
    cfg: OfflineConfig,
) -> NDArray[np.int_] | None:
    """Groups for appearance statistics in a culvert: bands of equal range crossed with four
    sectors of the wall (crown, right, invert, left) and with whether stereo ranged the pixel,
    so the wet invert is not judged against the dry crown, nor the far wall against the near.
    Range where the depth has holes (water, dark surfaces) comes from the fitted wall."""
    h, w = depth_w.shape
    uv = camera_w.pixel_grid(1).reshape(-1, 2)
    z_wall = ray_cylinder_depth(uv, camera_w, T_S_C1, circle)
    ok_wall = np.isfinite(z_wall)
    ang = np.full(h * w, np.nan)
    if np.any(ok_wall):
        p_S = apply_transform(T_S_C1, camera_w.backproject(uv[ok_wall], z_wall[ok_wall]))
        ang[ok_wall] = wall_angle(p_S, circle)
    lo, hi = cfg.depth_range_m
    d = depth_w.reshape(-1)
    with np.errstate(invalid="ignore"):
        ok_d = np.isfinite(d) & (d >= lo) & (d <= hi)
    rng_ = np.where(ok_d, d, z_wall)
    ok = np.isfinite(rng_) & (rng_ > 0) & np.isfinite(ang)
    n_bins = max(cfg.depth_bins, 1)
    if np.count_nonzero(ok) < 200 * n_bins:
        return None
    lr = np.log(np.where(ok, rng_, 1.0))
    edges = np.quantile(lr[ok], np.linspace(0, 1, n_bins + 1)[1:-1]) if n_bins > 1 else np.array([])
    band = np.searchsorted(edges, lr)
    sector = np.floor(np.mod(np.where(ok, ang, 0.0) + np.pi / 4, 2 * np.pi) / (np.pi / 2)).astype(
        int
    )
    # Surfaces the stereo cannot range (standing water, very dark or specular patches) are
    # compared among themselves, not with the wall above them.
    g = np.where(ok, (band * 4 + np.clip(sector, 0, 3)) * 2 + ok_d.astype(int), -1)
    return g.reshape(h, w).astype(np.int_)


def _normalized_box(
    v: NDArray[np.float64], mask: NDArray[np.bool_], size: int
) -> NDArray[np.float64]:
    """Mean of ``v`` over the ``mask`` pixels of each size x size neighbourhood."""
    if size <= 1:
        return v
    num = ndimage.uniform_filter(np.where(mask, v, 0.0), size)
    den = ndimage.uniform_filter(mask.astype(np.float64), size)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 1e-6, num / den, v)


def _normalized_blur(
    v: NDArray[np.float64], mask: NDArray[np.bool_], sigma: float
) -> NDArray[np.float64]:
    """Gaussian blur of ``v`` that ignores pixels outside ``mask`` (normalised convolution)."""
    w = mask.astype(np.float64)
    num = ndimage.gaussian_filter(np.where(mask, v, 0.0), sigma, mode="nearest")
    den = ndimage.gaussian_filter(w, sigma, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    fill = float(np.median(v[mask])) if np.any(mask) else 1.0
    return np.where(den > 1e-3, out, fill)


def _resize_rgb(rgb: NDArray[np.uint8], w: int, h: int) -> NDArray[np.uint8]:
    from PIL import Image

    if rgb.shape[1] == w and rgb.shape[0] == h:
        return rgb
    return np.asarray(Image.fromarray(rgb).resize((w, h), Image.Resampling.BOX))


def _resize_depth(depth: NDArray[np.floating], w: int, h: int) -> NDArray[np.float64]:
    """Nearest-neighbour sampling of a depth map to (h, w): depth must not be blended."""
    H, W = depth.shape
    vs = np.minimum(((np.arange(h) + 0.5) * H / h).astype(int), H - 1)
    us = np.minimum(((np.arange(w) + 0.5) * W / w).astype(int), W - 1)
    return np.asarray(depth, dtype=np.float64)[np.ix_(vs, us)]


# -- the analysis -----------------------------------------------------------------------------
@dataclass
class _Analysis:
    """Per-pixel maps at the working resolution (h, w)."""

    lab: NDArray[np.float64]  # (h, w, 3), light-corrected
    assess: NDArray[np.bool_]  # (h, w): pixels that can be judged (exposed, not glare)
    cues: dict[str, NDArray[np.float64]]  # cue -> excess z (>= 0) map
    points_S: NDArray[np.float64] | None = None  # (h, w, 3), NaN where no depth
    depth: NDArray[np.float64] | None = None  # (h, w)
    circle: CulvertCircle | None = None
    offset_m: NDArray[np.float64] | None = None  # (h, w) radial offset from the wall
    weight: NDArray[np.float64] | None = None  # (h, w) score weight (range), None = 1
    range_m: NDArray[np.float64] | None = None  # (h, w) measured or modelled range
    model: WallModel | None = None
    background_lab: tuple[float, float, float] | None = None  # median L, a, b of ``assess``
    meta: dict[str, Any] = field(default_factory=dict)


def _appearance(
    rgb_w: NDArray[np.uint8],
    depth_w: NDArray[np.float64] | None,
    groups: NDArray[np.int_] | None,
    cfg: OfflineConfig,
    meta: dict[str, Any],
    model: WallModel | None = None,
    range_m: NDArray[np.float64] | None = None,
    rgb_fine: NDArray[np.uint8] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], dict[str, NDArray[np.float64]]]:
    """Appearance cues of one frame at the working resolution (h, w): the light-corrected
    CIELAB image (h, w, 3), the mask of pixels that can be judged, and each cue's
    excess z (h, w) over ``z_threshold``. Stages: exposure
    mask, light falloff, outside light, range cut, colour and lightness, structure (texture,
    thin lines, edges), excess over the threshold."""
    lin = srgb_to_linear(rgb_w / 255.0)
    Y = lin @ _M_RGB_XYZ[1]
    assess = _exposed(lin, Y, depth_w is not None, cfg)
    gain = _light_gain(Y, assess, depth_w, range_m, cfg, meta)
    lab = linear_to_lab(np.clip(lin * gain[..., None], 0.0, 4.0))
    if depth_w is not None and range_m is not None:
        assess = assess & ~_outside_light(Y * gain, assess, depth_w, range_m, model, cfg, meta)
    if np.count_nonzero(assess) < 64:
        zero = np.zeros_like(Y)
        return lab, assess, {k: zero for k in APPEARANCE_CUES}
    assess = _within_range(assess, depth_w, range_m, cfg)
    gidx = GroupIndex(groups, assess) if groups is not None else None
    zL, z_col = _colour_lightness_z(lab, assess, gidx, cfg)
    inner = _structure_mask(assess, depth_w, model, cfg)
    gidx_in = GroupIndex(groups, inner) if groups is not None else None
    z_tex, z_line, z_edge = _structure_z(
        lab[..., 0], assess, inner, gidx_in, gain, rgb_fine, model, cfg
    )
    # Colour and lightness of a pixel a few counts above black are quantisation and noise
    # (the dark far end); trust them in proportion to the raw signal.
    L_raw = 116.0 * np.cbrt(np.clip(Y, 0.008856, None)) - 16.0
    trust = np.clip((L_raw - cfg.min_signal_L) / cfg.min_signal_L, 0.0, 1.0)
    trust_n = ndimage.uniform_filter(trust, 5)  # structure cues look at a neighbourhood
    bright_ok = assess
    if model is not None and depth_w is not None:
        # Glints of the lamps on rippled water are bright by nature; colour still counts.
        bright_ok = assess & ~((model.surface == 2) & ~np.isfinite(depth_w))
    maps = {
        "colour": (z_col * trust, assess, False),
        "bright": (zL * trust, bright_ok, False),
        "dark": (-zL * trust, assess, False),
        "texture": (z_tex * trust_n, inner, True),
        "lines": (z_line * trust_n, inner, True),
        "edges": (z_edge * trust_n, inner, True),
    }
    cues = {k: _excess(*maps[k], cfg.z_threshold) for k in cfg.appearance_cues}
    return lab, assess, cues


def _exposed(
    lin: NDArray[np.float64], Y: NDArray[np.float64], has_depth: bool, cfg: OfflineConfig
) -> NDArray[np.bool_]:
    """Pixels exposed well enough to judge: above the dark floor, not glare."""
    floor = cfg.dark_floor
    if not has_depth:
        floor = max(floor, cfg.dark_relative * float(np.median(Y)))
    return (floor < Y) & ~np.all(lin > srgb_to_linear(np.array(cfg.saturated)), axis=-1)


def _light_gain(
    Y: NDArray[np.float64],
    assess: NDArray[np.bool_],
    depth_w: NDArray[np.float64] | None,
    range_m: NDArray[np.float64] | None,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> NDArray[np.float64]:
    """The gain (h, w) that undoes the light: the falloff with range where depth is given,
    else a smooth illumination field (light cone, vignetting)."""
    if depth_w is None:
        h, w = Y.shape
        field_ = _normalized_blur(Y, assess, sigma=max(w, h) / 6.0)
        gain = (
            float(np.median(Y[assess])) / np.maximum(field_, 1e-4)
            if np.any(assess)
            else np.ones_like(Y)
        )
        return np.clip(gain, 0.25, 8.0)
    lo, hi = cfg.depth_range_m
    ok = assess & np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
    if np.count_nonzero(ok) <= 64:
        meta["falloff_exponent"] = None
        return np.ones_like(Y)
    # Light falloff: Y ~ d^-k (inverse square for a point source, flatter for a flood lit
    # wall seen obliquely). Fit k robustly, then undo it.
    ld, ly = np.log(depth_w[ok]), np.log(Y[ok])
    step = max(1, len(ld) // 5000)  # a fixed stride: deterministic and fast
    ld, ly = ld[::step], ly[::step]
    k = 2.0
    for _ in range(3):
        res = ly + k * ld
        c = np.median(res)
        keep = np.abs(res - c) < 3 * 1.4826 * np.median(np.abs(res - c)) + 1e-9
        A = np.stack([ld[keep], np.ones(int(keep.sum()))], -1)
        sol = np.linalg.lstsq(A, ly[keep], rcond=None)[0]
        k = float(np.clip(-sol[0], 0.0, 3.0))
    d_ref = float(np.median(depth_w[ok]))
    g = np.where(ok, (np.where(ok, depth_w, d_ref) / d_ref) ** k, np.nan)
    if range_m is not None:
        # Where stereo has holes the modelled surface gives the range (capped, so the noise
        # of the dark far end is not blown up without bound).
        r = np.clip(range_m, lo, cfg.appearance_max_depth_m or hi)
        g = np.where(np.isfinite(g), g, (r / d_ref) ** k)
    meta["falloff_exponent"] = round(k, 3)
    return np.where(np.isfinite(g), g, float(np.nanmedian(g)))


def _outside_light(
    Yc: NDArray[np.float64],
    assess: NDArray[np.bool_],
    depth_w: NDArray[np.float64],
    range_m: NDArray[np.float64],
    model: WallModel | None,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> NDArray[np.bool_]:
    """Pixels lit by what is not our wall: unranged and far brighter (``Yc``, light-corrected
    luminance) than the lamps could make them at their modelled range (daylight through a
    portal, its reflection in the water), and water that mirrors what is far away."""
    ranged_ = _ranged(depth_w, cfg)
    ref_ok = assess & ranged_
    if np.count_nonzero(ref_ok) <= 64:
        return np.zeros_like(assess)
    ref = float(np.median(Yc[ref_ok]))
    outside = ~ranged_ & (Yc > cfg.outside_light_factor * ref)
    # Rippled water breaks the reflection into glints: judge the neighbourhood.
    outside |= ndimage.uniform_filter(outside.astype(np.float64), 9) > 0.15
    outside = ndimage.binary_dilation(outside, iterations=2) & ~ranged_
    if model is not None and cfg.close_range_m is not None:
        # Water shows what it mirrors: the far end, a portal's daylight. Judge it only where
        # what it mirrors is near.
        with np.errstate(invalid="ignore"):
            far = range_m > cfg.close_range_m
            if model.mirror_range_m is not None:
                far |= np.nan_to_num(model.mirror_range_m, nan=0.0) > cfg.close_range_m
            outside |= (model.surface == 2) & ~ranged_ & far
    meta["outside_light_fraction"] = round(float(outside.mean()), 4)
    return np.asarray(outside, dtype=bool)


def _within_range(
    assess: NDArray[np.bool_],
    depth_w: NDArray[np.float64] | None,
    range_m: NDArray[np.float64] | None,
    cfg: OfflineConfig,
) -> NDArray[np.bool_]:
    """Beyond ``appearance_max_depth_m`` the next waypoint sees the wall closer and better."""
    if depth_w is None or cfg.appearance_max_depth_m is None:
        return assess
    with np.errstate(invalid="ignore"):
        out = assess & ~(depth_w > cfg.appearance_max_depth_m)
        if range_m is not None:
            out &= ~(range_m > cfg.appearance_max_depth_m) & np.isfinite(range_m)
    return np.asarray(out, dtype=bool)


def _colour_lightness_z(
    lab: NDArray[np.float64], assess: NDArray[np.bool_], gidx: GroupIndex | None, cfg: OfflineConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Robust z of lightness (signed) and chroma (magnitude) of patches, per group."""
    # Colour and lightness of patches, not of pixels: a 5 x 5 mean over the assessable pixels
    # lifts a faint stain out of the sensor noise (and the fine corrugation stripes).
    k = cfg.patch_px
    lab_p = np.stack([_normalized_box(lab[..., c], assess, k) for c in range(3)], -1)
    # Standard error of each patch mean from the patch's own spread: the far, dark wall is
    # all sensor noise once the light's falloff is undone, and must not pass for a stain.
    n_eff = float(k * k)
    se = [
        np.sqrt(
            np.maximum(_normalized_box(lab[..., c] ** 2, assess, k) - lab_p[..., c] ** 2, 0.0)
            / n_eff
        )
        for c in range(3)
    ]
    zL = grouped_robust_z(lab_p[..., 0], assess, gidx, se[0])
    za = grouped_robust_z(lab_p[..., 1], assess, gidx, se[1])
    zb = grouped_robust_z(lab_p[..., 2], assess, gidx, se[2])
    return zL, np.hypot(za, zb)


def _structure_mask(
    assess: NDArray[np.bool_],
    depth_w: NDArray[np.float64] | None,
    model: WallModel | None,
    cfg: OfflineConfig,
) -> NDArray[np.bool_]:
    """Where neighbourhood cues (texture, lines, edges) may be judged: all of the 7 x 7
    neighbourhood assessable, not across the line where ranged wall meets what stereo cannot
    range, and not on the wet band along the water line (the edge of the water is no crack)."""
    win = np.ones((7, 7), dtype=bool)
    inner = ndimage.binary_erosion(assess, structure=win, border_value=1)
    if depth_w is not None:
        ranged = _ranged(depth_w, cfg)
        inner &= ndimage.binary_erosion(
            ranged, structure=win, border_value=1
        ) | ndimage.binary_erosion(~ranged, structure=win, border_value=1)
    if model is not None and model.water_z_m is not None and cfg.waterline_band_m > 0:
        band = np.abs(np.nan_to_num(model.waterline_m, nan=np.inf)) < cfg.waterline_band_m
        inner &= ~ndimage.binary_dilation(band, iterations=2)
    return np.asarray(inner, dtype=bool)


def _structure_z(
    L: NDArray[np.float64],
    assess: NDArray[np.bool_],
    inner: NDArray[np.bool_],
    gidx_in: GroupIndex | None,
    gain: NDArray[np.float64],
    rgb_fine: NDArray[np.uint8] | None,
    model: WallModel | None,
    cfg: OfflineConfig,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Robust z (h, w) of texture (local spread of lightness), thin dark lines (black-hat)
    and edge density, with straight and repeated structure taken off."""
    _h, _w = L.shape
    Lf = np.where(assess, L, float(np.median(L[assess])))
    m1 = ndimage.uniform_filter(Lf, 5)
    m2 = ndimage.uniform_filter(Lf * Lf, 5)
    tex = np.sqrt(np.maximum(m2 - m1 * m1, 0.0))
    gx, gy = ndimage.sobel(Lf, 1), ndimage.sobel(Lf, 0)
    grad = np.hypot(gx, gy)
    g_med = float(np.median(grad[inner])) if np.any(inner) else 0.0
    g_mad = float(np.median(np.abs(grad[inner] - g_med))) if np.any(inner) else 1.0
    strong = grad > g_med + 4.0 * 1.4826 * g_mad
    edge_density = ndimage.uniform_filter(strong.astype(np.float64), 7)
    blackhat = _black_hat(Lf, L, assess, gain, rgb_fine)
    if cfg.straight_suppression > 0 and model is not None:
        # Straight, long structure (block joints, seams, the water line, corrugation ridges)
        # has gradients of one orientation over a neighbourhood; cracks meander and spalls
        # break up. Weigh the structure cues by how little orientation coherence there is.
        # Only in a modelled culvert (depth and a wall fit): a photo of anything else has no
        # joints to expect, and its cracks may well run straight.
        keep = 1.0 - cfg.straight_suppression * np.clip(_coherence(gx, gy), 0.0, 1.0)
        tex, blackhat, edge_density = tex * keep, blackhat * keep, edge_density * keep
    # Judged as a density over a neighbourhood: a network of fine cracks darkens many pixels
    # a little (in the noise one by one), which a local mean lifts out of the noise.
    if cfg.line_window_px > 1:
        blackhat = _normalized_box(blackhat, inner, cfg.line_window_px)
    z_line = grouped_robust_z(blackhat, inner, gidx_in)
    z_tex = grouped_robust_z(tex, inner, gidx_in)
    z_edge = grouped_robust_z(edge_density, inner, gidx_in)
    if model is not None and cfg.suppress_repeats:
        z_line = z_line - repeated_structure(z_line, model, inner)
        z_tex = z_tex - repeated_structure(z_tex, model, inner)
        if "edges" in cfg.appearance_cues:
            z_edge = z_edge - repeated_structure(z_edge, model, inner)
    return z_tex, z_line, z_edge


def _black_hat(
    Lf: NDArray[np.float64],
    L: NDArray[np.float64],
    assess: NDArray[np.bool_],
    gain: NDArray[np.float64],
    rgb_fine: NDArray[np.uint8] | None,
) -> NDArray[np.float64]:
    """Thin dark lines (cracks, open joints): the closing minus the image (h, w)."""
    h, w = Lf.shape
    if rgb_fine is None or rgb_fine.shape[:2] != (2 * h, 2 * w):
        return np.asarray(ndimage.grey_closing(Lf, size=(7, 7)) - Lf)
    # Hairline cracks are a pixel wide at full resolution and vanish when averaged down:
    # find thin dark lines at twice the working resolution, then pool their strength.
    Y2 = srgb_to_linear(rgb_fine / 255.0) @ _M_RGB_XYZ[1]
    Y2 = Y2 * np.repeat(np.repeat(gain, 2, 0), 2, 1)
    f2 = np.where(Y2 > 0.008856, np.cbrt(np.clip(Y2, 0.0, 4.0)), 7.787 * Y2 + 16.0 / 116.0)
    L2 = 116.0 * f2 - 16.0
    L2 = np.where(np.repeat(np.repeat(assess, 2, 0), 2, 1), L2, float(np.median(L[assess])))
    bh2 = ndimage.grey_closing(L2, size=(7, 7)) - L2
    return np.asarray(bh2.reshape(h, 2, w, 2).mean(axis=(1, 3)))


def _coherence(gx: NDArray[np.float64], gy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Orientation coherence of the gradients (structure tensor, sigma 2 px): 1 straight."""
    jxx = ndimage.gaussian_filter(gx * gx, 2.0)
    jyy = ndimage.gaussian_filter(gy * gy, 2.0)
    jxy = ndimage.gaussian_filter(gx * gy, 2.0)
    return np.asarray(np.sqrt((jxx - jyy) ** 2 + 4 * jxy**2) / (jxx + jyy + 1e-9))


def _excess(
    z: NDArray[np.float64], where: NDArray[np.bool_], smooth: bool, z_threshold: float
) -> NDArray[np.float64]:
    """z above the threshold (>= 0), where it may be judged; neighbourhood cues are smoothed
    first (a lone noisy pixel is no anomaly)."""
    zs = ndimage.uniform_filter(z, 3) if smooth else z
    return np.where(where, np.clip(zs - z_threshold, 0.0, 20.0), 0.0)


def _geometry(
    depth_w: NDArray[np.float64],
    camera_w: PinholeCamera,
    T_S_C1: NDArray[np.float64],
    circle: CulvertCircle | None,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> tuple[
    NDArray[np.float64],
    CulvertCircle | None,
    NDArray[np.float64] | None,
    dict[str, NDArray[np.float64]],
]:
    h, w = depth_w.shape
    lo, hi = cfg.depth_range_m
    ok = np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
    uv = camera_w.pixel_grid(1).reshape(-1, 2)
    d = np.where(ok, depth_w, np.nan).reshape(-1)
    pts_S = np.full((h * w, 3), np.nan)
    okf = ok.reshape(-1)
    if np.any(okf):
        pts_S[okf] = apply_transform(T_S_C1, camera_w.backproject(uv[okf], d[okf]))
    pts_S = pts_S.reshape(h, w, 3)
    empty: dict[str, NDArray[np.float64]] = {}
    if circle is None:
        near = ok & (depth_w <= cfg.geometry_max_depth_m)
        cand = pts_S[near]
        if len(cand) >= 50:
            rng = np.random.default_rng(cfg.seed)
            if len(cand) > cfg.fit_points:
                cand = cand[rng.choice(len(cand), cfg.fit_points, replace=False)]
            try:
                fit = fit_culvert(
                    cand, rng=rng, iterations=cfg.fit_iterations, max_scoring_points=len(cand)
                )
                circle = fit.circle
                meta["culvert_fit"] = {
                    "radius_m": round(fit.radius_m, 4),
                    "rms_m": round(fit.rms_m, 4),
                    "arc_deg": round(fit.arc_deg, 1),
                    "inliers": fit.n_inliers,
                }
                rms = fit.rms_m
            except CulvertFitError as exc:
                meta["culvert_fit"] = {"error": str(exc)}
                return pts_S, None, None, empty
        else:
            meta["culvert_fit"] = {
                "error": f"only {len(cand)} depth points within {cfg.geometry_max_depth_m} m"
            }
            return pts_S, None, None, empty
    else:
        rms = 0.0
        meta["culvert_fit"] = {"given": True, "radius_m": circle.radius_m}
    offset = np.full((h, w), np.nan)
    good = ok & (depth_w <= cfg.geometry_max_depth_m)
    if np.any(good):
        offset[good] = radial_offset(pts_S[good], circle)
    # Residuals of patches, not pixels: stereo noise (growing as z^2) averages down over a
    # patch while a step, a hole or a bulge does not.
    k = cfg.patch_px
    off_p = _normalized_box(np.nan_to_num(offset), good, k) if k > 1 else np.nan_to_num(offset)
    n_eff = float(k * k)
    tol = np.maximum(
        np.maximum(
            cfg.wall_residual_base_m, cfg.wall_residual_k_per_m * depth_w**2 / np.sqrt(n_eff)
        ),
        cfg.wall_residual_rms_factor * rms,
    )
    with np.errstate(invalid="ignore"):
        behind = np.where(good, np.clip((off_p - tol) / tol, 0.0, 20.0), 0.0)
        inside = np.where(good, np.clip((-off_p - tol) / tol, 0.0, 20.0), 0.0)
    # Each excess is in units of the tolerance, comparable to the appearance z excesses.
    behind = np.nan_to_num(behind) * 4.0
    inside = np.nan_to_num(inside) * 4.0
    return pts_S, circle, offset, {"behind_wall": behind, "protrudes": inside}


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


def _ranged(depth_w: NDArray[np.float64], cfg: OfflineConfig) -> NDArray[np.bool_]:
    lo, hi = cfg.depth_range_m
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)


def _model(
    depth_w: NDArray[np.float64],
    pts_S: NDArray[np.float64],
    cam_w: PinholeCamera,
    T: NDArray[np.float64],
    circle: CulvertCircle,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> tuple[WallModel, NDArray[np.float64]]:
    """The modelled culvert (wall, water) and each pixel's range: measured where stereo
    ranged it, modelled where it did not."""
    ranged = _ranged(depth_w, cfg)
    near = ranged & (depth_w <= cfg.geometry_max_depth_m)
    water_z = estimate_water_z(pts_S[near], circle)
    model = wall_model(cam_w, T, circle, water_z)
    meta["water_z_m"] = None if water_z is None else round(water_z, 3)
    range_m = np.where(ranged, depth_w, model.range_m)
    return model, range_m


def _box_iou_or_near(a: NDArray[np.float64], b: NDArray[np.float64], gap: float) -> bool:
    return bool(
        a[0] - gap <= b[2] and b[0] - gap <= a[2] and a[1] - gap <= b[3] and b[1] - gap <= a[3]
    )


def _components(an: _Analysis, cfg: OfflineConfig) -> list[Anomaly]:
    names = list(an.cues)
    stack = np.stack([an.cues[n] for n in names], 0)  # (C, h, w)
    total = stack.max(axis=0)
    h, w = total.shape
    # Smooth before thresholding: scattered specks (noise, aliasing of fine texture) fall
    # below the floor, coherent regions stay, and a crack broken into dashes stays one.
    smooth = ndimage.gaussian_filter(total, cfg.smooth_px)
    mask = ndimage.binary_fill_holes(smooth > cfg.score_floor)
    labels, n = ndimage.label(mask)
    if n == 0:
        return []
    min_px = max(4, int(cfg.min_area_fraction * h * w))
    objs = ndimage.find_objects(labels)
    # Regions: [x0, y0, x1, y1] in working pixels, the component pixels, per-cue sums.
    regions: list[dict[str, Any]] = []
    idx = np.arange(1, n + 1)
    areas = ndimage.sum_labels(np.ones_like(total), labels, idx)
    wstack = stack if an.weight is None else stack * an.weight[None]
    cue_sums = np.stack([ndimage.sum_labels(wstack[c], labels, idx) for c in range(len(names))], -1)
    for i, sl in enumerate(objs):
        if sl is None or areas[i] < min_px:
            continue
        regions.append(
            {
                "box": np.array(
                    [sl[1].start, sl[0].start, sl[1].stop, sl[0].stop], dtype=np.float64
                ),
                "labels": [i + 1],
                "cues": cue_sums[i].copy(),
                "area": float(areas[i]),
            }
        )
    # Merge regions that touch or nearly touch (a crack broken into pieces is one crack).
    gap = cfg.merge_gap_fraction * max(w, h)
    merged = True
    while merged and len(regions) > 1:
        merged = False
        for i in range(len(regions)):
            for j in range(i + 1, len(regions)):
                a, b = regions[i], regions[j]
                union = np.concatenate(
                    [np.minimum(a["box"][:2], b["box"][:2]), np.maximum(a["box"][2:], b["box"][2:])]
                )
                u_area = (union[2] - union[0]) * (union[3] - union[1]) / (w * h)
                if (
                    _box_iou_or_near(a["box"], b["box"], gap)
                    and u_area <= cfg.max_merged_area_fraction
                ):
                    a["box"] = union
                    a["labels"] += b["labels"]
                    a["cues"] = a["cues"] + b["cues"]
                    a["area"] += b["area"]
                    del regions[j]
                    merged = True
                    break
            if merged:
                break
    # Score: summed excess z over the region per 1000 pixels of the frame (size and strength).
    for r in regions:
        r["score"] = float(r["cues"].sum() / (h * w) * 1000.0)
    regions.sort(key=lambda r: -r["score"])
    # The learned stage knows culvert frames only (depth, pose and a wall fit): a plain photo
    # is judged by the hand-set score.
    learned = an.model is not None and cfg.learned
    floor = cfg.candidate_min_score if learned else cfg.min_score
    regions = [r for r in regions if r["score"] >= floor]
    keep = cfg.max_candidates if learned else cfg.max_rois
    regions = _one_per_ring(regions, labels, names, an)[:keep]
    out = []
    for r in regions:
        comp = np.isin(labels, r["labels"])
        arc_deg = _arc_deg(an, comp)
        if arc_deg is not None and arc_deg > cfg.ring_arc_deg:
            comp = _ring_piece(an, comp, total, cfg.ring_piece_deg)
            ys, xs = np.nonzero(comp)
            r = {**r, "box": np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)}
        pad_x, pad_y = cfg.pad_fraction * w, cfg.pad_fraction * h
        x0, y0, x1, y1 = r["box"]
        box = (
            float(np.clip((x0 - pad_x) / w, 0, 1)),
            float(np.clip((y0 - pad_y) / h, 0, 1)),
            float(np.clip((x1 + pad_x) / w, 0, 1)),
            float(np.clip((y1 + pad_y) / h, 0, 1)),
        )
        cues = {names[c]: float(r["cues"][c]) for c in range(len(names)) if r["cues"][c] > 0}
        meas = _measure(an, comp, box, cues)
        meas.update(_region_stats(an, comp, r, h * w, total))
        if arc_deg is not None:
            meas["arc_deg"] = round(arc_deg, 1)
        patch = _wall_patch(an, comp)
        if patch is not None:
            meas["patch"] = [round(patch.x_min, 3), round(patch.x_max, 3),
                             round(patch.a_start, 4), round(patch.a_end, 4)]  # fmt: skip
        out.append(
            Anomaly(
                box=box,
                score=r["score"],
                cues=cues,
                rationale=_rationale(meas, cues),
                measurements=meas,
            )
        )
    return out


def _wall_patch(an: _Analysis, comp: NDArray[np.bool_]) -> WallPatch | None:
    """The patch of wall (culvert frame S, unrolled) a region shows, from the modelled
    surface of its pixels (ranged or not): x from the 5th to the 95th percentile, the arc
    that covers their wall angles; pixels on the water count as the invert (6 o'clock).
    What the cross-view match compares between two waypoints."""
    if an.model is None:
        return None
    x = an.model.x_m[comp]
    ang = np.where(an.model.surface[comp] == 2, np.pi, an.model.angle_rad[comp])
    ok = np.isfinite(x) & np.isfinite(ang)
    if np.count_nonzero(ok) < 3:
        return None
    x, ang = x[ok], ang[ok]
    lo, hi = np.percentile(x, [5.0, 95.0])
    arc = WallPatch.covering(x, ang)
    return WallPatch(float(lo), float(hi), arc.a_start, arc.a_end)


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


def _arc_deg(an: _Analysis, comp: NDArray[np.bool_]) -> float | None:
    """How far round the wall a region runs (degrees, 5th to 95th percentile of its pixels'
    modelled wall angles about their circular mean); None off the wall or without a model."""
    if an.model is None:
        return None
    ang = an.model.angle_rad[comp]
    ang = ang[np.isfinite(ang)]
    if ang.size < 5:
        return None
    ref = float(np.angle(np.mean(np.exp(1j * ang))))
    rel = np.angle(np.exp(1j * (ang - ref)))
    return float(np.degrees(np.percentile(rel, 95) - np.percentile(rel, 5)))


def _ring_piece(
    an: _Analysis, comp: NDArray[np.bool_], total: NDArray[np.float64], piece_deg: float
) -> NDArray[np.bool_]:
    """The part (h, w) of a region that runs round the culvert (a ring joint, an offset) lying
    in one ``piece_deg`` sector of wall: of the sectors holding at least half the most anomaly
    any sector holds, the one whose box edge lies on the wall nearest the ring's own x (the
    modelled x along the box's boundary spreads least), not cut by the frame's edge. Why:
    the box around a whole ring is mostly nearer wall (its corners) and far interior, so the
    ROI placed from its boundary lands in front of the joint; the box of a piece where the
    ring runs square to the image has the ring along its edges."""
    assert an.model is not None
    ang = np.where(comp, an.model.angle_rad, np.nan)
    ok = comp & np.isfinite(ang)
    a, m = ang[ok], total[ok]
    half = np.radians(piece_deg) / 2.0
    centres = np.radians(np.arange(0.0, 360.0, piece_deg / 4.0))
    mass = np.array(
        [float(m[np.abs(np.angle(np.exp(1j * (a - c)))) <= half].sum()) for c in centres]
    )
    x_ring = float(np.nanmedian(an.model.x_m[ok])) if np.any(ok) else 0.0
    best, best_spread = comp, np.inf
    for c, mc in zip(centres, mass, strict=True):
        if mc < 0.5 * mass.max() or mc <= 0:
            continue
        with np.errstate(invalid="ignore"):
            piece = ok & (np.abs(np.angle(np.exp(1j * (ang - c)))) <= half)
        if np.count_nonzero(piece) < 4:
            continue
        ys, xs = np.nonzero(piece)
        y0, y1, x0, x1 = ys.min(), ys.max(), xs.min(), xs.max()
        edge = np.concatenate(
            [
                an.model.x_m[y0, x0 : x1 + 1],
                an.model.x_m[y1, x0 : x1 + 1],
                an.model.x_m[y0 : y1 + 1, x0],
                an.model.x_m[y0 : y1 + 1, x1],
            ]
        )
        edge = edge[np.isfinite(edge)]
        if edge.size == 0:
            continue
        spread = float(np.percentile(np.abs(edge - x_ring), 90))
        h, w = comp.shape
        if y0 == 0 or x0 == 0 or y1 == h - 1 or x1 == w - 1:
            spread += 1.0  # cut by the frame's edge: the ring runs on out of view
        if spread < best_spread:
            best, best_spread = piece, spread
    return np.asarray(best, dtype=bool)


def _one_per_ring(
    regions: list[dict[str, Any]],
    labels: NDArray[np.int_],
    names: list[str],
    an: _Analysis,
    ring_dx_m: float = 0.2,
) -> list[dict[str, Any]]:
    """Keep one region per ring of geometric anomaly: a joint offset or an open joint runs
    round the culvert and shows as several pieces (left wall, right wall, crown), each of
    which would take a slot. Regions are best first; a mostly geometric region whose median
    x lies within ``ring_dx_m`` of a kept geometric region's is dropped."""
    if an.points_S is None or len(regions) < 2:
        return regions
    geo = [names.index(n) for n in ("behind_wall", "protrudes") if n in names]
    if not geo:
        return regions
    kept: list[dict[str, Any]] = []
    ring_x: list[float] = []
    for r in regions:
        share = float(r["cues"][geo].sum()) / max(float(r["cues"].sum()), 1e-9)
        if share < 0.5:
            kept.append(r)
            continue
        x = an.points_S[..., 0][np.isin(labels, r["labels"])]
        x = x[np.isfinite(x)]
        if x.size == 0:
            kept.append(r)
            continue
        xm = float(np.median(x))
        if any(abs(xm - q) < ring_dx_m for q in ring_x):
            continue
        ring_x.append(xm)
        kept.append(r)
    return kept


def _region_stats(
    an: _Analysis,
    comp: NDArray[np.bool_],
    region: dict[str, Any],
    n_px: int,
    total: NDArray[np.float64],
) -> dict[str, Any]:
    """What the learned stage reads about a region beyond its cues: size, fill, range, where
    it lies against the water line, how much of it stereo ranged."""
    area = float(np.count_nonzero(comp))
    x0, y0, x1, y1 = region["box"]
    h, w = comp.shape
    out: dict[str, Any] = {
        "n_px": n_px,
        "area_frac": round(area / n_px, 6),
        "fill": round(area / max((x1 - x0) * (y1 - y0), 1.0), 4),
        "radius_frac": round(
            float(np.hypot((x0 + x1) / 2 / w - 0.5, ((y0 + y1) / 2 / h - 0.5) * h / w)), 4
        ),
    }
    if an.range_m is not None:
        r = an.range_m[comp]
        r = r[np.isfinite(r)]
        out["range_m"] = round(float(np.median(r)), 3) if r.size else None
    if an.depth is not None:
        out["ranged_frac"] = round(float(np.mean(np.isfinite(an.depth[comp]))), 3)
    if an.model is not None:
        out["water_frac"] = round(float(np.mean(an.model.surface[comp] == 2)), 3)
        wl = an.model.waterline_m[comp]
        wl = wl[np.isfinite(wl)]
        out["waterline_m"] = round(float(np.median(wl)), 3) if wl.size else None
    out["peak_excess"] = round(float(total[comp].max()) if area else 0.0, 3)
    return out


#: What the learned stage reads about a region (perception/offline_learned.py), in order.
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
    if not cfg.learned:
        return None
    from culvert_vision.perception.offline_learned import load_model

    model = load_model("proposer")
    if model is not None and tuple(model.features) != REGION_FEATURES:
        return None  # a model of other features: the hand-set scores decide
    return model


def _select(anomalies: list[Anomaly], cfg: OfflineConfig, meta: dict[str, Any]) -> list[Anomaly]:
    """The learned stage: P(defect) for every candidate, those at ``min_probability`` or
    above, most probable first, ``max_rois`` at most. Without the model file: those scoring
    ``min_score`` or more, best first, ``max_rois`` at most."""
    model = _proposer_model(cfg)
    if model is None or not anomalies:
        # No model (or one of other features): the hand-set score decides.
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


def _where_in_frame(box: tuple[float, float, float, float]) -> str:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    row = "upper" if cy < 1 / 3 else ("lower" if cy > 2 / 3 else "middle")
    col = "left" if cx < 1 / 3 else ("right" if cx > 2 / 3 else "centre")
    if row == "middle" and col == "centre":
        return "in the centre of the frame"
    if row == "middle":
        return f"on the {col} of the frame"
    if col == "centre":
        return f"in the {row} centre of the frame"
    return f"in the {row} {col} of the frame"


def _measure(
    an: _Analysis,
    comp: NDArray[np.bool_],
    box: tuple[float, float, float, float],
    cues: dict[str, float],
) -> dict[str, Any]:
    meas: dict[str, Any] = {
        "box_frac": [round(box[2] - box[0], 3), round(box[3] - box[1], 3)],
        "where": _where_in_frame(box),
    }
    lab = an.lab
    sel = comp & an.assess
    if np.count_nonzero(sel) and an.background_lab is not None:
        # The frame's background: the median over every assessable pixel, taken once per
        # frame (a region is a small part of it).
        bg = an.background_lab
        L_bg = bg[0]
        meas["colour"] = colour_name(
            float(np.median(lab[..., 0][sel])) - L_bg,
            float(np.median(lab[..., 1][sel]) - bg[1]),
            float(np.median(lab[..., 2][sel]) - bg[2]),
        )
        meas["dL"] = round(float(np.median(lab[..., 0][sel])) - L_bg, 1)
    if an.points_S is not None:
        pts = an.points_S[comp]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) >= 5:
            x = pts[:, 0]
            along = float(np.percentile(x, 95) - np.percentile(x, 5))
            meas["x_m"] = round(float(np.median(x)), 2)
            if an.circle is not None:
                ang = wall_angle(pts, an.circle)
                # Circular spread around the median direction (wrap at the crown).
                ref = float(np.angle(np.mean(np.exp(1j * ang))))
                rel = np.angle(np.exp(1j * (ang - ref)))
                around = float(
                    (np.percentile(rel, 95) - np.percentile(rel, 5)) * an.circle.radius_m
                )
                clock = (ref % (2 * np.pi)) / (2 * np.pi) * 12.0
                meas["clock"] = round(12.0 if clock < 1e-6 else clock, 2)
                meas["clock_label"] = format_clock(meas["clock"])
                if an.offset_m is not None:
                    off = an.offset_m[comp]
                    off = off[np.isfinite(off)]
                    if off.size:
                        key = (
                            "behind_wall"
                            if cues.get("behind_wall", 0) >= cues.get("protrudes", 0)
                            else "protrudes"
                        )
                        meas["wall_offset_m"] = round(
                            float(
                                np.percentile(off, 90)
                                if key == "behind_wall"
                                else np.percentile(off, 10)
                            ),
                            3,
                        )
            else:
                yz = pts[:, 1:3]
                around = float(
                    np.linalg.norm(np.percentile(yz, 95, axis=0) - np.percentile(yz, 5, axis=0))
                )
            meas["size_m"] = [round(max(along, 0.01), 2), round(max(around, 0.01), 2)]
    return meas


_CUE_WORDS = {
    "texture": "rough, broken texture",
    "edges": "dense sharp edges",
    "lines": "thin dark lines (possible cracking)",
    "bright": "bright patch",
    "dark": "dark patch",
}


def _rationale(meas: dict[str, Any], cues: dict[str, float]) -> str:
    app = {k: v for k, v in cues.items() if k in _CUE_WORDS or k == "colour"}
    geo = {k: v for k, v in cues.items() if k in ("behind_wall", "protrudes")}
    parts: list[str] = []
    if geo and (not app or sum(geo.values()) >= 0.5 * sum(app.values())):
        off = meas.get("wall_offset_m")
        cm = f"{abs(off) * 100:.0f} cm " if off is not None else ""
        if geo.get("behind_wall", 0) >= geo.get("protrudes", 0):
            parts.append(
                f"surface {cm}behind the fitted wall (material missing: spalling, "
                "section loss or an open joint?)"
            )
        else:
            parts.append(
                f"surface {cm}proud of the fitted wall (debris, deformation or an offset joint?)"
            )
    if app:
        top = max(app, key=lambda k: app[k])
        colour = meas.get("colour")
        if top == "colour" and colour:
            word = "deposit" if colour.startswith("pale") else "staining"
            parts.append(f"{colour} {word}")
        elif top in ("bright", "dark") and colour:
            # The colour's own lightness word must not contradict the cue ("dark" for bright).
            clash = colour.startswith("dark") if top == "bright" else colour.startswith("pale")
            parts.append(
                f"{colour} patch" if colour not in ("grey",) and not clash else _CUE_WORDS[top]
            )
        else:
            desc = _CUE_WORDS.get(top, top)
            if colour and colour not in ("grey",):
                desc = f"{desc}, {colour}"
            parts.append(desc)
    what = "; ".join(parts) if parts else "region that differs from its surroundings"
    what = what[0].upper() + what[1:]
    if "size_m" in meas:
        a, b = meas["size_m"]
        where = (
            f"{a:.2f} m x {b:.2f} m (along x around)"
            if "clock" in meas
            else f"about {a:.2f} m x {b:.2f} m"
        )
        if "clock_label" in meas:
            where += f" at {meas['clock_label']}"
        if "x_m" in meas:
            where += f", x = {meas['x_m']:.1f} m"
        return f"{what}, {where}."
    fw, fh = meas["box_frac"]
    return f"{what} {meas['where']}, {fw:.0%} x {fh:.0%} of the frame."


# Logistic calibration of the score: P(the region covers a defect) = sigmoid(a + b log10 s),
# fitted on the ROIs of the simulated benchmark scenes (culvert-110 and two generated ones;
# TP rates 0.05 / 0.15 / 0.3 / 0.75 at scores 2 / 5 / 18 / 55).
_CONF_A, _CONF_B = -3.7, 2.6


def _confidence(score: float) -> float:
    """Calibrated confidence that a region of this score shows a defect (see above)."""
    t = _CONF_A + _CONF_B * float(np.log10(max(score, 1e-6)))
    return float(np.clip(1.0 / (1.0 + np.exp(-t)), 0.02, 0.98))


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

    #: The mission passes the previous waypoint's frame (``propose(frame, previous=...)``).
    uses_previous_frame = True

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
        from culvert_vision.perception.offline_learned import load_model

        m = load_model("assessor")
        return m if m is not None and tuple(m.features) == CLOSEUP_FEATURES else None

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
            for c in closeups:
                m = self.measure(c.rgb, frame.rgb if frame is not None else None)
                label, e, p, post = self._decide(m, hypothesis.confidence)
                key = p if p is not None else e
                if best is None or key > (best[3] if best[3] is not None else best[2]):
                    best = (m, label, e, p, post)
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
            },
        )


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
