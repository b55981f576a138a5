"""The culvert as the offline proposer sees it: which surface each pixel shows (wall or water),
how far away, where on the wall, and how far from the water line.

Built from the fitted culvert circle, the camera pose and the depth: the water plane is the
level below which the ranged wall stops (stereo cannot range a mirror-like water surface, so
the lowest ranged wall points lie on the water line). Every pixel's ray is then cut with the
cylinder and the water plane in closed form, which gives a range even where the depth has
holes (water, dark or far surfaces).

It lets the proposer compare like with like (water with water, wall with wall, the wet band
at the water line with itself), weigh what is too far for a close-up, and tell structure that
repeats along the culvert (corrugations, ring joints, masonry courses) from a local anomaly.
Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle, ray_exit_param, wall_angle

WALL, WATER = 1, 2


@dataclass(frozen=True)
class WallModel:
    """Per-pixel maps (h, w) of the modelled culvert at the working resolution."""

    surface: NDArray[np.int8]  # 0 = ray leaves the model, 1 = wall, 2 = water
    range_m: NDArray[np.float64]  # z-depth of the modelled surface (NaN where none)
    x_m: NDArray[np.float64]  # x_S of the modelled hit (along the culvert)
    angle_rad: NDArray[np.float64]  # wall angle of the hit (0 crown, clockwise); NaN on water
    waterline_m: NDArray[np.float64]  # signed distance from the water line: + up the wall,
    # - across the water; NaN without water
    water_z_m: float | None  # z_S of the water plane, None when the invert is dry
    mirror_range_m: NDArray[np.float64] | None = None  # on water: the ray's path to the wall
    # it mirrors (NaN elsewhere): what a water pixel shows lies this far away


def wall_model(
    camera: PinholeCamera,
    T_S_C: NDArray[np.float64],
    circle: CulvertCircle,
    water_z_m: float | None,
) -> WallModel:
    """Cut every pixel's ray (camera at the working resolution) with the culvert and the water."""
    h, w = camera.height, camera.width
    uv = camera.pixel_grid(1).reshape(-1, 2)
    rays_C = camera.rays(uv)  # z_C = 1, so a ray parameter is a z-depth
    T = np.asarray(T_S_C, dtype=np.float64)
    d_S = rays_C @ T[:3, :3].T
    o = T[:3, 3]
    t_wall = ray_exit_param(o, d_S, circle)
    t = t_wall.copy()
    surface = np.where(np.isfinite(t_wall), WALL, 0).astype(np.int8)
    waterline = np.full(h * w, np.nan)
    if water_z_m is not None and o[2] > water_z_m:
        with np.errstate(invalid="ignore", divide="ignore"):
            t_water = np.where(d_S[:, 2] < -1e-9, (water_z_m - o[2]) / d_S[:, 2], np.nan)
            on_water = np.isfinite(t_water) & (t_water > 0) & ~(t_wall < t_water)
        t = np.where(on_water, t_water, t)
        surface[on_water] = WATER
    p = o + t[:, None] * d_S
    mirror = np.full(h * w, np.nan)
    wet = surface == WATER
    if np.any(wet):
        # The water mirrors the wall: follow the reflected ray (z flipped) to the wall.
        t2 = ray_exit_param(p[wet], d_S[wet] * np.array([1.0, 1.0, -1.0]), circle)
        mirror[wet] = t[wet] + np.where(np.isfinite(t2), t2, np.inf)
    ang = np.full(h * w, np.nan)
    on_wall = surface == WALL
    if np.any(on_wall):
        ang[on_wall] = wall_angle(p[on_wall], circle)
    if water_z_m is not None:
        waterline[on_wall] = p[on_wall, 2] - water_z_m
        half = np.sqrt(max(circle.radius_m**2 - (water_z_m - circle.center_z_m) ** 2, 0.0))
        waterline[wet] = -(half - np.abs(p[wet, 1] - circle.center_y_m))
    return WallModel(
        surface=surface.reshape(h, w),
        range_m=t.reshape(h, w),
        x_m=p[:, 0].reshape(h, w),
        angle_rad=ang.reshape(h, w),
        waterline_m=waterline.reshape(h, w),
        water_z_m=water_z_m,
        mirror_range_m=mirror.reshape(h, w),
    )


