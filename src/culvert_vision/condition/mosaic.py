"""A mosaic of close-ups registered on the wall: the tiles of an ROI that no single close-up
frames, resampled onto one grid of the unrolled wall (x along the barrel, arc s around it).

The wall geometry is the registration: every mosaic pixel is a point of the fitted culvert,
projected into each calibrated close-up (its pose from the gimbal and the odometry); where
several tiles see it their pixels are blended in linear light, each weighted by how far the
pixel lies inside its image (feathered seams) and by its resolution there. The mosaic is a
plain image whose pixels have a known wall position, so the measurement of
:mod:`culvert_vision.condition.measure` runs on it unchanged through :class:`MosaicView` (a
crack's length across the tiles, a stain's area). Pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from culvert_vision.condition.wallmap import WallMap
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle, wall_point
from culvert_vision.geometry.transforms import invert_transform

F64 = NDArray[np.float64]
#: Most pixels a mosaic holds (its cell grows past the requested one beyond).
MAX_PIXELS = 12_000_000
#: Pixels from an image's border over which a tile's weight rises to full (feathered seams).
FEATHER_PX = 150.0
#: Range (m) at which a flattened tile keeps its brightness (the planner's standoff).
STANDOFF_M = 0.65


@dataclass(frozen=True)
class Tile:
    """One calibrated close-up: sRGB pixels (H, W, 3) uint8, the camera and its pose T_S_C
    (4, 4)."""

    rgb: NDArray[np.uint8]
    camera: PinholeCamera
    T_S_C: F64
    name: str = ""


@dataclass(frozen=True)
class MosaicView:
    """The wall position of a mosaic's pixels: column u at x = x0 + u * cell, row v at arc
    s = s0 + v * cell (angle s / R from the crown); ``valid`` (H, W) where a tile saw it."""

    x0_m: float
    s0_m: float
    cell_m: float
    valid: NDArray[np.bool_]
    circle: CulvertCircle

    @property
    def radius_m(self) -> float:
        return self.circle.radius_m

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.valid.shape[0]), int(self.valid.shape[1]))

    def wall_at(self, uv: F64) -> tuple[F64, F64, F64, F64, NDArray[np.bool_]]:
        """Wall x (N,), angle (N,), pixel area (N,), Jacobian (N, 2, 2) and validity (N,) of
        mosaic pixels ``uv`` (N, 2) (continuous coordinates, pixel centres at +0.5)."""
        q = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        c = self.cell_m
        x = self.x0_m + q[:, 0] * c
        ang = (self.s0_m + q[:, 1] * c) / self.radius_m
        H, W = self.shape
        iu = np.clip(np.floor(q[:, 0]).astype(np.int64), 0, W - 1)
        iv = np.clip(np.floor(q[:, 1]).astype(np.int64), 0, H - 1)
        inside = (q[:, 0] >= 0) & (q[:, 0] <= W) & (q[:, 1] >= 0) & (q[:, 1] <= H)
        ok = inside & self.valid[iv, iu]
        jac = np.zeros((q.shape[0], 2, 2))
        jac[:, 0, 0] = c
        jac[:, 1, 1] = c
        return x, np.mod(ang, 2 * math.pi), np.full(q.shape[0], c * c), jac, ok

    def wall_map(self, window: tuple[int, int, int, int], stride: int = 1) -> WallMap:
        """The wall map of a window of the mosaic (cells of ``stride`` pixels)."""
        u0, v0, u1, v1 = window
        H, W = self.shape
        if not (0 <= u0 < u1 <= W and 0 <= v0 < v1 <= H):
            raise ValueError(f"window {[u0, v0, u1, v1]} must lie inside the {W} x {H} mosaic")
        nu, nv = (u1 - u0) // stride, (v1 - v0) // stride
        us = u0 + (np.arange(nu) + 0.5) * stride
        vs = v0 + (np.arange(nv) + 0.5) * stride
        uu, vv = np.meshgrid(us, vs)
        c = self.cell_m * stride
        x = self.x0_m + uu * self.cell_m
        s = self.s0_m + vv * self.cell_m
        val = self.valid[v0 : v0 + nv * stride, u0 : u0 + nu * stride]
        val = val.reshape(nv, stride, nu, stride).mean(axis=(1, 3)) > 0.5
        jac = np.zeros((nv, nu, 2, 2))
        jac[..., 0, 0] = c
        jac[..., 1, 1] = c
        return WallMap(
            x_m=x,
            angle_rad=s / self.radius_m,
            s_m=s,
            area_m2=np.full((nv, nu), c * c),
            jac=jac,
            valid=val,
            window=(u0, v0, u0 + nu * stride, v0 + nv * stride),
            radius_m=self.radius_m,
        )


@dataclass(frozen=True)
class Mosaic:
    """The mosaic's sRGB pixels (H, W, 3) uint8 (black where no tile saw the wall), where each
    pixel lies (``view``) and, per tile, the share of the mosaic's pixels it contributed."""

    rgb: NDArray[np.uint8]
    view: MosaicView
    contributions: tuple[float, ...]

    @property
    def covered_share(self) -> float:
        return float(self.view.valid.mean())


def _to_linear(v: F64) -> F64:
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _to_srgb(v: F64) -> F64:
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1 / 2.4) - 0.055)


