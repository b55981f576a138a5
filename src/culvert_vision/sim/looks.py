"""How the renderer paints each defect: one painter a look, keyed by the ``sim_look`` of the
defect vocabulary (``core.defects``).

A wall painter gets the defect's points as a :class:`Patch` and paints them in place: the
albedo ``A`` of the patch, and the wall's displacement, its gradient, bump strength and
specular weight at ``sel``; it returns the points (len(sel),) that belong to the defect (its
truth mask). An invert painter colours ice or debris floating on the water. A kind added to
the vocabulary names one of these looks, or a new painter added here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.sim.scene import TWO_PI, Defect

if TYPE_CHECKING:
    from culvert_vision.sim.textures import MipTexture

F32 = np.float32
FArr = NDArray[np.float32]
Region = NDArray[np.bool_]


def crack_coverage(dist: NDArray[Any], width_m: Any, fp: NDArray[Any]) -> FArr:
    """Fraction (M,) of a pixel of footprint ``fp`` (M,) covered by a crack of full width
    ``width_m`` whose centreline lies ``dist`` (M,, >= 0) from the pixel's centre: the exact
    box-filter overlap, so a crack of width w darkens w / fp of a pixel it crosses."""
    half = F32(0.5) * fp
    w2 = F32(0.5) * width_m
    ov = np.minimum(dist + half, w2) - np.maximum(dist - half, -w2)
    return np.clip(ov / fp, 0, 1).astype(np.float32, copy=False)


def crack_width_m(df: Defect) -> float:
    return (df.width_mm if df.width_mm is not None else 0.8 * df.severity) / 1000.0


def gap_width_m(df: Defect) -> float:
    if df.width_mm is not None:
        return df.width_mm / 1000.0
    frac = {"joint_offset": 0.3}.get(df.kind, 0.6)
    return frac * (df.x_max_m - df.x_min_m)


def smooth(e0: Any, e1: Any, x: FArr) -> FArr:
    t = np.clip((x - F32(e0)) / F32(e1 - e0), 0, 1)
    return t * t * (F32(3) - F32(2) * t)


def mix(A: FArr, col: Any, amt: FArr) -> FArr:
    """Blend ``A`` (3, m) towards colour ``col`` ((3,) or (3, m)) by ``amt`` (m,)."""
    colv = np.asarray(col, np.float32)
    if colv.ndim == 1:
        colv = colv[:, None]
    return (A + (colv - A) * amt).astype(np.float32, copy=False)


@dataclass
class Patch:
    """One wall defect's points ``sel`` (indices into the wall points, whose axial position
    ``x_all`` and arc ``s_all`` are (M,)), in the defect's own coordinates: ``u`` along the
    culvert and ``v`` round the wall, each -1..1 over the extent (``rel``: the angle past its
    start); ``edge``, ``grain`` and the footprint ``fps`` (all (len(sel),)) at the points;
    ``sev`` its severity's strength. ``A`` (3, len(sel)) is the albedo being painted; ``h``,
    ``hx``, ``hs``, ``rough`` and ``spec`` (M,) are the wall's, painted at ``sel``."""

    df: Defect
    sel: NDArray[np.intp]
    x_all: FArr
    s_all: FArr
    radius_m: float
    half_x: np.float32
    half_s: np.float32
    u: FArr
    v: FArr
    rel: FArr
    edge: FArr
    grain: FArr
    fps: FArr
    sev: np.float32
    A: FArr
    h: FArr
    hx: FArr
    hs: FArr
    rough: FArr
    spec: FArr
    macro: MipTexture

    def blob(self, power: float = 2.0, irregular: float = 0.8) -> FArr:
        """A rounded patch, > 0 inside, its edge made ragged by the edge noise."""
        r = np.abs(self.u) ** F32(power) + np.abs(self.v) ** F32(power)
        return (F32(1.0) - r + F32(irregular) * self.edge).astype(np.float32)


