"""Pinhole camera: projection and back-projection, vectorised."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class PinholeCamera:
    """An undistorted (rectified) pinhole camera; pixel centres at integer + 0.5 is *not*
    assumed: ``u = fx * X / Z + cx`` with (0, 0) at the top-left corner of the image."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera size must be positive, got {self.width} x {self.height}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_mapping(cls, spec: Mapping[str, Any]) -> PinholeCamera:
        """A camera from ``{width, height, fx, fy, cx, cy}`` (a rig record, a JSON file)."""
        return cls(
            int(spec["width"]),
            int(spec["height"]),
            float(spec["fx"]),
            float(spec["fy"]),
            float(spec["cx"]),
            float(spec["cy"]),
        )

    @property
    def K(self) -> NDArray[np.float64]:
        """Intrinsic matrix, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def half_fov_rad(self) -> tuple[float, float]:
        """Half the horizontal and vertical field of view, in radians."""
        return (
            float(np.arctan(max(self.cx, self.width - self.cx) / self.fx)),
            float(np.arctan(max(self.cy, self.height - self.cy) / self.fy)),
        )

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same camera resampled to another image size (e.g. for a VLM upload)."""
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    def project(self, p_C: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Project camera-frame points (..., 3) to pixels.

        Returns ``(uv, z)``: uv of shape (..., 2) and the depth z of shape (...). Points with
        z <= 0 (behind the camera) get uv = NaN so that no caller mistakes them for visible.
        """
        p = np.asarray(p_C, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise ValueError(f"p_C must have shape (..., 3), got {p.shape}")
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 0, 1.0 / z, np.nan)
        uv = np.stack(
            [self.fx * p[..., 0] * inv + self.cx, self.fy * p[..., 1] * inv + self.cy], -1
        )
        return uv, z

    def rays(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Camera-frame ray directions with z = 1 through pixels uv (..., 2): shape (..., 3)."""
        q = np.asarray(uv, dtype=np.float64)
        if q.shape[-1:] != (2,):
            raise ValueError(f"uv must have shape (..., 2), got {q.shape}")
        x = (q[..., 0] - self.cx) / self.fx
        y = (q[..., 1] - self.cy) / self.fy
        return np.stack([x, y, np.ones_like(x)], -1)

    def backproject(self, uv: ArrayLike, depth: ArrayLike) -> NDArray[np.float64]:
        """Camera-frame points (..., 3) at pixels uv (..., 2) with z-depth ``depth`` (...).

        ``depth`` is the z coordinate (what stereo cameras report), not the ray length.
        """
        d = np.asarray(depth, dtype=np.float64)
        return self.rays(uv) * d[..., None]

    def pixel_grid(self, stride: int = 1) -> NDArray[np.float64]:
        """Pixel-centre coordinates (H', W', 2) of every ``stride``-th pixel."""
        us = np.arange(0, self.width, stride) + 0.5
        vs = np.arange(0, self.height, stride) + 0.5
        uu, vv = np.meshgrid(us, vs)
        return np.stack([uu, vv], -1)

    def in_image(self, uv: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether pixels (..., 2) lie at least ``margin`` px inside the image (NaN -> False)."""
        q = np.asarray(uv, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return (
                (q[..., 0] >= margin)
                & (q[..., 0] <= self.width - margin)
                & (q[..., 1] >= margin)
                & (q[..., 1] <= self.height - margin)
            )
