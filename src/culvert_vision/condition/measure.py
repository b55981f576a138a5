"""Measurement of a defect from one calibrated close-up: the wall position of every pixel (a
:class:`WallMap`), the defect's outline (``segment``), and from them what an inspector measures
with a crack gauge and a tape: crack width (mm) and length, region area and extents along and
around the barrel, orientation, and where the close-up's resolution ends.

Every figure carries its uncertainty. A crack narrower than ``crack_min_width_px`` pixels is
reported as below resolution (``width_below_mm``: the width is less than that many pixels
at the crack's scale), with ``closer_view`` set, never with a made-up width. Pure numpy."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from culvert_vision.condition.config import MeasurementSpec
from culvert_vision.condition.crackmodel import CrackSegmenter, RidgeSegmenter
from culvert_vision.condition.segment import (
    linear_block_mean,
    region_feature,
    segment_region,
)
from culvert_vision.condition.wallmap import WallMap, wall_at, wall_map
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle

F64 = NDArray[np.float64]

#: How each kind's outline is found: "crack" (dark ridges) or a region feature.
OUTLINE_OF_KIND: dict[str, str] = {
    "cracking": "crack",
    "joint_separation": "joint",
    "joint_offset": "joint",
    "rust_staining": "redness",
    "corrosion_section_loss": "redness",
    "efflorescence": "bright",
    "spalling": "rough",
    "split_stone": "rough",
    "exposed_rebar": "rough",
    "abrasion": "rough",
    "seepage_wet_staining": "wet",
    "debris_invert": "dark",
}
#: Gaps a region's outline bridges (mm): wet stains run in streaks with dry wall between.
CLOSE_MM: dict[str, float] = {"wet": 40.0}
#: Features outlined at half the defect's full strength (deposits that thin out to the edge).
HALF_MAX: frozenset[str] = frozenset({"bright"})
#: Least difference between a region's two classes (feature units) for it to stand out.
MIN_SEPARATION: dict[str, float] = {
    "redness": 0.12,
    "bright": 0.18,
    "dark": 0.18,
    "wet": 0.08,
    "rough": 0.0,
}


@dataclass(frozen=True)
class Measurement:
    """What one close-up measures of a defect (lengths in mm, area in m^2, extents on the wall).

    ``width_mm`` is None when the crack is below resolution; then ``width_below_mm`` bounds it.
    ``truncated`` says the outline runs off the close-up (sizes are then lower bounds)."""

    outline: str  # "crack", a region feature, or "none"
    gsd_mm: float  # median ground sampling distance over the outline, mm per px
    found: bool
    width_mm: float | None = None
    width_unc_mm: float | None = None
    width_below_mm: float | None = None
    length_mm: float | None = None
    length_unc_mm: float | None = None
    spacing_mm: float | None = None
    area_m2: float | None = None
    area_unc_m2: float | None = None
    along_mm: float | None = None  # extent along the barrel
    around_mm: float | None = None  # extent around it (arc at the culvert radius)
    size_unc_mm: float | None = None
    across_mm: float | None = None  # the larger of along and around (a spall's "diameter")
    orientation: str | None = None  # longitudinal, circumferential, diagonal, multiple
    orientation_deg: float | None = None  # dominant direction, 0 along the barrel
    x_min_m: float | None = None
    x_max_m: float | None = None
    angle_start_rad: float | None = None
    angle_end_rad: float | None = None
    truncated: bool = False
    closer_view: bool = False
    closeup: str | None = None
    window: tuple[int, int, int, int] | None = None  # (u0, v0, u1, v1) of the close-up measured
    segmenter: str | None = None  # what found a crack: "ridge filter" or "crack model <file>"
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["notes"] = list(self.notes)
        d["window"] = None if self.window is None else list(self.window)
        return {k: (_round(v) if isinstance(v, float) else v) for k, v in d.items()}

    @property
    def width_text(self) -> str:
        if self.width_mm is not None:
            return f"{self.width_mm:.2g} ± {self.width_unc_mm or 0:.1g} mm"
        if self.width_below_mm is not None:
            return f"below resolution: < {self.width_below_mm:.2g} mm"
        return ""


def _round(v: float) -> float | None:
    return None if not math.isfinite(v) else float(f"{v:.6g}")


def orientation_class(angles_deg: F64, weights: F64) -> tuple[str, float]:
    """Dominant crack orientation from per-pixel directions on the wall (deg from the barrel
    axis, folded to 0-90) weighted by length: longitudinal (< 30 deg), circumferential
    (> 60 deg), diagonal between; ``multiple`` when no class holds 60 % of the length. Returns
    (class, length-weighted median direction)."""
    a = np.asarray(angles_deg, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if a.size == 0 or w.sum() <= 0:
        return "multiple", float("nan")
    shares = {
        "longitudinal": w[a < 30].sum(),
        "diagonal": w[(a >= 30) & (a <= 60)].sum(),
        "circumferential": w[a > 60].sum(),
    }
    total = w.sum()
    best = max(shares, key=lambda k: shares[k])
    order = np.argsort(a)
    cw = np.cumsum(w[order])
    med = float(a[order][np.searchsorted(cw, 0.5 * cw[-1])])
    return (best if shares[best] >= 0.6 * total else "multiple"), med


def _extents(wm: WallMap, m: NDArray[np.bool_]) -> dict[str, Any]:
    xs = wm.x_m[m]
    ang = wm.angle_rad[m]
    lo_x, hi_x = np.percentile(xs, [0.5, 99.5])
    lo_a, hi_a = np.percentile(ang, [0.5, 99.5])
    return {
        "x_min_m": float(lo_x),
        "x_max_m": float(hi_x),
        "angle_start_rad": float(lo_a),
        "angle_end_rad": float(hi_a),
        "along_mm": float(hi_x - lo_x) * 1000,
        "around_mm": float(hi_a - lo_a) * wm.radius_m * 1000,
    }


@dataclass(frozen=True)
class View:
    """A calibrated close-up: the camera model, its pose ``T_S_C`` (4, 4) and the fitted
    culvert the pixels' rays end on."""

    camera: PinholeCamera
    T_S_C: F64
    circle: CulvertCircle

    @property
    def radius_m(self) -> float:
        return self.circle.radius_m

    def wall_at(self, uv: F64) -> tuple[F64, F64, F64, F64, NDArray[np.bool_]]:
        """Wall x, angle, pixel area, Jacobian and validity of pixels ``uv`` (N, 2)."""
        return wall_at(self.camera, self.T_S_C, self.circle, uv)

    def wall_map(self, window: tuple[int, int, int, int], stride: int = 1) -> WallMap:
        """The wall map of an image window (see :func:`wall_map`)."""
        return wall_map(self.camera, self.T_S_C, self.circle, window, stride)