def _bilinear(img: NDArray[np.uint8], u: F64, v: F64) -> F64:
    """Linear-light colour (N, 3) of an sRGB image at pixel coordinates u, v (N,) inside it."""
    H, W = img.shape[:2]
    x = np.clip(u - 0.5, 0, W - 1.001)
    y = np.clip(v - 0.5, 0, H - 1.001)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    lut = _to_linear(np.arange(256) / 255.0)
    a, b = lut[img[y0, x0]], lut[img[y0, x0 + 1]]
    c, d = lut[img[y0 + 1, x0]], lut[img[y0 + 1, x0 + 1]]
    return np.asarray((a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy)


def _tile_samples(
    tile: Tile, p_S: F64, circle: CulvertCircle, flatten: bool = False
) -> tuple[NDArray[np.intp], F64, F64]:
    """Indices of the wall points (N, 3) the tile sees, their linear colours (K, 3) and
    blending weights (K,): the feather from the image border times the resolution (1 / the
    pixel's wall footprint, by range and incidence)."""
    cam = tile.camera
    T = invert_transform(np.asarray(tile.T_S_C, dtype=np.float64))
    p_C = p_S @ T[:3, :3].T + T[:3, 3]
    z = p_C[:, 2]
    front = z > 0.05
    u = np.full(len(z), -1.0)
    v = np.full(len(z), -1.0)
    u[front] = cam.fx * p_C[front, 0] / z[front] + cam.cx
    v[front] = cam.fy * p_C[front, 1] / z[front] + cam.cy
    border = np.minimum(np.minimum(u, cam.width - u), np.minimum(v, cam.height - v))
    idx = np.flatnonzero(front & (border > 1.0))
    if idx.size == 0:
        return idx, np.zeros((0, 3)), np.zeros(0)
    # The wall faces the camera: its inward normal against the ray from the camera.
    C = np.asarray(tile.T_S_C, dtype=np.float64)[:3, 3]
    d = p_S[idx] - C
    rng = np.linalg.norm(d, axis=1)
    n = np.zeros_like(d)
    n[:, 1:] = np.array([circle.center_y_m, circle.center_z_m]) - p_S[idx, 1:]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    cos_inc = np.clip(-(d * n).sum(axis=1) / np.maximum(rng, 1e-9), 0.05, 1.0)
    feather = np.clip(border[idx] / FEATHER_PX, 0.0, 1.0) ** 2
    w = feather * cos_inc / np.maximum(rng, 1e-3) ** 2
    col = _bilinear(tile.rgb, u[idx], v[idx])
    if flatten:
        # The inspection light sits beside the camera: the wall's irradiance falls with
        # cos(incidence) / range^2 and the lens vignettes with cos^4 of the off-axis angle.
        # Dividing both out puts every tile on one brightness scale (seams would otherwise
        # read as stains); the standoff range keeps the levels near the close-ups' own.
        cos_off = np.clip(z[idx] / np.maximum(np.linalg.norm(p_C[idx], axis=1), 1e-9), 0.2, 1.0)
        gain = (rng / STANDOFF_M) ** 2 / (cos_inc * cos_off**4)
        col = col * np.clip(gain, 0.0, 20.0)[:, None]
    return idx, col, w


def build_mosaic(
    tiles: Sequence[Tile],
    circle: CulvertCircle,
    x_range_m: tuple[float, float],
    angle_range_rad: tuple[float, float],
    cell_m: float,
    max_pixels: int = MAX_PIXELS,
    *,
    flatten: bool = False,
) -> Mosaic:
    """The tiles resampled onto the unrolled wall patch ``x_range_m`` x ``angle_range_rad``
    (start, end; end may pass 2 pi) at ``cell_m`` a pixel (grown to stay within
    ``max_pixels``); with ``flatten`` the inspection light's falloff is divided out of each
    tile first (for the brightness features of stains and deposits)."""
    if not tiles:
        raise ValueError("a mosaic needs at least one tile")
    if cell_m <= 0:
        raise ValueError(f"cell_m must be > 0, got {cell_m}")
    R = circle.radius_m
    x0, x1 = float(x_range_m[0]), float(x_range_m[1])
    s0, s1 = float(angle_range_rad[0]) * R, float(angle_range_rad[1]) * R
    if not (x1 > x0 and s1 > s0):
        raise ValueError(f"empty mosaic patch: x {x_range_m}, angle {angle_range_rad}")
    c = max(cell_m, math.sqrt((x1 - x0) * (s1 - s0) / max_pixels))
    W, H = max(1, round((x1 - x0) / c)), max(1, round((s1 - s0) / c))
    acc = np.zeros((H * W, 3))
    wsum = np.zeros(H * W)
    counts: list[int] = []
    rows = max(1, 2_000_000 // W)  # rows a chunk: bounded memory whatever the mosaic's size
    for r0 in range(0, H, rows):
        r1 = min(H, r0 + rows)
        uu, vv = np.meshgrid(np.arange(W) + 0.5, np.arange(r0, r1) + 0.5)
        p_S = wall_point(x0 + uu.ravel() * c, (s0 + vv.ravel() * c) / R, circle)
        base = r0 * W
        for k, t in enumerate(tiles):
            idx, col, w = _tile_samples(t, p_S, circle, flatten)
            if k >= len(counts):
                counts.append(0)
            counts[k] += int(idx.size)
            acc[base + idx] += col * w[:, None]
            wsum[base + idx] += w
    valid = wsum > 0
    lin = acc / np.maximum(wsum, 1e-30)[:, None]
    rgb = np.round(_to_srgb(lin) * 255.0).astype(np.uint8).reshape(H, W, 3)
    view = MosaicView(x0, s0, c, valid.reshape(H, W), circle)
    return Mosaic(rgb, view, tuple(n / float(H * W) for n in counts))
