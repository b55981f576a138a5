"""Appearance cues of one frame: colour, lightness and structure, judged against robust
statistics of the frame's own groups after undoing the light."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import (
    CulvertCircle,
    wall_angle,
)
from culvert_vision.geometry.transforms import apply_transform
from culvert_vision.perception.fusion import ray_cylinder_depth
from culvert_vision.perception.offline.config import APPEARANCE_CUES, OfflineConfig
from culvert_vision.perception.offline.wall import (
    WallModel,
    repeated_structure,
)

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
        lab[..., 0], assess, inner, gidx_in, gain, rgb_fine, model, cfg, depth_w is None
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
    photo: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Robust z (h, w) of texture (local spread of lightness), thin dark lines (black-hat)
    and edge density, with straight and repeated structure taken off. ``photo``: a frame
    without depth, whose thin dark lines are judged by how far they run (see
    :func:`_oriented_lines`)."""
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
    if photo and cfg.photo_line_px > 1:
        blackhat = _oriented_lines(blackhat, inner, cfg.photo_line_px)
    elif cfg.line_window_px > 1:
        # Judged as a density over a neighbourhood: a network of fine cracks darkens many
        # pixels a little (in the noise one by one), which a local mean lifts out of it.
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


def _oriented_lines(
    bh: NDArray[np.float64], mask: NDArray[np.bool_], length: int, n_angles: int = 12
) -> NDArray[np.float64]:
    """How strongly a thin dark line runs through each pixel (h, w): the black-hat ``bh``
    averaged along a segment of ``length`` px, best of ``n_angles`` directions, less its mean
    over the length x length square (a line detector). On a real wall the aggregate, pores
    and grain are dark specks as strong as a crack pixel by pixel; only a crack keeps its
    darkness along a line. Pixels outside ``mask`` count as the median."""
    from scipy.signal import fftconvolve

    v = np.where(mask, bh, float(np.median(bh[mask])) if np.any(mask) else 0.0)
    r = (length - 1) / 2.0
    t = np.linspace(-r, r, 2 * length)
    best = np.full(v.shape, -np.inf)
    for ang in np.arange(n_angles) * np.pi / n_angles:
        k = np.zeros((length, length))
        xs = np.clip(np.rint(r + t * np.cos(ang)).astype(int), 0, length - 1)
        ys = np.clip(np.rint(r + t * np.sin(ang)).astype(int), 0, length - 1)
        k[ys, xs] = 1.0
        best = np.maximum(best, fftconvolve(v, k / k.sum(), mode="same"))
    square = ndimage.uniform_filter(v, length, mode="nearest")
    return np.asarray(np.maximum(best - square, 0.0))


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


def _ranged(depth_w: NDArray[np.float64], cfg: OfflineConfig) -> NDArray[np.bool_]:
    lo, hi = cfg.depth_range_m
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