def model_groups(
    model: WallModel,
    range_m: NDArray[np.float64],
    ranged: NDArray[np.bool_],
    n_bins: int,
    band_m: float,
) -> NDArray[np.int_] | None:
    """Groups for appearance statistics: bands of equal pixel count in log range crossed with
    the surface class: four wall sectors (crown, right, invert, left) each ranged or not, the
    water, and the wet band along the water line. -1 where nothing is modelled."""
    ok = np.isfinite(range_m) & (range_m > 0) & (model.surface > 0)
    n_bins = max(n_bins, 1)
    if np.count_nonzero(ok) < 200 * n_bins:
        return None
    lr = np.log(np.where(ok, range_m, 1.0))
    edges = np.quantile(lr[ok], np.linspace(0, 1, n_bins + 1)[1:-1]) if n_bins > 1 else np.array([])
    band = np.searchsorted(edges, lr)
    ang = np.where(np.isfinite(model.angle_rad), model.angle_rad, 0.0)
    sector = np.clip(np.floor(np.mod(ang + np.pi / 4, 2 * np.pi) / (np.pi / 2)).astype(int), 0, 3)
    cls = sector * 2 + ranged.astype(int)  # 0..7: wall
    cls = np.where(model.surface == WATER, 8, cls)
    near_line = np.abs(np.nan_to_num(model.waterline_m, nan=np.inf)) < band_m
    cls = np.where(near_line, 9, cls)
    return np.where(ok, band * 10 + cls, -1).astype(np.int_)


def _cell_medians(
    v: NDArray[np.float64], key: NDArray[np.int64], q: float = 0.5
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
    """``q`` quantile (lower) of ``v`` per distinct ``key``: (keys, quantiles, order, counts),
    ``order`` sorting the values by key so that ``np.repeat(x, counts)`` broadcasts per-key
    values back."""
    order = np.lexsort((v, key))
    sk = key[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    counts = np.diff(np.r_[starts, len(sk)])
    return sk[starts], v[order][starts + (q * (counts - 1)).astype(np.intp)], order, counts


def _line_median(
    v: NDArray[np.float64],
    line: NDArray[np.int64],
    cell: NDArray[np.int64],
    min_cells: int,
    q: float = 0.3,
) -> NDArray[np.float64]:
    """Per value, the ``q`` quantile over the cells of its line of each cell's median: every
    cell counts once however many pixels it has, so a near patch (many pixels in few cells)
    does not pass for a line, and a line must fill most of its cells (a joint runs all the
    way round; a crack network covers part of a ring). 0 where a line has fewer than
    ``min_cells`` cells."""
    n_cell = int(cell.max()) + 1
    keys, med, order, counts = _cell_medians(v, line * n_cell + cell)
    lines = keys // n_cell
    _, lmed, lorder, lcounts = _cell_medians(med, lines, q)
    lmed = np.where(lcounts >= min_cells, lmed, 0.0)
    per_cell = np.empty(len(keys))
    per_cell[lorder] = np.repeat(lmed, lcounts)
    out = np.empty(len(v))
    out[order] = np.repeat(per_cell, counts)
    return out


def repeated_structure(
    z: NDArray[np.float64],
    model: WallModel,
    where: NDArray[np.bool_],
    *,
    dx_m: float = 0.02,
    dangle_rad: float = float(np.radians(2.0)),
    cell_x_m: float = 0.25,
    cell_angle_rad: float = float(np.radians(15.0)),
    min_cells: int = 6,
) -> NDArray[np.float64]:
    """How much of a cue map ``z`` (h, w) is explained by structure that repeats around the
    culvert (a ring at one x: corrugations, ring joints, masonry courses) or along it (a line
    at one wall angle: longitudinal joints, seams): per pixel, the larger of the median of
    ``z`` around its ring and along its axial line, 0 or more. Each median is taken over
    cells (``cell_angle_rad`` of the ring, ``cell_x_m`` of the line) so that every part of
    the wall counts once. A local anomaly fills neither median; a joint fills one of them
    wherever it runs."""
    on = where & (model.surface == WALL) & np.isfinite(model.x_m) & np.isfinite(model.angle_rad)
    out = np.zeros(z.shape)
    if np.count_nonzero(on) < 16 * min_cells:
        return out
    zf = z[on]
    x = model.x_m[on]
    ang = np.mod(model.angle_rad[on], 2 * np.pi)
    x0 = float(x.min())
    xb = np.floor((x - x0) / dx_m).astype(np.int64)
    ab = np.floor(ang / dangle_rad).astype(np.int64)
    xc = np.floor((x - x0) / cell_x_m).astype(np.int64)
    ac = np.floor(ang / cell_angle_rad).astype(np.int64)
    ring = _line_median(zf, xb, ac, min_cells)
    line = _line_median(zf, ab, xc, min_cells)
    out[on] = np.maximum(np.maximum(ring, line), 0.0)
    return out
