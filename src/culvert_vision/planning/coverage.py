"""Wall coverage of a mission: for every cell of the unrolled barrel wall, the finest
resolution (mm of wall per pixel) at which any image of a camera saw it.

The wall is gridded along the barrel (``cell_x_m``) and around it (``n_around`` cells from
the crown, clockwise looking along +x). A cell counts as seen by an image when its centre
lies in front of the camera, inside the image (with ``margin_px``), within the camera's
usable range, and faces the camera (the ray meets the wall at most ``max_incidence_deg`` off
its normal). Inside a straight barrel no other wall lies between the camera and the wall,
so that is all of visibility; the water on the invert is outside the wall's grid (cells
below its surface are flagged and left out of the shares). The resolution is the square root
of a pixel's footprint on the wall: range / (f sqrt(cos incidence)).

Pure numpy, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle, wall_point
from culvert_vision.geometry.transforms import invert_transform

F64 = NDArray[np.float64]
#: Resolutions (mm per pixel) the shares are reported at.
THRESHOLDS_MM: tuple[float, ...] = (0.3, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0)


@dataclass(frozen=True)
class WallGrid:
    """The unrolled wall's cells: ``nx`` along the barrel from ``x0_m`` (``cell_x_m`` each),
    ``n_around`` around it from the crown (angle of cell j's centre: (j + 0.5) 2 pi / n)."""

    x0_m: float
    cell_x_m: float
    nx: int
    n_around: int

    @classmethod
    def of_length(cls, length_m: float, cell_x_m: float = 0.1, n_around: int = 72) -> WallGrid:
        if not (length_m > 0 and cell_x_m > 0 and n_around >= 4):
            raise ValueError(
                f"need length_m > 0, cell_x_m > 0, n_around >= 4; got {length_m}, "
                f"{cell_x_m}, {n_around}"
            )
        return cls(0.0, cell_x_m, max(1, math.ceil(length_m / cell_x_m - 1e-9)), n_around)

    @property
    def x_centres(self) -> F64:
        return self.x0_m + (np.arange(self.nx) + 0.5) * self.cell_x_m

    @property
    def angle_centres(self) -> F64:
        return (np.arange(self.n_around) + 0.5) * (2 * math.pi / self.n_around)


@dataclass(frozen=True)
class View:
    """One image: its camera, its pose T_S_C (4, 4) and the culvert section it saw."""

    camera: PinholeCamera
    T_S_C: F64
    circle: CulvertCircle


def view_resolution(
    view: View,
    grid: WallGrid,
    range_m: tuple[float, float],
    margin_px: float = 0.0,
    max_incidence_deg: float = 85.0,
) -> F64:
    """Resolution (mm/px) at which ``view`` sees every cell (nx, n_around); inf where not."""
    out = np.full((grid.nx, grid.n_around), np.inf)
    T = np.asarray(view.T_S_C, dtype=np.float64)
    C = T[:3, 3]
    # Only the cells within reach along the barrel: a cheap bound before projecting.
    xs = grid.x_centres
    near = np.flatnonzero(np.abs(xs - C[0]) <= range_m[1] + view.circle.radius_m)
    if near.size == 0:
        return out
    X, A = np.meshgrid(xs[near], grid.angle_centres, indexing="ij")
    p_S = wall_point(X.ravel(), A.ravel(), view.circle)
    T_C_S = invert_transform(T)
    p_C = p_S @ T_C_S[:3, :3].T + T_C_S[:3, 3]
    cam = view.camera
    z = p_C[:, 2]
    ok = z > 0.05
    zz = np.where(ok, z, 1.0)
    u = cam.fx * p_C[:, 0] / zz + cam.cx
    v = cam.fy * p_C[:, 1] / zz + cam.cy
    ok &= (u >= margin_px) & (u <= cam.width - margin_px)
    ok &= (v >= margin_px) & (v <= cam.height - margin_px)
    d = p_S - C
    rng = np.linalg.norm(d, axis=1)
    ok &= (rng >= range_m[0]) & (rng <= range_m[1])
    n = np.zeros_like(p_S)
    n[:, 1] = view.circle.center_y_m - p_S[:, 1]
    n[:, 2] = view.circle.center_z_m - p_S[:, 2]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    cos_inc = -(d * n).sum(axis=1) / np.maximum(rng, 1e-9)
    ok &= cos_inc >= math.cos(math.radians(max_incidence_deg))
    # Off-axis pixels see a longer range per pixel: footprint = t^2 / (f^2 cos) with t the
    # ray length per unit z (pinhole), so per pixel side range / (f sqrt(cos)) * (rng / z).
    f = math.sqrt(cam.fx * cam.fy)
    res = rng * (rng / zz) / (f * np.sqrt(np.maximum(cos_inc, 1e-3))) * 1000.0
    block = np.where(ok, res, np.inf).reshape(len(near), grid.n_around)
    out[near] = block
    return out


def best_resolution(
    views: Sequence[View],
    grid: WallGrid,
    range_m: tuple[float, float],
    margin_px: float = 0.0,
    max_incidence_deg: float = 85.0,
) -> F64:
    """The finest resolution (mm/px) any of ``views`` reached per cell (nx, n_around); inf
    for cells none saw."""
    best = np.full((grid.nx, grid.n_around), np.inf)
    for v in views:
        np.minimum(best, view_resolution(v, grid, range_m, margin_px, max_incidence_deg), out=best)
    return best


def under_water(
    grid: WallGrid, circle: CulvertCircle, water_z_m: float | None
) -> NDArray[np.bool_]:
    """Cells (n_around,) whose centre lies below the standing water's surface."""
    if water_z_m is None:
        return np.zeros(grid.n_around, dtype=bool)
    z = circle.center_z_m + circle.radius_m * np.cos(grid.angle_centres)
    return np.asarray(z < water_z_m)


def shares(
    best_mm: F64, wall: NDArray[np.bool_], thresholds_mm: Sequence[float] = THRESHOLDS_MM
) -> dict[str, float]:
    """Share of the wall cells (``wall`` (nx, n_around) True where the cell is wall, not
    water) seen at or under each resolution, and at all ("any")."""
    n = max(int(wall.sum()), 1)
    out = {f"{t:g}": float(((best_mm <= t) & wall).sum()) / n for t in thresholds_mm}
    out["any"] = float((np.isfinite(best_mm) & wall).sum()) / n
    return out