class WallView(Protocol):
    """Where an image's pixels lie on the wall: a calibrated close-up (:class:`View`) or a
    mosaic of close-ups registered on the unrolled wall (``condition.mosaic``)."""

    @property
    def radius_m(self) -> float: ...

    def wall_at(self, uv: F64) -> tuple[F64, F64, F64, F64, NDArray[np.bool_]]: ...

    def wall_map(self, window: tuple[int, int, int, int], stride: int = 1) -> WallMap: ...


def _gsd_at_centre(view: WallView, window: tuple[int, int, int, int]) -> float:
    u0, v0, u1, v1 = window
    _, _, area, _, valid = view.wall_at(np.array([[0.5 * (u0 + u1), 0.5 * (v0 + v1)]]))
    return float(np.sqrt(area[0])) * 1000 if valid[0] else float("nan")


def _strong_components(rd: Any, min_share: float) -> Any:
    """The crack pixels (a :class:`~culvert_vision.condition.crackmodel.CrackMap`) at least
    ``min_share`` as wide as the crack's widest stretch (the 98th percentile; the ridge
    filter's width is its integrated deficit over the contrast, so this is "as dark"): on a
    mosaic of a long crack, the wall's faint streaks over metres would otherwise add up to
    more length than the crack itself."""
    from dataclasses import replace

    keep = rd.width_px >= min_share * float(np.percentile(rd.width_px, 98))
    return replace(
        rd, rc=rd.rc[keep], normal=rd.normal[keep], width_px=rd.width_px[keep],
        label=rd.label[keep], mask=None,
    )  # fmt: skip