def _joint_band(p: Patch) -> tuple[FArr, Region, np.float32, np.float32, FArr]:
    """A band across the extent, ragged along its length: (shape, region, depth, half gap
    width, axial distance from the joint's centre)."""
    shape = F32(1.0) - np.abs(p.v) ** 8 + F32(0.15) * p.edge
    region = shape > 0
    # The open gap: full width ``width_mm`` at half darkness, soft edges either side.
    gw = F32(gap_width_m(p.df) / 2)
    adx = np.abs(p.x_all[p.sel] - F32(p.df.x_center_m))
    return shape, region, F32(p.df.profile_depth_m), gw, adx


def paint_joint_offset(p: Patch) -> Region:
    _shape, region, depth, gw, adx = _joint_band(p)
    ramp = F32(min(0.05 * float(p.half_x), 0.25 * float(gw) * 2))
    gap = smooth(-gw - ramp, -gw + ramp, -adx) * region
    step = (p.u > 0) * region
    p.h[p.sel] += -depth * step + depth * F32(1.5) * gap  # older side proud, open gap
    # Rust bloom on the metal side, mineral crust on the older side, black gap.
    rust = np.clip(F32(0.6) + p.edge * 2, 0, 1) * (p.u < 0) * region * p.sev
    crust = np.clip(F32(0.4) + (p.grain - F32(0.5)) * 2, 0, 1) * (p.u > 0.35) * region
    A = mix(p.A, [0.30, 0.12, 0.04], rust)
    A = mix(A, [0.6, 0.58, 0.52], crust * F32(0.5))
    A *= F32(1.0) - F32(0.95) * gap
    p.A = A
    p.rough[p.sel[region]] = 0.9
    return region


def paint_joint_separation(p: Patch) -> Region:
    _shape, region, depth, gw, adx = _joint_band(p)
    ramp = F32(min(0.1 * float(p.half_x), 0.25 * float(gw) * 2))
    gap = smooth(-gw - ramp, -gw + ramp, -adx) * region
    p.h[p.sel] += depth * gap
    p.A *= F32(1.0) - F32(0.97) * gap
    p.rough[p.sel[region]] = 0.8
    return region


def paint_deformation(p: Patch) -> Region:
    u, v = p.u, p.v
    r2 = u * u + v * v
    prof = np.clip(F32(1.0) - r2, 0, 1) ** 2
    depth = F32(p.df.profile_depth_m)
    p.h[p.sel] += depth * prof
    dprof = -F32(4.0) * np.clip(F32(1.0) - r2, 0, 1)
    p.hx[p.sel] += depth * dprof * u / p.half_x
    p.hs[p.sel] += depth * dprof * v / p.half_s
    region = prof > 0.12
    crease = np.clip(F32(1.0) - np.abs(prof - F32(0.3)) * F32(8), 0, 1) * F32(0.3)
    p.A = mix(p.A, [0.25, 0.12, 0.05], crease)
    return region


def _paint_crack_line(p: Patch) -> Region:
    """One crack along the extent's longer side (Defect.line_centre), of known length."""
    df, half_x, half_s, Rw = p.df, p.half_x, p.half_s, p.radius_m
    along = half_x >= half_s
    t = (p.u if along else p.v) * F32(0.5) + F32(0.5)
    xc, sc = df.line_centre(t)
    ds = F32(2 * math.pi * df.LINE_WAVES * df.LINE_AMPLITUDE) * np.cos(
        F32(2 * math.pi * df.LINE_WAVES) * t
    )
    if along:
        off = p.rel * F32(Rw) - sc.astype(np.float32)
        slope = ds * half_s / (F32(2.0) * half_x)
    else:
        off = p.x_all[p.sel] - xc.astype(np.float32)
        slope = ds * half_x / (F32(2.0) * half_s)
    dist = np.abs(off) / np.sqrt(F32(1.0) + slope * slope)
    line = crack_coverage(dist, F32(crack_width_m(df)), p.fps)
    p.A *= F32(1.0) - F32(0.9) * line
    p.h[p.sel] += F32(0.003) * line
    region = dist < F32(max(3 * crack_width_m(df), 0.01))
    p.rough[p.sel[region]] = 0.7
    return np.asarray(region)


