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