def measure_crack(
    lin: NDArray[np.floating[Any]],
    view: WallView,
    window: tuple[int, int, int, int],
    spec: MeasurementSpec,
    strong_share: float | None = None,
    segmenter: CrackSegmenter | None = None,
) -> Measurement:
    """Cracks in the linear-light window ``lin`` (H, W, 3) of a close-up, or its linear
    luminance (H, W), found by ``segmenter`` (default: the ridge filter at the spec's crack
    contrast); the measurement names the segmenter. With ``strong_share`` only the crack
    pixels at least that share as wide as the widest are kept (mosaics: see
    :func:`_strong_components`)."""
    L = lin if lin.ndim == 2 else lin.mean(axis=2)
    gsd0 = _gsd_at_centre(view, window)
    seg = segmenter if segmenter is not None else RidgeSegmenter(spec.crack_contrast)
    if not math.isfinite(gsd0):
        return Measurement("crack", gsd0, False, notes=("the close-up's centre misses the wall",))
    rd = seg.find(L, min_length_px=max(8.0, spec.min_crack_length_mm / gsd0))
    if strong_share is not None and rd.rc.shape[0] > 0:
        rd = _strong_components(rd, strong_share)
    if rd.rc.shape[0] == 0:
        # Confirmed as a crack, yet no ridge resolves: it is finer than what this close-up
        # shows (or lies outside it). Say so, with the bound, and ask for a closer view.
        bound = spec.crack_min_width_px * gsd0
        return Measurement(
            "crack",
            gsd0,
            True,
            width_below_mm=bound,
            closer_view=True,
            segmenter=seg.name,
            notes=(
                f"no crack resolved at {gsd0:.2g} mm/px: finer than about {bound:.2g} mm "
                "(below resolution) or outside this close-up; a closer view would tell",
            ),
        )
    u0, v0 = window[0], window[1]
    uv = np.stack([rd.rc[:, 1] + u0 + 0.5, rd.rc[:, 0] + v0 + 0.5], -1)
    x, ang, _area, J, ok = view.wall_at(uv)
    if not ok.any():
        return Measurement(
            "crack", gsd0, False, segmenter=seg.name, notes=("ridges lie off the wall",)
        )
    normal, width_px, J, x, ang = rd.normal[ok], rd.width_px[ok], J[ok], x[ok], ang[ok]
    rc = rd.rc[ok]
    # Tangent along the crack (image), its wall length per pixel step and its wall direction.
    tr, tc = -normal[:, 1], normal[:, 0]
    # Wall length per centreline pixel: 1 px along the axis nearer the crack's direction.
    step_px = 1.0 / np.maximum(np.maximum(np.abs(tr), np.abs(tc)), 0.5)
    wx = J[:, 0, 0] * tc + J[:, 0, 1] * tr
    ws = J[:, 1, 0] * tc + J[:, 1, 1] * tr
    seg_m = np.hypot(wx, ws) * step_px
    length_mm = float(seg_m.sum()) * 1000
    dir_deg = np.degrees(np.arctan2(np.abs(ws), np.abs(wx)))
    orient, odeg = orientation_class(dir_deg, seg_m)
    # Width across the crack in px (the ridge filter: the integrated deficit over the crack's
    # contrast; the model: its crack pixels' width), then mm at the scale across the crack.
    nx = J[:, 0, 0] * normal[:, 1] + J[:, 0, 1] * normal[:, 0]
    ns = J[:, 1, 0] * normal[:, 1] + J[:, 1, 1] * normal[:, 0]
    across_mm_px = np.hypot(nx, ns) * 1000
    # A representative maximum: the 80th percentile along the crack (crossings and closing
    # ends excluded by the percentile).
    w80_px = float(np.percentile(width_px, 80))
    # Whether the crack is resolved at all is decided on the median: noise and texture add
    # a little deficit everywhere, which the upper percentile of a hairline crack picks up.
    w50_px = float(np.median(width_px))
    scale = float(np.median(across_mm_px))
    c = float(np.median(ang))
    ang = c + np.mod(ang - c + math.pi, 2 * math.pi) - math.pi
    lo_x, hi_x = np.percentile(x, [0.5, 99.5])
    lo_a, hi_a = np.percentile(ang, [0.5, 99.5])
    ext = {
        "x_min_m": float(lo_x),
        "x_max_m": float(hi_x),
        "angle_start_rad": float(lo_a),
        "angle_end_rad": float(hi_a),
        "along_mm": float(hi_x - lo_x) * 1000,
        "around_mm": float(hi_a - lo_a) * view.radius_m * 1000,
    }
    # Mean spacing of the cracks: the area of the cracked zone over the crack length.
    zone = max(ext["along_mm"], 10 * scale) * max(ext["around_mm"], 10 * scale) / 1e6
    spacing = zone / max(length_mm / 1000, 1e-9) * 1000
    notes: list[str] = [f"crack found and measured by the {seg.name}"]
    m = np.zeros(L.shape, bool)
    m[rc[:, 0], rc[:, 1]] = True
    truncated = _touches_edge(m, 3)
    if truncated:
        notes.append("cracks run off the close-up: length and extents are lower bounds")
    base: dict[str, Any] = {
        "outline": "crack",
        "segmenter": seg.name,
        "gsd_mm": scale,
        "found": True,
        "length_mm": length_mm,
        "length_unc_mm": 0.1 * length_mm + 2 * scale,
        "spacing_mm": spacing,
        "orientation": orient,
        "orientation_deg": odeg,
        "truncated": truncated,
        "size_unc_mm": spec.size_rel_uncertainty * max(ext["along_mm"], ext["around_mm"])
        + 2 * scale,
        "across_mm": max(ext["along_mm"], ext["around_mm"]),
        **ext,
    }
    if w50_px < spec.crack_min_width_px:
        bound = spec.crack_min_width_px * scale
        notes.append(
            f"crack width below resolution ({w50_px:.2g} px < {spec.crack_min_width_px:g} px "
            f"at {scale:.2g} mm/px): < {bound:.2g} mm; a closer view would resolve it"
        )
        return Measurement(**base, width_below_mm=bound, closer_view=True, notes=tuple(notes))
    width = w80_px * scale
    unc = spec.width_rel_uncertainty * width + 0.5 * scale
    return Measurement(**base, width_mm=width, width_unc_mm=unc, notes=tuple(notes))