def _paint_crack_network(p: Patch) -> Region:
    shape = p.blob(2.0, 0.9)
    region = shape > 0
    # Long, wandering cracks: the field sampled stretched along the culvert.
    sx, ss = F32(0.6), F32(1.6)
    cf, gate, cgx, cgs = p.macro.sample(
        p.x_all[p.sel] * sx, p.s_all[p.sel] * ss, p.fps, (2, 3, 5, 6), bilinear_below=1.0
    )
    gnorm = np.sqrt((cgx * sx) ** 2 + (cgs * ss) ** 2) + F32(1e-3)
    dist = (cf - F32(0.5) + F32(0.006) * (p.grain - F32(0.5))) / gnorm
    np.abs(dist, out=dist)
    line = crack_coverage(dist, F32(crack_width_m(p.df)), p.fps)
    # Only some boundaries have opened, more of them towards the centre of the patch.
    line *= smooth(0.3, 0.4, gate + F32(0.35) * shape)
    line *= smooth(0.0, 0.2, shape)
    p.A *= F32(1.0) - F32(0.9) * line
    p.h[p.sel] += F32(0.003) * line
    p.rough[p.sel[region]] = 0.7
    return region


def paint_cracking(p: Patch) -> Region:
    return _paint_crack_line(p) if p.df.pattern == "line" else _paint_crack_network(p)


def _stain(p: Patch) -> tuple[FArr, Region, FArr]:
    """The rounded patch of a surface defect: (shape, region, its soft-edged strength)."""
    shape = p.blob(2.0, 0.9)
    return shape, shape > 0, smooth(0.0, 0.35, shape)


def paint_rust_staining(p: Patch) -> Region:
    _shape, region, a = _stain(p)
    (st,) = p.macro.sample(p.x_all[p.sel] * F32(5.0), p.s_all[p.sel] * F32(0.4), p.fps, (4,))
    grain = p.grain
    amt = a * np.clip(F32(0.35) + F32(1.3) * (st - F32(0.5)) + F32(0.3) * grain, 0, 1) * p.sev
    col = np.array([0.36, 0.13, 0.035], np.float32)[:, None] * (F32(0.7) + F32(0.6) * grain)
    p.A = mix(p.A, col, amt)
    return region


def paint_corrosion_section_loss(p: Patch) -> Region:
    shape, region, a = _stain(p)
    grain = p.grain
    col = np.array([0.16, 0.07, 0.03], np.float32)[:, None] * (F32(0.5) + grain)
    A = mix(p.A, col, a * p.sev)
    hole = (shape > 0.45) & (grain > 0.62)
    A[:, hole] *= F32(0.05)
    p.A = A
    depth = F32(p.df.profile_depth_m)
    p.h[p.sel] += depth * a * (F32(0.6) + F32(0.8) * grain)
    p.rough[p.sel[region]] = 1.5
    return region


def paint_spalling(p: Patch) -> Region:
    shape, region, _a = _stain(p)
    grain = p.grain
    a2 = smooth(0.0, 0.08, shape)  # a sharp broken edge
    depth = F32(p.df.profile_depth_m)
    p.h[p.sel] += depth * a2 * (F32(0.7) + F32(0.6) * grain)
    col = np.array([0.52, 0.49, 0.44], np.float32)[:, None] * (F32(0.6) + F32(0.8) * grain)
    A = mix(p.A, col, a2)
    rim = np.clip(F32(1.0) - np.abs(shape - F32(0.04)) * F32(25), 0, 1) * F32(0.6)
    A *= F32(1.0) - rim
    p.A = A
    p.rough[p.sel[region]] = 2.0
    return region


def paint_seepage_wet_staining(p: Patch) -> Region:
    _shape, region, a = _stain(p)
    (st,) = p.macro.sample(p.x_all[p.sel] * F32(4.0), p.s_all[p.sel] * F32(0.5), p.fps, (4,))
    # Dark wet streaks running down the wall from the top of the patch.
    amt = a * np.clip(F32(0.6) + F32(1.5) * (st - F32(0.5)), 0, 1) * p.sev
    p.A *= F32(1.0) - F32(0.8) * amt
    p.A[2] *= F32(1.0) - F32(0.1) * amt
    p.spec[p.sel] = np.maximum(p.spec[p.sel], F32(0.35) * amt)
    return region


