"""How a region (stain, deposit, rust, spall) changed between two close-ups taken from one
viewpoint, measured on the aligned pair rather than by outlining each on its own (pure numpy).

Outlining a stain twice and subtracting the areas carries each outline's own errors into the
change: a window that the grown stain fills defeats the light model the outline is cut from,
and a pixel scale on either side of a block-size step outlines at another scale. On the aligned
pair the wall's texture, the light and the falloff are the same in both (one viewpoint, one
lamp), so the per-pixel difference of the kind's feature is the change itself: where the after
close-up stands out more by the feature (darker for a wet stain, brighter for a deposit,
redder for rust, rougher for a spall) by more than the kind's contrast, the defect grew;
where less, it shrank. Only changed areas that touch the defect's expected patch count (the
rest is water, another defect, or parallax at the frame's edge), cleaned at twice the 5 mm
scale so that a misaligned edge's sliver does not count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

from culvert_vision.geometry.imreg import align_closeups

F64 = NDArray[np.float64]

#: Least change of the feature (its units: log ratio) a pixel needs to count as changed:
#: the kinds' own least contrast (``measure.MIN_SEPARATION``); a wet stain by its darkening.
CHANGE_CONTRAST: dict[str, float] = {
    "redness": 0.12,
    "bright": 0.18,
    "dark": 0.18,
    "wet": 0.18,
    "rough": 0.7,
}


@dataclass(frozen=True)
class RegionChange:
    """Wall area (m2) that became (``grown_m2``) and stopped being (``shrunk_m2``) the defect,
    the net change's 1-sigma uncertainty, and the alignment used (block pixels)."""

    grown_m2: float
    shrunk_m2: float
    unc_m2: float
    shift_px: tuple[int, int]

    @property
    def net_m2(self) -> float:
        return self.grown_m2 - self.shrunk_m2


def raw_feature(lin: F64, feature: str, px_per_5mm: float) -> F64:
    """The kind's feature (H, W) of linear-light pixels ``lin`` (H, W, 3), higher inside the
    defect, with the light left in (it is common to both close-ups of a pair)."""
    s = max(1.0, px_per_5mm)
    eps = 1e-4
    if feature == "redness":
        R = ndi.gaussian_filter(lin[..., 0], s)
        G = ndi.gaussian_filter(lin[..., 1], s)
        return np.asarray(np.log((R + eps) / (G + eps)), dtype=np.float64)
    if feature == "rough":
        fine = np.log(lin.mean(axis=2) + eps)
        hp = fine - ndi.gaussian_filter(fine, 1.5)
        return np.asarray(np.log(ndi.gaussian_filter(hp**2, s) + 1e-8), dtype=np.float64)
    if feature not in CHANGE_CONTRAST:
        raise ValueError(f"unknown region feature {feature!r}; known: {sorted(CHANGE_CONTRAST)}")
    logL = np.log(ndi.gaussian_filter(lin.mean(axis=2), s) + eps)
    return np.asarray(logL if feature == "bright" else -logL, dtype=np.float64)


def _shifted(a: F64, du: int, dv: int) -> F64:
    """``a`` (H, W) moved so that its pixel (r + dv, c + du) lands on (r, c); NaN outside."""
    H, W = a.shape
    out = np.full(a.shape, np.nan)
    r0, r1 = max(0, -dv), min(H, H - dv)
    c0, c1 = max(0, -du), min(W, W - du)
    if r1 > r0 and c1 > c0:
        out[r0:r1, c0:c1] = a[r0 + dv : r1 + dv, c0 + du : c1 + du]
    return out


def region_change(
    before: F64,
    after: F64,
    feature: str,
    px_per_5mm: float,
    area_m2: F64,
    near: NDArray[np.bool_],
) -> RegionChange:
    """The change of a region between ``before`` and ``after`` (H, W, 3 linear light, one
    viewpoint), ``area_m2`` (H, W) the wall area of each pixel of ``before`` (0 off the wall)
    and ``near`` (H, W) the defect's expected patch in ``before``: changed areas that touch it
    count. The pair is aligned first (phase correlation on the texture)."""
    if before.shape != after.shape or not before.shape[:2] == area_m2.shape == near.shape:
        raise ValueError(
            f"pair shapes differ: {before.shape}, {after.shape}, {area_m2.shape}, {near.shape}"
        )
    du_f, dv_f, _ = align_closeups(before, after, size=max(before.shape[:2]))
    du, dv = round(du_f), round(dv_f)
    fb = raw_feature(before, feature, px_per_5mm)
    fa = _shifted(raw_feature(after, feature, px_per_5mm), du, dv)
    ok = np.isfinite(fa) & (area_m2 > 0)
    if (near & ok).any():
        # Wall seen far more obliquely or farther than the defect's patch (down the barrel,
        # at grazing angles), or too dark for its log to be more than noise, says nothing.
        lum = before.mean(axis=2)
        ok &= area_m2 <= 9.0 * float(np.median(area_m2[near & ok]))
        ok &= lum >= 0.05 * float(np.median(lum[near & ok]))
    d = np.where(ok, fa - fb, 0.0)
    if ok.any():  # an exposure or light level common to the whole frame is no change
        d = np.where(ok, d - float(np.median(d[ok])), 0.0)
    t = CHANGE_CONTRAST[feature]
    st = ndi.generate_binary_structure(2, 1)
    r = max(1, round(2 * px_per_5mm))
    near = ndi.binary_dilation(near, st, iterations=r)  # touching it counts too
    areas, unc2 = [], 0.0
    for m in (d > t, d < -t):
        m = ndi.binary_opening(m & ok, st, iterations=r)
        lab, _ = ndi.label(m)
        keep = np.unique(lab[near & m])
        m = np.isin(lab, keep[keep > 0])
        areas.append(float(area_m2[m].sum()))
        # Each changed area's outline is uncertain by a pixel or so all round.
        edge = m ^ ndi.binary_erosion(m)
        unc2 += float((area_m2[edge] * 2).sum()) ** 2
    return RegionChange(areas[0], areas[1], float(np.sqrt(unc2)), (du, dv))