def _wall_x_per_pixel(
    view: WallView, window: tuple[int, int, int, int], shape: tuple[int, int]
) -> tuple[F64, NDArray[np.bool_], WallMap]:
    """Wall x (m) and validity of every pixel of ``window`` (``shape`` (H, W)): the wall map on
    a grid of about 64 cells a side, interpolated bilinearly (x is smooth over a close-up), and
    that coarse map."""
    from scipy import ndimage as ndi

    H, W = shape
    q = max(1, min(H, W) // 64)
    u0, v0 = window[0], window[1]
    wm = view.wall_map((u0, v0, u0 + W // q * q, v0 + H // q * q), q)
    rows = (np.arange(H) + 0.5) / q - 0.5
    cols = (np.arange(W) + 0.5) / q - 0.5
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    x = ndi.map_coordinates(wm.x_m, [rr, cc], order=1, mode="nearest")
    ok = ndi.map_coordinates(wm.valid.astype(np.float64), [rr, cc], order=0, mode="nearest")
    return np.asarray(x, dtype=np.float64), np.asarray(ok > 0.5), wm


def joint_gap_profile(x_m: F64, L: NDArray[np.floating[Any]], bin_m: float) -> tuple[F64, F64]:
    """The darkness profile across a ring joint: pixels' luminance ``L`` (N,) binned by their
    wall position ``x_m`` (N,) along the barrel in bins of ``bin_m``; returns the bins' centres
    (M,, m) and the deficit 1 - L / wall (M,), the wall's level a line fitted to the bins
    outside the dark band (light falls off across a close-up)."""
    x0 = float(np.min(x_m))
    idx = ((x_m - x0) / bin_m).astype(np.intp)
    n = int(idx.max()) + 1
    cnt = np.bincount(idx, minlength=n).astype(np.float64)
    tot = np.bincount(idx, weights=L, minlength=n)
    have = cnt >= 3
    centres = x0 + (np.arange(n) + 0.5) * bin_m
    prof = np.where(have, tot / np.maximum(cnt, 1), np.nan)
    xs, ps = centres[have], prof[have]
    wall = np.full(xs.shape, float(np.median(ps)))
    for _ in range(3):
        deficit = 1.0 - ps / np.maximum(wall, 1e-6)
        out = deficit < 0.5 * max(float(deficit.max()), 1e-6)
        if out.sum() < 4:
            break
        coef = np.polyfit(xs[out], ps[out], 1)
        wall = np.polyval(coef, xs)
    return np.asarray(xs, dtype=np.float64), np.asarray(1.0 - ps / np.maximum(wall, 1e-6))


def measure_joint(
    lin: NDArray[np.floating[Any]],
    view: WallView,
    window: tuple[int, int, int, int],
    spec: MeasurementSpec,
    x_range_m: tuple[float, float] | None = None,
) -> Measurement:
    """The open gap of a ring joint in the linear-light window ``lin`` (H, W, 3): a dark band
    across the barrel, measured like a crack width but along the barrel axis (the joint runs
    around it). The gap is the band's full width at half its darkness when it spans at least
    4 px, else the integrated deficit over the crack contrast; under ``crack_min_width_px`` it
    is reported as below resolution with the bound, never as a width. ``lin`` may also be the
    window's linear luminance (H, W).

    Only the wall within ``x_range_m`` (the joint's patch, widened by its length either side
    so wall flanks the gap) is profiled: a close-up of a ring joint also sees the barrel far
    beyond it. Without it, the wall within half the window's diagonal of its centre."""
    L = lin if lin.ndim == 2 else lin.mean(axis=2)
    gsd0 = _gsd_at_centre(view, window)
    if not math.isfinite(gsd0):
        return Measurement("joint", gsd0, False, notes=("the close-up's centre misses the wall",))
    x, ok, wm = _wall_x_per_pixel(view, window, L.shape)
    if x_range_m is not None:
        a, b = x_range_m
        lo_x, hi_x = a - (b - a), b + (b - a)
    else:
        xc = float(x[L.shape[0] // 2, L.shape[1] // 2])
        half = 0.5 * math.hypot(*L.shape) * gsd0 / 1000
        lo_x, hi_x = xc - half, xc + half
    ok &= (x >= lo_x) & (x <= hi_x)
    if ok.sum() < 64:
        return Measurement("joint", gsd0, False, notes=("the close-up misses the wall",))
    # Bins a pixel wide along the barrel: the profile keeps the close-up's resolution.
    xs, D = joint_gap_profile(x[ok], L[ok], gsd0 / 1000)
    bound = spec.crack_min_width_px * gsd0
    k = int(np.argmax(D))
    peak = float(D[k])
    # The band: the run of bins around the darkest one darker than half of it.
    lo = hi = k
    while lo > 0 and D[lo - 1] > 0.5 * peak:
        lo -= 1
    while hi < D.size - 1 and D[hi + 1] > 0.5 * peak:
        hi += 1
    fwhm_px = float(hi - lo + 1)
    # Integrated over the band and its soft edges (twice the half-width either side).
    a, b = max(0, lo - (hi - lo + 1)), min(D.size, hi + (hi - lo + 1) + 1)
    int_px = float(np.clip(D[a:b], 0, None).sum()) / spec.crack_contrast
    width_px = fwhm_px if fwhm_px >= 4 else int_px
    ang = wm.angle_rad[wm.valid]
    lo_a, hi_a = float(np.min(ang)), float(np.max(ang))
    truncated = lo == 0 or hi == D.size - 1
    base: dict[str, Any] = {
        "outline": "joint",
        "gsd_mm": gsd0,
        "found": True,
        "orientation": "circumferential",
        "orientation_deg": 90.0,
        "x_min_m": float(xs[lo]) - 0.5 * gsd0 / 1000,
        "x_max_m": float(xs[hi]) + 0.5 * gsd0 / 1000,
        "angle_start_rad": lo_a,
        "angle_end_rad": hi_a,
        "around_mm": (hi_a - lo_a) * view.radius_m * 1000,
        "truncated": truncated,
    }
    notes: list[str] = []
    if truncated:
        notes.append("the joint's gap runs off the close-up: its width is a lower bound")
    if peak < 0.2 * spec.crack_contrast or width_px < spec.crack_min_width_px:
        notes.append(
            f"joint gap below resolution ({width_px:.2g} px < {spec.crack_min_width_px:g} px "
            f"at {gsd0:.2g} mm/px): < {bound:.2g} mm; a closer view would resolve it"
        )
        return Measurement(**base, width_below_mm=bound, closer_view=True, notes=tuple(notes))
    width = width_px * gsd0
    unc = spec.width_rel_uncertainty * width + 0.5 * gsd0
    return Measurement(
        **base,
        width_mm=width,
        width_unc_mm=unc,
        along_mm=width,
        across_mm=width,
        notes=tuple(notes),
    )


def _touches_edge(m: NDArray[np.bool_], px: int) -> bool:
    return bool(m[:px].any() or m[-px:].any() or m[:, :px].any() or m[:, -px:].any())


def measure_region(
    pixels: NDArray[np.float64] | NDArray[np.uint8],
    view: WallView,
    window: tuple[int, int, int, int],
    feature: str,
    spec: MeasurementSpec,
    seed_rc: tuple[int, int] | None = None,
) -> Measurement:
    """A stain, deposit or spall in the window ``pixels`` (H, W, 3: linear light, or the sRGB
    uint8 pixels themselves) as a region of ``feature``; ``seed_rc`` (row, col in the window)
    picks the component (default: the largest)."""
    gsd0 = _gsd_at_centre(view, window)
    if not math.isfinite(gsd0):
        return Measurement(feature, gsd0, False, notes=("the close-up's centre misses the wall",))
    # Regions are measured at about 1.5 mm per pixel: their outlines need no finer sampling.
    q = max(1, int(1.5 / max(gsd0, 1e-6)))
    if pixels.dtype == np.uint8:  # to linear light block by block, never the full float image
        lin = linear_block_mean(np.asarray(pixels, dtype=np.uint8), q)
    else:
        lin = np.asarray(pixels, dtype=np.float64)
        if q > 1:
            lin = _block_mean(lin, q)
    if q > 1:
        seed_rc = None if seed_rc is None else (seed_rc[0] // q, seed_rc[1] // q)
    u0, v0 = window[0], window[1]
    wm = view.wall_map((u0, v0, u0 + lin.shape[1] * q, v0 + lin.shape[0] * q), stride=q)
    gsd_all = gsd0 * q
    px5 = 5.0 / max(gsd_all, 1e-6)
    falloff = None
    if feature in ("bright", "dark"):
        falloff = None  # light_falloff(...) is for lamps beside the camera only
    f = region_feature(lin, feature, px5, falloff)
    f = np.where(wm.valid, f, np.nanmin(f))
    m = (
        segment_region(
            f,
            MIN_SEPARATION.get(feature, 0.1),
            px5,
            seed_rc,
            CLOSE_MM.get(feature, 10.0),
            half_max=feature in HALF_MAX,
        )
        & wm.valid
    )
    if m.sum() < 16:
        return Measurement(feature, gsd_all, False, notes=(f"no region stands out by {feature}",))
    ext = _extents(wm, m)
    area = float(wm.area_m2[m].sum())
    gsd = float(np.median(wm.gsd_m[m])) * 1000
    truncated = _touches_edge(m, 2)
    notes = ("the region runs off the close-up: sizes are lower bounds",) if truncated else ()
    rel = spec.size_rel_uncertainty
    perim_px = float(np.count_nonzero(m ^ _erode(m)))
    return Measurement(
        feature,
        gsd,
        True,
        area_m2=area,
        area_unc_m2=rel * area + perim_px * (gsd / 1000) ** 2 * 2,
        size_unc_mm=rel * max(ext["along_mm"], ext["around_mm"]) + 2 * gsd,
        across_mm=max(ext["along_mm"], ext["around_mm"]),
        truncated=truncated,
        notes=notes,
        **ext,
    )


def _block_mean(a: F64, q: int) -> F64:
    """Mean over q x q blocks of the leading two axes (trailing rows/columns dropped)."""
    H, W = a.shape[0] // q * q, a.shape[1] // q * q
    b = a[:H, :W].reshape(H // q, q, W // q, q, *a.shape[2:])
    # Two reductions over one axis each: far faster than one over the pair (1, 3).
    return np.asarray(b.sum(axis=3).sum(axis=1) / (q * q), dtype=np.float64)


def _erode(m: NDArray[np.bool_]) -> NDArray[np.bool_]:
    from scipy import ndimage as ndi

    return np.asarray(ndi.binary_erosion(m))


def measure_window(
    rgb_window: NDArray[np.uint8],
    view: WallView,
    window: tuple[int, int, int, int],
    kind: str,
    spec: MeasurementSpec,
    seed_rc: tuple[int, int] | None = None,
    x_range_m: tuple[float, float] | None = None,
    crack_strong_share: float | None = None,
    segmenter: CrackSegmenter | None = None,
) -> Measurement:
    """Measure a defect of ``kind`` in the sRGB pixels (H, W, 3) of ``window`` (u0, v0, u1,
    v1) of a close-up seen through ``view``; ``x_range_m`` is the defect's extent along the
    barrel where known (joints are profiled around it); ``segmenter`` finds cracks (default:
    the ridge filter)."""
    from culvert_vision.condition.segment import linear_luminance

    u0, v0, u1, v1 = window
    if rgb_window.shape[:2] != (v1 - v0, u1 - u0):
        raise ValueError(
            f"rgb window of shape {rgb_window.shape[:2]} does not match window {list(window)}"
        )
    outline = OUTLINE_OF_KIND.get(kind)
    if outline is None:
        return Measurement(
            "none",
            _gsd_at_centre(view, window),
            False,
            notes=(f"{kind}: not measured from a close-up",),
        )
    if outline == "crack":  # cracks and joints read the luminance only
        return measure_crack(
            linear_luminance(rgb_window), view, window, spec, crack_strong_share, segmenter
        )
    if outline == "joint":
        return measure_joint(linear_luminance(rgb_window), view, window, spec, x_range_m)
    return measure_region(rgb_window, view, window, outline, spec, seed_rc)