def paint_efflorescence(p: Patch) -> Region:
    _shape, region, a = _stain(p)
    amt = a * np.clip(F32(0.3) + F32(1.4) * (p.grain - F32(0.4)) + p.edge, 0, 1) * p.sev
    p.A = mix(p.A, [0.82, 0.82, 0.78], amt)
    p.h[p.sel] -= F32(0.002) * amt
    p.rough[p.sel[region]] = 0.8
    return region


#: Wall looks: the painter of each ``sim_look`` of a wall kind.
WALL_LOOKS: dict[str, Callable[[Patch], Region]] = {
    "rust_staining": paint_rust_staining,
    "corrosion_section_loss": paint_corrosion_section_loss,
    "spalling": paint_spalling,
    "cracking": paint_cracking,
    "seepage_wet_staining": paint_seepage_wet_staining,
    "efflorescence": paint_efflorescence,
    "joint_separation": paint_joint_separation,
    "joint_offset": paint_joint_offset,
    "deformation": paint_deformation,
}


@dataclass
class InvertPatch:
    """Points on the water inside an invert defect's extent: the rounded ragged ``shape``
    (m,) and the textures at the points (blotches, crack field, grain)."""

    shape: FArr
    blot: FArr
    crack: FArr
    grain: FArr


def invert_patch(
    df: Defect, p: FArr, ang: FArr, fp: FArr, radius_m: float, macro: Any, micro: Any
) -> InvertPatch:
    """The :class:`InvertPatch` of ``df`` at the water points ``p`` (3, m) at wall angles
    ``ang`` (m,) with footprints ``fp`` (m,)."""
    x = p[0]
    half_x = F32(max(0.5 * (df.x_max_m - df.x_min_m), 1e-3))
    half_s = F32(max(0.5 * df.angle_span_rad * radius_m, 1e-3))
    u = (x - F32(df.x_center_m)) / half_x
    rel = np.mod(ang - F32(df.angle_start_rad), F32(TWO_PI))
    v = (rel * F32(radius_m) - half_s) / half_s
    m_blot, m_edge, m_crack = macro.sample(x, p[1] * F32(3.0), fp, (0, 1, 2))
    (m_grain,) = micro.sample(x, p[1], fp, (0,))
    shape = F32(1.0) - u * u - v * v + F32(0.9) * (m_edge - F32(0.5))
    return InvertPatch(shape, m_blot, m_crack, m_grain)


def paint_ice(q: InvertPatch) -> tuple[Region, FArr, FArr]:
    """Grey-white, translucent, cracked plates: darker towards the thin edges."""
    region = q.shape > 0
    tone = (F32(0.55) + F32(0.5) * q.blot) * (F32(0.85) + F32(0.3) * q.grain)
    tone *= smooth(0.0, 0.3, q.shape) * F32(0.6) + F32(0.4)
    crack = np.abs(q.crack - F32(0.5)) < F32(0.012)
    tone[crack] *= F32(0.45)
    alb = np.array([0.42, 0.46, 0.50], np.float32)[:, None] * tone
    spec = np.full(q.shape.shape[0], 0.3, np.float32)
    return region, alb, spec


def paint_debris(q: InvertPatch) -> tuple[Region, FArr, FArr]:
    """Silt, leaves and twigs: dark, mottled brown-grey."""
    clutter = q.shape + F32(1.2) * (q.blot - F32(0.5))
    region = clutter > 0.05
    tone = (F32(0.3) + F32(1.2) * q.grain) * (F32(0.6) + F32(0.8) * q.blot)
    alb = np.array([0.11, 0.09, 0.065], np.float32)[:, None] * tone
    twig = np.abs(q.crack - F32(0.5)) < F32(0.02)
    alb[:, twig] = np.array([0.05, 0.035, 0.02], np.float32)[:, None]
    spec = np.full(q.shape.shape[0], 0.05, np.float32)
    return region, alb, spec


#: Invert looks: region (m,), albedo (3, m) and specular weight (m,) of what floats there.
INVERT_LOOKS: dict[str, Callable[[InvertPatch], tuple[Region, FArr, FArr]]] = {
    "ice_invert": paint_ice,
    "debris_invert": paint_debris,
}
