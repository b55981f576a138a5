"""What the cameras hand to the rest of the system. Plain data, no I/O."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.camera import PinholeCamera


@dataclass(frozen=True)
class Camera1Frame:
    """A camera-1 observation: RGB (H, W, 3) uint8, registered z-depth (H, W) float32 metres
    (NaN where unknown), intrinsics, and the pose it was taken from.

    ``T_S_C1`` (4, 4) maps camera-1 into the CCF at the robot's odometry pose ``x_m``.
    ``truth`` carries simulator ground truth (e.g. a defect id mask) and is None on a robot;
    only evaluation and the ``sim-oracle`` test double may read it.
    """

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32] | None
    camera: PinholeCamera
    T_S_C1: NDArray[np.float64]
    x_m: float
    stamp_s: float
    truth: dict[str, Any] | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Camera2Frame:
    """A camera-2 close-up: RGB (H, W, 3) uint8 and the pose it was taken from."""

    rgb: NDArray[np.uint8]
    camera: PinholeCamera
    pan_rad: float
    tilt_rad: float
    x_m: float
    T_S_C2: NDArray[np.float64]
    stamp_s: float
    truth: dict[str, Any] | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class WallMosaic:
    """The close-ups of a tiled ROI resampled onto the unrolled wall (``condition.mosaic``):
    RGB (H, W, 3) uint8 whose column u lies at x = x_range_m[0] + (u + 0.5) * cell_m and row v
    at arc s = angle_range_rad[0] * R + (v + 0.5) * cell_m (R: ``radius_m``); ``valid`` (H, W)
    where a tile saw the wall. ``tiles``: the close-ups it is made of."""

    rgb: NDArray[np.uint8]
    valid: NDArray[np.bool_]
    x_range_m: tuple[float, float]
    angle_range_rad: tuple[float, float]
    cell_m: float
    radius_m: float
    tiles: int

    @property
    def seen_share(self) -> float:
        """Share of the mosaic's pixels a tile saw."""
        return float(self.valid.mean()) if self.valid.size else 0.0

    def seen_at(self, x_m: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
        """Whether wall points (x, wall angle; any equal shapes) lie in a seen mosaic pixel."""
        x_m, angle_rad = np.asarray(x_m, float), np.asarray(angle_rad, float)
        u = np.floor((x_m - self.x_range_m[0]) / self.cell_m).astype(int)
        a0 = self.angle_range_rad[0]
        da = np.mod(angle_rad - a0, 2.0 * np.pi)  # the patch may wrap past the crown
        v = np.floor(da * self.radius_m / self.cell_m).astype(int)
        H, W = self.valid.shape
        inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        out = np.zeros(x_m.shape, dtype=bool)
        out[inside] = self.valid[v[inside], u[inside]]
        return out
