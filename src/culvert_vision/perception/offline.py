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
depth places it on the wall, frame-relative words when not), a follow-up probability from its
score (they sum to 1 over the frame) and a confidence: the score's hit rate on the simulated
benchmark scenes (a logistic fit, see ``benchmarks/offline_proposer.py --calibration``).
Pure numpy/SciPy; no I/O; deterministic.
"""

from __future__ import annotations

import time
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
    merge_gap_fraction: float = Field(default=0.015, ge=0)  # boxes closer than this merge
    max_merged_area_fraction: float = Field(default=0.2, gt=0, le=1)  # unless they grow past
    pad_fraction: float = Field(default=0.01, ge=0)  # margin added around each box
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
    lin = srgb_to_linear(rgb_w / 255.0)
    Y = lin @ _M_RGB_XYZ[1]
    floor = cfg.dark_floor
    if depth_w is None:
        floor = max(floor, cfg.dark_relative * float(np.median(Y)))
    assess = (floor < Y) & ~np.all(lin > srgb_to_linear(np.array(cfg.saturated)), axis=-1)
    h, w = Y.shape
    gain: NDArray[np.float64]
    if depth_w is not None:
        lo, hi = cfg.depth_range_m
        ok = assess & np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
        if np.count_nonzero(ok) > 64:
            # Light falloff: Y ~ d^-k (inverse square for a point source, flatter for a flood
            # lit wall seen obliquely). Fit k robustly, then undo it.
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
                # Where stereo has holes the modelled surface gives the range (capped, so the
                # noise of the dark far end is not blown up without bound).
                r = np.clip(range_m, lo, cfg.appearance_max_depth_m or hi)
                g = np.where(np.isfinite(g), g, (r / d_ref) ** k)
            gain = np.where(np.isfinite(g), g, float(np.nanmedian(g)))
            meta["falloff_exponent"] = round(k, 3)
            # Pixels with no depth may be the dark far end of the culvert: only judge them if
            # they are exposed like the rest.
        else:
            gain = np.ones_like(Y)
            meta["falloff_exponent"] = None
    else:
        # No depth: divide out a smooth illumination field (light cone, vignetting).
        field_ = _normalized_blur(Y, assess, sigma=max(w, h) / 6.0)
        gain = (
            float(np.median(Y[assess])) / np.maximum(field_, 1e-4)
            if np.any(assess)
            else np.ones_like(Y)
        )
        gain = np.clip(gain, 0.25, 8.0)
    lin_c = np.clip(lin * gain[..., None], 0.0, 4.0)
    lab = linear_to_lab(lin_c)
    if depth_w is not None and range_m is not None:
        # Unranged pixels far brighter than the lamps could make them at their modelled
        # range are not our wall: daylight through a portal, its reflection in the water.
        lo, hi = cfg.depth_range_m
        with np.errstate(invalid="ignore"):
            ranged_ = np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
        Yc = Y * gain
        ref_ok = assess & ranged_
        if np.count_nonzero(ref_ok) > 64:
            ref = float(np.median(Yc[ref_ok]))
            outside = ~ranged_ & (Yc > cfg.outside_light_factor * ref)
            # Rippled water breaks the reflection into glints: judge the neighbourhood.
            outside |= ndimage.uniform_filter(outside.astype(np.float64), 9) > 0.15
            outside = ndimage.binary_dilation(outside, iterations=2) & ~ranged_
            if model is not None and cfg.close_range_m is not None:
                # Water shows what it mirrors: the far end, a portal's daylight. Judge it
                # only where what it mirrors is near.
                with np.errstate(invalid="ignore"):
                    far = range_m > cfg.close_range_m
                    if model.mirror_range_m is not None:
                        far |= np.nan_to_num(model.mirror_range_m, nan=0.0) > cfg.close_range_m
                    outside |= (model.surface == 2) & ~ranged_ & far
            meta["outside_light_fraction"] = round(float(outside.mean()), 4)
            assess = assess & ~outside
    if np.count_nonzero(assess) < 64:
        zero = np.zeros_like(Y)
        return (
            lab,
            assess,
            {k: zero for k in ("colour", "bright", "dark", "texture", "edges", "lines")},
        )
    if depth_w is not None and cfg.appearance_max_depth_m is not None:
        # Beyond this range the next waypoint sees the wall closer and better.
        with np.errstate(invalid="ignore"):
            assess = assess & ~(depth_w > cfg.appearance_max_depth_m)
            if range_m is not None:
                assess &= ~(range_m > cfg.appearance_max_depth_m) & np.isfinite(range_m)
    gidx = GroupIndex(groups, assess) if groups is not None else None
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
    L = lab[..., 0]
    zL = grouped_robust_z(lab_p[..., 0], assess, gidx, se[0])
    za = grouped_robust_z(lab_p[..., 1], assess, gidx, se[1])
    zb = grouped_robust_z(lab_p[..., 2], assess, gidx, se[2])
    z_col = np.hypot(za, zb)
    # Texture: local spread of lightness; edges: density of strong gradients; thin dark lines.
    # Each looks at a neighbourhood, so it is judged only where all of it can be: the edge of
    # the assessable area (far end, glare, range cut) is no edge of the wall.
    Lf = np.where(assess, L, float(np.median(L[assess])))
    win = np.ones((7, 7), dtype=bool)
    inner = ndimage.binary_erosion(assess, structure=win, border_value=1)
    if depth_w is not None:
        # Nor is the line where ranged wall meets what stereo cannot range (a water line).
        lo, hi = cfg.depth_range_m
        with np.errstate(invalid="ignore"):
            ranged = np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
        inner &= ndimage.binary_erosion(
            ranged, structure=win, border_value=1
        ) | ndimage.binary_erosion(~ranged, structure=win, border_value=1)
    if model is not None and model.water_z_m is not None and cfg.waterline_band_m > 0:
        band = np.abs(np.nan_to_num(model.waterline_m, nan=np.inf)) < cfg.waterline_band_m
        inner &= ~ndimage.binary_dilation(band, iterations=2)
    m1 = ndimage.uniform_filter(Lf, 5)
    m2 = ndimage.uniform_filter(Lf * Lf, 5)
    tex = np.sqrt(np.maximum(m2 - m1 * m1, 0.0))
    gx, gy = ndimage.sobel(Lf, 1), ndimage.sobel(Lf, 0)
    grad = np.hypot(gx, gy)
    g_med = float(np.median(grad[inner])) if np.any(inner) else 0.0
    g_mad = float(np.median(np.abs(grad[inner] - g_med))) if np.any(inner) else 1.0
    strong = grad > g_med + 4.0 * 1.4826 * g_mad
    edge_density = ndimage.uniform_filter(strong.astype(np.float64), 7)
    # Thin dark lines (cracks, open joints): black-hat, the closing minus the image.
    if rgb_fine is not None and rgb_fine.shape[:2] == (2 * h, 2 * w):
        # Hairline cracks are a pixel wide at full resolution and vanish when averaged down:
        # find thin dark lines at twice the working resolution, then pool their strength.
        Y2 = srgb_to_linear(rgb_fine / 255.0) @ _M_RGB_XYZ[1]
        Y2 = Y2 * np.repeat(np.repeat(gain, 2, 0), 2, 1)
        f2 = np.where(Y2 > 0.008856, np.cbrt(np.clip(Y2, 0.0, 4.0)), 7.787 * Y2 + 16.0 / 116.0)
        L2 = 116.0 * f2 - 16.0
        L2 = np.where(np.repeat(np.repeat(assess, 2, 0), 2, 1), L2, float(np.median(L[assess])))
        bh2 = ndimage.grey_closing(L2, size=(7, 7)) - L2
        blackhat = bh2.reshape(h, 2, w, 2).mean(axis=(1, 3))
    else:
        blackhat = ndimage.grey_closing(Lf, size=(7, 7)) - Lf
    if cfg.straight_suppression > 0 and model is not None:
        # Straight, long structure (block joints, seams, the water line, corrugation ridges)
        # has gradients of one orientation over a neighbourhood; cracks meander and spalls
        # break up. Weigh the structure cues by how little orientation coherence there is.
        # Only in a modelled culvert (depth and a wall fit): a photo of anything else has
        # no joints to expect, and its cracks may well run straight.
        sig = 2.0
        jxx = ndimage.gaussian_filter(gx * gx, sig)
        jyy = ndimage.gaussian_filter(gy * gy, sig)
        jxy = ndimage.gaussian_filter(gx * gy, sig)
        coh = np.sqrt((jxx - jyy) ** 2 + 4 * jxy**2) / (jxx + jyy + 1e-9)
        keep = 1.0 - cfg.straight_suppression * np.clip(coh, 0.0, 1.0)
        tex = tex * keep
        blackhat = blackhat * keep
        edge_density = edge_density * keep
    gidx_in = GroupIndex(groups, inner) if groups is not None else None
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

    def excess(
        z: NDArray[np.float64], where: NDArray[np.bool_], smooth: bool
    ) -> NDArray[np.float64]:
        zs = ndimage.uniform_filter(z, 3) if smooth else z  # a lone noisy pixel is no anomaly
        return np.where(where, np.clip(zs - cfg.z_threshold, 0.0, 20.0), 0.0)

    # Colour and lightness of a pixel a few counts above black are quantisation and noise
    # (the dark far end); trust them in proportion to the raw signal.
    L_raw = 116.0 * np.cbrt(np.clip(Y, 0.008856, None)) - 16.0
    trust = np.clip((L_raw - cfg.min_signal_L) / cfg.min_signal_L, 0.0, 1.0)
    z_col = z_col * trust
    zL = zL * trust
    trust_n = ndimage.uniform_filter(trust, 5)  # structure cues look at a neighbourhood
    z_tex, z_line, z_edge = z_tex * trust_n, z_line * trust_n, z_edge * trust_n
    bright_ok = assess
    if model is not None and depth_w is not None:
        # Glints of the lamps on rippled water are bright by nature; colour still counts.
        bright_ok = assess & ~((model.surface == 2) & ~np.isfinite(depth_w))
    maps = {
        "colour": (z_col, assess, False),
        "bright": (zL, bright_ok, False),
        "dark": (-zL, assess, False),
        "texture": (z_tex, inner, True),
        "lines": (z_line, inner, True),
        "edges": (z_edge, inner, True),
    }
    cues = {k: excess(*maps[k]) for k in cfg.appearance_cues}
    return lab, assess, cues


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
) -> tuple[list[Anomaly], dict[str, Any]]:
    """Find what looks off in one frame.

    ``rgb`` (H, W, 3) uint8; ``depth`` (H', W') float metres registered to it (any size with
    the same aspect; NaN where unknown) or None; ``camera`` the intrinsics of ``rgb`` (needed,
    with ``T_S_C1`` (4, 4), for the geometric cue and metric sizes). Returns the anomalies,
    best first, and a dict of what was measured about the frame (fit, falloff, timings).
    """
    cfg = config or OfflineConfig()
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
        raise ValueError(f"rgb must be a uint8 array (H, W, 3), got {img.dtype} {img.shape}")
    img = img[..., :3]
    H, W = img.shape[:2]
    meta: dict[str, Any] = {"image_size": [W, H]}
    w = min(cfg.work_width, W)
    h = max(8, round(H * w / W))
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
        meta=meta,
    )
    anomalies = _components(an, cfg)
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
    regions = [r for r in regions if r["score"] >= cfg.min_score]
    regions = _one_per_ring(regions, labels, names, an)[: cfg.max_rois]
    out = []
    for r in regions:
        comp = np.isin(labels, r["labels"])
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
    bg = an.assess & ~comp
    sel = comp & an.assess
    if np.count_nonzero(sel) and np.count_nonzero(bg):
        L_bg = float(np.median(lab[..., 0][bg]))
        meas["colour"] = colour_name(
            float(np.median(lab[..., 0][sel])) - L_bg,
            float(np.median(lab[..., 1][sel]) - np.median(lab[..., 1][bg])),
            float(np.median(lab[..., 2][sel]) - np.median(lab[..., 2][bg])),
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

    def propose(self, frame: Camera1Frame) -> ProposalResult:
        t0 = time.perf_counter()
        try:
            cam = frame.camera
            H, W = frame.rgb.shape[:2]
            if (cam.width, cam.height) != (W, H):
                cam = cam.scaled(W, H)
            anomalies, meta = analyse(
                frame.rgb, frame.depth, cam, frame.T_S_C1, circle=self.circle, config=self.config
            )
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
        total = sum(a.score for a in anomalies)
        rois = tuple(
            RoiProposal(
                box=a.box,
                rationale=a.rationale,
                follow_up_probability=a.score / total if total > 0 else 1.0 / len(anomalies),
                confidence=_confidence(a.score),
                label=None,
                warnings=(),
                extra={
                    "cues": {k: round(v, 2) for k, v in a.cues.items()},
                    "score": round(a.score, 3),
                    "measurements": a.measurements,
                },
            )
            for a in anomalies
        )
        if not rois:
            meta["note"] = f"nothing in the frame stands out above z = {self.config.z_threshold}"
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


class OfflineAssessor:
    """Assessment with no model: does the close-up show something where the planner framed
    the ROI (its centre)?

    Three contrasts are measured on each close-up, between its centre (the middle 40 %) and
    its surround (the outer 15 %), and, for colour, between the centre and the proposal
    frame's wall where that frame is given (a close-up filled by a stain has no surround):
    colour (CIELAB chroma difference, robust to the light's strength), lightness, and
    structure (the density of thin dark lines, black-hat, centre over surround). The
    evidence is the largest contrast in units of its threshold: >= ``confirm`` is
    Confirmed, >= ``partial`` Partially Confirmed, else Not Confirmed. A crude check, honest
    about being one: its description says it was made without a model and what it measured.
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
    ) -> None:
        self.colour_de = colour_de
        self.lightness_dl = lightness_dl
        self.lines_ratio = lines_ratio
        self.confirm = confirm
        self.partial = partial
        self.work_width = work_width

    def measure(
        self, closeup_rgb: NDArray[np.uint8], frame_rgb: NDArray[np.uint8] | None = None
    ) -> dict[str, float]:
        """The contrasts of one close-up (see the class docstring), each also as evidence."""
        lab = _lab_small(closeup_rgb, self.work_width)
        H, W = lab.shape[:2]
        ry = np.abs((np.arange(H)[:, None] + 0.5) / H - 0.5)
        rx = np.abs((np.arange(W)[None, :] + 0.5) / W - 0.5)
        centre = (ry < 0.2) & (rx < 0.2)
        ring = (ry > 0.35) | (rx > 0.35)
        c_lab = np.median(lab[centre], axis=0)
        r_lab = np.median(lab[ring], axis=0)
        d_ab = c_lab[1:] - r_lab[1:]
        if frame_rgb is not None:
            f_lab = _lab_small(frame_rgb, 320)
            ok = f_lab[..., 0] > 5  # exposed wall, not the dark far end
            if np.count_nonzero(ok) >= 16:
                d_frame = c_lab[1:] - np.median(f_lab[ok][:, 1:], axis=0)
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
            "chroma_a": round(float(d_ab[0]), 2),
            "chroma_b": round(float(d_ab[1]), 2),
        }
        out["evidence_colour"] = round(out["colour_de"] / self.colour_de, 3)
        out["evidence_lightness"] = round(abs(out["lightness_dl"]) / self.lightness_dl, 3)
        out["evidence_structure"] = round(out["lines_ratio"] / self.lines_ratio, 3)
        return out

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
            best: dict[str, float] | None = None
            best_e = -1.0
            for c in closeups:
                m = self.measure(c.rgb, frame.rgb if frame is not None else None)
                e = max(m["evidence_colour"], m["evidence_lightness"], m["evidence_structure"])
                if e > best_e:
                    best, best_e = m, e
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
        label: AssessmentLabel
        if best_e >= self.confirm:
            label = "Confirmed"
        elif best_e >= self.partial:
            label = "Partially Confirmed"
        else:
            label = "Not Confirmed"
        return AssessmentResult(
            backend=self.name,
            model=OFFLINE_MODEL,
            prompt=None,
            label=label,
            description=_assessment_text(best, best_e, label),
            latency_s=time.perf_counter() - t0,
            meta={
                "measurements": best,
                "evidence": round(best_e, 3),
                "hypothesis": hypothesis.rationale,
            },
        )


def _lab_small(rgb: NDArray[np.uint8], width: int) -> NDArray[np.float64]:
    img = np.ascontiguousarray(np.asarray(rgb)[..., :3])
    w = min(width, img.shape[1])
    h = max(8, round(img.shape[0] * w / img.shape[1]))
    return linear_to_lab(srgb_to_linear(_resize_rgb(img, w, h) / 255.0))


def _assessment_text(m: dict[str, float], evidence: float, label: str) -> str:
    parts = []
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
    if not parts:
        return (
            "Offline check (no model): the close-up's centre looks like its surround and the wall."
        )
    return f"Offline check (no model), {label.lower()}: " + "; ".join(parts) + "."
