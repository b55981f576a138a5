"""Offline segmentation of defects in a close-up: cracks as thin dark ridges (Hessian ridge
filter, centrelines by non-maximum suppression, widths by the brightness deficit integrated
across the ridge), stains and spalls as regions (a per-kind feature split in two by Otsu's
threshold after removing the light's falloff). Pure numpy/SciPy on linear-light images."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi

F64 = NDArray[np.float64]

_SRGB_LUT = np.where(
    np.arange(256) / 255.0 <= 0.04045,
    np.arange(256) / 255.0 / 12.92,
    ((np.arange(256) / 255.0 + 0.055) / 1.055) ** 2.4,
)


def linear_rgb(rgb: NDArray[np.uint8]) -> F64:
    """sRGB uint8 (H, W, 3) to linear light in [0, 1] (H, W, 3)."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 (H, W, 3), got {a.dtype} {a.shape}")
    return np.asarray(_SRGB_LUT[a], dtype=np.float64)


_SRGB_LUT32 = _SRGB_LUT.astype(np.float32)


def linear_luminance(rgb: NDArray[np.uint8]) -> NDArray[np.float32]:
    """sRGB uint8 (H, W, 3) to the mean of the linear channels (H, W), float32: what the
    crack and joint measurements read, without the (H, W, 3) float64 image."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 (H, W, 3), got {a.dtype} {a.shape}")
    L = _SRGB_LUT32[a[..., 0]]
    L += _SRGB_LUT32[a[..., 1]]
    L += _SRGB_LUT32[a[..., 2]]
    L *= np.float32(1.0 / 3.0)
    return L


def linear_block_mean(rgb: NDArray[np.uint8], q: int) -> F64:
    """sRGB uint8 (H, W, 3) to linear light averaged over q x q blocks (H // q, W // q, 3):
    channel by channel in float32, so the full-resolution float image never exists."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 (H, W, 3), got {a.dtype} {a.shape}")
    if q < 1:
        raise ValueError(f"block size q must be >= 1, got {q}")
    H, W = a.shape[0] // q * q, a.shape[1] // q * q
    out = np.empty((H // q, W // q, 3))
    for c in range(3):
        ch = _SRGB_LUT32[a[:H, :W, c]].reshape(H // q, q, W // q, q)
        out[..., c] = ch.sum(axis=3, dtype=np.float64).sum(axis=1) / (q * q)
    return out


@dataclass(frozen=True)
class Ridges:
    """Crack centreline pixels of an image window: their (row, col) (N, 2), the unit normal
    across the crack in image coordinates (N, 2) as (drow, dcol), the integrated brightness
    deficit across the crack (N,) in px (width x contrast), and a component label (N,)."""

    rc: NDArray[np.intp]
    normal: F64
    deficit_px: F64
    label: NDArray[np.intp]


def _hessian(L: NDArray[np.float32], sigma: float) -> tuple[NDArray[np.float32], ...]:
    """Second derivatives (rr, cc, rc) of ``L`` at scale ``sigma`` px, float32."""
    out = tuple(
        ndi.gaussian_filter(L, sigma, order=o, output=np.float32) for o in ((2, 0), (0, 2), (1, 1))
    )
    return out


def _ridge_strength(
    Lrr: NDArray[np.float32], Lcc: NDArray[np.float32], Lrc: NDArray[np.float32]
) -> NDArray[np.float32]:
    """The larger Hessian eigenvalue (> 0 across a dark line)."""
    d = Lrr - Lcc
    d *= np.float32(0.5)
    d *= d
    d += Lrc * Lrc
    np.sqrt(d, out=d)
    d += np.float32(0.5) * (Lrr + Lcc)
    return d


def _ridge_normal(lrr: F64, lcc: F64, lrc: F64) -> tuple[F64, F64]:
    """Unit eigenvector (drow, dcol) of the larger eigenvalue: the direction across a line."""
    lam = 0.5 * (lrr + lcc) + np.sqrt(0.25 * (lrr - lcc) ** 2 + lrc**2)
    a1r, a1c = lrc, lam - lrr
    a2r, a2c = lam - lcc, lrc
    use2 = np.hypot(a2r, a2c) > np.hypot(a1r, a1c)
    er = np.where(use2, a2r, a1r)
    ec = np.where(use2, a2c, a1c)
    n = np.hypot(er, ec) + 1e-12
    return er / n, ec / n


def find_ridges(
    L: NDArray[np.floating[Any]],
    *,
    sigmas: tuple[float, ...] = (1.0, 2.0, 3.5),
    k_mad: float = 7.0,
    min_length_px: float = 20.0,
    profile_half_px: float | None = None,
) -> Ridges:
    """Dark thin ridges of a linear luminance window ``L`` (H, W).

    The ridge strength is divided by the local background brightness (a grey closing, which
    removes dark lines), so the threshold is a contrast; the threshold is the median plus
    ``k_mad`` median absolute deviations of the strength over the window (noise and texture).
    Centrelines are the pixels whose strength is a maximum across the ridge; components
    shorter than ``min_length_px`` are dropped. The deficit is integrated along the normal over
    +-``profile_half_px`` (default 3 x the largest sigma) minus the profile ends' baseline."""
    # float32 throughout (the filters' precision is far above the image noise); boolean
    # updates by ``np.copyto(where=)``: fancy indexing of whole windows cost more than the
    # filters themselves.
    L32 = np.asarray(L, dtype=np.float32)
    if L32.ndim != 2:
        raise ValueError(f"L must be (H, W), got {L32.shape}")
    smax = max(sigmas)
    k = int(2 * np.ceil(3 * smax) + 1)
    bg = ndi.grey_closing(ndi.gaussian_filter(L32, 1.0), size=(k, k))
    bg = ndi.uniform_filter(bg, size=k)
    np.maximum(bg, np.float32(1e-4), out=bg)
    inv_bg = np.float32(1.0) / bg
    shape = L32.shape
    best = np.full(shape, -np.inf, np.float32)
    hrr = np.zeros(shape, np.float32)
    hcc = np.zeros(shape, np.float32)
    hrc = np.zeros(shape, np.float32)
    better = np.empty(shape, bool)
    for s_ in sigmas:
        Lrr, Lcc, Lrc = _hessian(L32, s_)
        lam = _ridge_strength(Lrr, Lcc, Lrc)
        lam *= inv_bg
        lam *= np.float32(s_**2)  # scale-normalised contrast
        np.greater(lam, best, out=better)
        for dst, src in ((best, lam), (hrr, Lrr), (hcc, Lcc), (hrc, Lrc)):
            np.copyto(dst, src, where=better)
    med = float(np.median(best))
    mad = float(np.median(np.abs(best - np.float32(med)))) + 1e-9
    strong = best > np.float32(med + k_mad * mad)
    # Non-maximum suppression across the ridge (nearest neighbours along the normal).
    H, W = shape
    rr, cc = np.nonzero(strong)
    er, ec = _ridge_normal(
        hrr[rr, cc].astype(np.float64),
        hcc[rr, cc].astype(np.float64),
        hrc[rr, cc].astype(np.float64),
    )
    dr = np.rint(er).astype(np.intp)
    dc = np.rint(ec).astype(np.intp)
    r1, c1 = np.clip(rr + dr, 0, H - 1), np.clip(cc + dc, 0, W - 1)
    r2, c2 = np.clip(rr - dr, 0, H - 1), np.clip(cc - dc, 0, W - 1)
    v = best[rr, cc]
    keep = (v >= best[r1, c1]) & (v >= best[r2, c2])
    rr, cc, er, ec = rr[keep], cc[keep], er[keep], ec[keep]
    centre = np.zeros(shape, bool)
    centre[rr, cc] = True
    # Centrelines as components; bridge one-pixel gaps that the suppression leaves.
    lab, n = ndi.label(ndi.binary_dilation(centre, iterations=1), structure=np.ones((3, 3)))
    counts = np.bincount(lab[rr, cc], minlength=n + 1)
    ok = counts >= min_length_px
    ok[0] = False
    # Row-major order of the kept centreline pixels (np.nonzero's), as before.
    sel = ok[lab[rr, cc]]
    rr, cc, er, ec = rr[sel], cc[sel], er[sel], ec[sel]
    normal = np.stack([er, ec], -1)
    deficit = _profile_deficit(
        1.0 - L32 * inv_bg, rr, cc, normal, profile_half_px or 3.0 * smax + 2.0
    )
    return Ridges(np.stack([rr, cc], -1), normal, deficit, lab[rr, cc].astype(np.intp))


def _profile_deficit(
    D: F64, rr: NDArray[np.intp], cc: NDArray[np.intp], normal: F64, half: float
) -> F64:
    """Integral (px) of the deficit ``D`` along each centreline pixel's normal over +-half,
    minus a baseline taken from the profile's outer quarter on both sides."""
    if rr.size == 0:
        return np.zeros(0)
    ts = np.arange(-half, half + 1e-9, 0.5)
    rows = rr[:, None] + normal[:, 0:1] * ts[None, :]
    cols = cc[:, None] + normal[:, 1:2] * ts[None, :]
    prof = ndi.map_coordinates(D, [rows.ravel(), cols.ravel()], order=1, mode="nearest")
    prof = prof.reshape(rr.size, ts.size)
    outer = np.abs(ts) >= 0.75 * half
    base = np.median(prof[:, outer], axis=1)
    return np.asarray(np.sum(prof - base[:, None], axis=1) * 0.5, dtype=np.float64)


def otsu_threshold(v: F64, bins: int = 256) -> float:
    """Otsu's threshold of the finite values ``v`` (the split that maximises the between-class
    variance)."""
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("otsu_threshold needs at least one finite value")
    lo, hi = np.percentile(v, [0.5, 99.5])
    if hi <= lo:
        return float(lo)
    hist, edges = np.histogram(np.clip(v, lo, hi), bins=bins, range=(lo, hi))
    p = hist / hist.sum()
    mids = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    m0 = np.cumsum(p * mids)
    mt = m0[-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        between = (mt * w0 - m0) ** 2 / (w0 * (1 - w0))
    between[~np.isfinite(between)] = -1
    return float(edges[int(np.argmax(between)) + 1])


def flatten_light(logL: F64, mask: NDArray[np.bool_] | None = None, degree: int = 2) -> F64:
    """``logL`` (H, W) minus a smooth light-falloff surface: a polynomial of ``degree`` in the
    pixel coordinates fitted by least squares to the pixels of ``mask`` (default all)."""
    H, W = logL.shape
    yy, xx = np.mgrid[0:H, 0:W]
    u = (xx.ravel() / max(W - 1, 1)) * 2 - 1
    v = (yy.ravel() / max(H - 1, 1)) * 2 - 1
    cols = [u**i * v**j for i in range(degree + 1) for j in range(degree + 1 - i)]
    A = np.stack(cols, -1)
    m = np.ones(H * W, bool) if mask is None else mask.ravel()
    step = max(1, int(m.sum() // 20000))
    idx = np.flatnonzero(m)[::step]
    if idx.size < A.shape[1]:
        return logL - float(np.median(logL))
    coef, *_ = np.linalg.lstsq(A[idx], logL.ravel()[idx], rcond=None)
    return logL - (A @ coef).reshape(H, W)


def region_feature(
    lin: F64,
    feature: str,
    px_per_5mm: float,
    falloff: tuple[F64, F64] | None = None,
) -> F64:
    """The per-pixel feature (H, W) a region kind stands out by, higher inside the defect:
    ``redness`` (log R/G: rust), ``bright`` / ``dark`` (log luminance above / below what the
    light gives: deposits / wet stains) or ``rough`` (local variance of the fine texture:
    broken concrete). ``falloff`` is (log geometric falloff, off-axis angle) per pixel (see
    :func:`culvert_vision.condition.wallmap.light_falloff`); without it a smooth surface
    fitted to the window stands in for the light."""
    eps = 1e-4
    s = max(1.0, px_per_5mm)
    if feature == "redness":
        R = ndi.gaussian_filter(lin[..., 0], s)
        G = ndi.gaussian_filter(lin[..., 1], s)
        return np.asarray(np.log((R + eps) / (G + eps)), dtype=np.float64)
    logL = np.log(ndi.gaussian_filter(lin.mean(axis=2), s) + eps)
    if feature in ("bright", "dark", "wet"):
        # "wet": darker diffuse and glossy highlights both, so any departure from the wall.
        sign = {"bright": 1.0, "dark": -1.0, "wet": 0.0}[feature]
        if falloff is not None:
            # Divide out the geometric falloff of a light beside the camera first.
            logf = falloff[0]
            logL = logL - np.where(np.isfinite(logf), logf, np.nanmedian(logf))
        # The rest of the light as a masked smoothing of the wall around the defect: smooth
        # over the pixels judged background, split again; only the component at the window's
        # centre (where the close-up was aimed) is excluded, so dark or bright margins far
        # from it cannot pull the estimate.
        sig = 0.12 * max(logL.shape)
        w = np.ones(logL.shape)
        centre = (logL.shape[0] // 2, logL.shape[1] // 2)

        def resid(d: F64) -> F64:
            return sign * d if sign else ndi.gaussian_filter(np.abs(d), s)

        r = resid(logL - float(np.median(logL)))
        for _ in range(3):
            r = resid(logL - _masked_smooth(logL, w, sig))
            lab, n = ndi.label(r > otsu_threshold(r))
            if n == 0:
                break
            k = _component_near(lab, centre)
            w = (lab != k).astype(np.float64)
        return np.asarray(r, dtype=np.float64)
    if feature == "rough":
        fine = np.log(lin.mean(axis=2) + eps)
        hp = fine - ndi.gaussian_filter(fine, 1.5)
        # The local variance (not its root): it mixes linearly across an edge, so the split
        # at the classes' midpoint puts the outline on the edge.
        return np.asarray(ndi.gaussian_filter(hp**2, s), dtype=np.float64)
    raise ValueError(f"unknown region feature {feature!r}; known: redness, bright, dark, rough")


def _masked_smooth(v: F64, w: F64, sigma: float) -> F64:
    """Gaussian smoothing of ``v`` over the weights ``w`` (normalised convolution), computed
    on a grid decimated to about sigma / 6 (the result is smooth at that scale) and
    interpolated back to (H, W)."""
    k = max(1, int(sigma / 6))
    H, W = v.shape
    Hc, Wc = -(-H // k), -(-W // k)
    pad = ((0, Hc * k - H), (0, Wc * k - W))
    vw = np.pad(v * w, pad, mode="edge").reshape(Hc, k, Wc, k).mean(axis=(1, 3))
    ww = np.pad(w, pad, mode="edge").reshape(Hc, k, Wc, k).mean(axis=(1, 3))
    sm = ndi.gaussian_filter(vw, sigma / k) / np.maximum(ndi.gaussian_filter(ww, sigma / k), 1e-6)
    rows = (np.arange(H) + 0.5) / k - 0.5
    cols = (np.arange(W) + 0.5) / k - 0.5
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return np.asarray(ndi.map_coordinates(sm, [rr, cc], order=1, mode="nearest"), dtype=np.float64)


def _component_near(lab: NDArray[np.int32], rc: tuple[int, int]) -> int:
    """The label of the component at ``rc``, else of the one nearest to it."""
    if lab[rc] > 0:
        return int(lab[rc])
    rr, cc = np.nonzero(lab)
    k = int(np.argmin((rr - rc[0]) ** 2 + (cc - rc[1]) ** 2))
    return int(lab[rr[k], cc[k]])


def _ring_median(v: F64, theta: F64, bins: int = 24) -> F64:
    """The median of ``v`` over rings of equal ``theta`` (H, W), interpolated per pixel."""
    t = theta.ravel()
    edges = np.linspace(t.min(), t.max() + 1e-9, bins + 1)
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, bins - 1)
    vv = v.ravel()
    med = np.full(bins, np.nan)
    for k in range(bins):
        sel = vv[idx == k]
        if sel.size >= 10:
            med[k] = np.median(sel)
    mids = 0.5 * (edges[:-1] + edges[1:])
    ok = np.isfinite(med)
    if not ok.any():
        return np.full(v.shape, float(np.median(vv)))
    return np.interp(t, mids[ok], med[ok]).reshape(v.shape)


def segment_region(
    feature: F64,
    min_separation: float,
    px_per_5mm: float,
    seed_rc: tuple[int, int] | None = None,
    close_mm: float = 10.0,
    half_max: bool = False,
) -> NDArray[np.bool_]:
    """The defect's region (H, W) from its feature: Otsu's split, kept only when the two
    classes differ by at least ``min_separation`` (else empty: nothing stands out), cleaned
    (``half_max``: at half the defect's full strength), cleaned at the 5 mm scale, gaps up to
    ``close_mm`` closed, holes filled; the component at (or nearest to) ``seed_rc`` (default: the
    window's centre, where the close-up was aimed)."""
    t = otsu_threshold(feature)
    hi = feature > t
    if not hi.any() or hi.all():
        return np.zeros(feature.shape, bool)
    lo_level, hi_level = float(np.median(feature[~hi])), float(np.percentile(feature[hi], 90))
    if float(np.median(feature[hi])) - lo_level < min_separation:
        return np.zeros(feature.shape, bool)
    if half_max:
        # The outline where the defect reaches half its full strength over the wall (a deposit
        # thins out towards its edge; Otsu's split would follow it into the wall's texture).
        hi = feature > 0.5 * (lo_level + hi_level)
    r = max(1, round(px_per_5mm))
    st = ndi.generate_binary_structure(2, 1)
    m = ndi.binary_opening(hi, st, iterations=r)
    m = ndi.binary_closing(m, st, iterations=max(1, round(close_mm / 5.0 * px_per_5mm)))
    m = ndi.binary_fill_holes(m)
    lab, n = ndi.label(m)
    if n == 0:
        return np.zeros(feature.shape, bool)
    rc = seed_rc if seed_rc is not None else (feature.shape[0] // 2, feature.shape[1] // 2)
    return np.asarray(lab == _component_near(lab, rc))
