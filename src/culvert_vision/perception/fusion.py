"""Depth fusion of ROI boxes (paper III-A): a normalised box becomes a pixel box, depth
statistics inside it, and the box's 3D points in camera-1 and in the CCF."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.checks import check_image, check_transform
from culvert_vision.geometry.culvert import CulvertCircle, clip_to_wall, ray_exit_param
from culvert_vision.geometry.transforms import apply_transform


class DegenerateBoxError(ValueError):
    """A box has no usable area in the image; the message says why."""


@dataclass(frozen=True)
class PixelBox:
    """Half-open pixel box [u0, u1) x [v0, v1), inside the image."""

    u0: int
    v0: int
    u1: int
    v1: int
    warnings: tuple[str, ...] = field(default=(), compare=False)

    @property
    def width(self) -> int:
        return self.u1 - self.u0

    @property
    def height(self) -> int:
        return self.v1 - self.v0

    @property
    def area(self) -> int:
        return self.width * self.height

    def as_list(self) -> list[int]:
        return [self.u0, self.v0, self.u1, self.v1]


def box_to_pixels(box: ArrayLike, width: int, height: int, *, min_side_px: int = 2) -> PixelBox:
    """Normalised box [x_min, y_min, x_max, y_max] in [0, 1] -> :class:`PixelBox`.

    Swapped corners are put in order and parts past the edge are clamped, each noted in
    ``warnings``. Raises :class:`DegenerateBoxError` when the box is not finite, lies wholly
    outside the image, or keeps a side under ``min_side_px`` pixels.
    """
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    if b.shape != (4,):
        raise DegenerateBoxError(
            f"box must have 4 numbers [x_min, y_min, x_max, y_max], got {b.shape[0]}"
        )
    if not np.all(np.isfinite(b)):
        raise DegenerateBoxError(f"box holds NaN or inf: {b.tolist()}")
    warnings: list[str] = []
    x0, y0, x1, y1 = b
    if x0 > x1:
        x0, x1 = x1, x0
        warnings.append("swapped x corners")
    if y0 > y1:
        y0, y1 = y1, y0
        warnings.append("swapped y corners")
    if x1 <= 0 or y1 <= 0 or x0 >= 1 or y0 >= 1:
        raise DegenerateBoxError(f"box {b.round(4).tolist()} lies wholly outside the image")
    if x0 < 0 or y0 < 0 or x1 > 1 or y1 > 1:
        warnings.append("clamped to the image")
    u0 = int(np.floor(max(x0, 0.0) * width))
    v0 = int(np.floor(max(y0, 0.0) * height))
    u1 = int(np.ceil(min(x1, 1.0) * width))
    v1 = int(np.ceil(min(y1, 1.0) * height))
    if u1 - u0 < min_side_px or v1 - v0 < min_side_px:
        raise DegenerateBoxError(
            f"box {b.round(4).tolist()} is {u1 - u0} x {v1 - v0} px after clamping; "
            f"need at least {min_side_px} px a side"
        )
    return PixelBox(u0, v0, u1, v1, tuple(warnings))


@dataclass(frozen=True)
class DepthStats:
    """Depth (z, metres) inside a pixel box; NaN statistics when nothing is valid."""

    median_m: float
    spread_m: float  # robust standard deviation: 1.4826 x median absolute deviation
    min_m: float
    max_m: float
    fraction_valid: float
    n_valid: int

    @property
    def ok(self) -> bool:
        return self.n_valid > 0


def valid_depth_mask(
    depth: NDArray[np.floating], depth_range_m: tuple[float, float]
) -> NDArray[np.bool_]:
    """Valid depth: finite, > 0 and inside the sensor's range."""
    with np.errstate(invalid="ignore"):
        return (
            np.isfinite(depth)
            & (depth > 0)
            & (depth >= depth_range_m[0])
            & (depth <= depth_range_m[1])
        )


def depth_stats(
    depth: ArrayLike, box: PixelBox, depth_range_m: tuple[float, float] = (0.3, 20.0)
) -> DepthStats:
    """Statistics of the valid depth (H, W) inside ``box``; NaN, zero and out-of-range ignored."""
    d = check_image(depth, "depth", channels=1).astype(np.float64, copy=False)
    patch = d[box.v0 : box.v1, box.u0 : box.u1]
    m = valid_depth_mask(patch, depth_range_m)
    vals = patch[m]
    n = int(vals.size)
    frac = n / max(patch.size, 1)
    if n == 0:
        nan = float("nan")
        return DepthStats(nan, nan, nan, nan, 0.0, 0)
    med = float(np.median(vals))
    mad = float(np.median(np.abs(vals - med)))
    return DepthStats(med, 1.4826 * mad, float(vals.min()), float(vals.max()), frac, n)


def box_points_C(
    depth: ArrayLike,
    box: PixelBox,
    camera: PinholeCamera,
    depth_range_m: tuple[float, float] = (0.3, 20.0),
    *,
    max_points: int = 2000,
) -> NDArray[np.float64]:
    """Camera-frame 3D points (N, 3) of the valid depth pixels in ``box``, subsampled on a
    regular stride to at most about ``max_points``. The depth map must match the camera size."""
    d = check_image(depth, "depth", channels=1)
    if d.shape != (camera.height, camera.width):
        raise ValueError(
            f"depth map is {d.shape[1]} x {d.shape[0]} but the camera is {camera.width} x "
            f"{camera.height}; register the depth to camera-1 or pass the matching intrinsics"
        )
    stride = max(1, int(np.ceil(np.sqrt(box.area / max(max_points, 1)))))
    vs = np.arange(box.v0, box.v1, stride)
    us = np.arange(box.u0, box.u1, stride)
    uu, vv = np.meshgrid(us, vs)
    z = d[vv, uu].astype(np.float64)
    m = valid_depth_mask(z, depth_range_m)
    uv = np.stack([uu[m] + 0.5, vv[m] + 0.5], -1)
    return camera.backproject(uv, z[m])


def box_outline_uv(box: PixelBox, n_side: int = 4) -> NDArray[np.float64]:
    """Pixel positions (4 n_side - 4, 2) spaced along the box's boundary, corners included."""
    us = np.linspace(box.u0 + 0.5, box.u1 - 0.5, n_side)
    vs = np.linspace(box.v0 + 0.5, box.v1 - 0.5, n_side)
    return np.concatenate(
        [
            np.stack([us, np.full(n_side, vs[0])], -1),
            np.stack([us, np.full(n_side, vs[-1])], -1),
            np.stack([np.full(n_side - 2, us[0]), vs[1:-1]], -1),
            np.stack([np.full(n_side - 2, us[-1]), vs[1:-1]], -1),
        ]
    )


def windowed_depth(
    depth: NDArray[np.floating],
    uv: NDArray[np.float64],
    box: PixelBox,
    radius_px: int,
    depth_range_m: tuple[float, float],
) -> NDArray[np.float64]:
    """Median valid depth (N,) in a (2r+1)^2 window around each pixel, inside the box; NaN
    where the window holds no valid depth."""
    out = np.full(len(uv), np.nan)
    for i, (u, v) in enumerate(uv):
        iu, iv = int(u), int(v)
        win = depth[
            max(box.v0, iv - radius_px) : min(box.v1, iv + radius_px + 1),
            max(box.u0, iu - radius_px) : min(box.u1, iu + radius_px + 1),
        ]
        ok = valid_depth_mask(win, depth_range_m)
        if np.any(ok):
            out[i] = float(np.median(win[ok]))
    return out


def ray_cylinder_depth(
    uv: ArrayLike, camera: PinholeCamera, T_S_C: ArrayLike, circle: CulvertCircle
) -> NDArray[np.float64]:
    """z-depth (N,) at which the rays through pixels uv (N, 2) meet the culvert wall from
    inside (NaN where a ray runs parallel to the axis or the camera is outside the wall)."""
    T = check_transform(T_S_C, "T_S_C", batch=False)
    rays_C = camera.rays(np.asarray(uv, dtype=np.float64).reshape(-1, 2))  # z = 1
    t = ray_exit_param(T[:3, 3], rays_C @ T[:3, :3].T, circle)
    return np.asarray(t, dtype=np.float64)  # rays have z_C = 1, so t is the z-depth


def ray_plane_depth(
    uv: ArrayLike, camera: PinholeCamera, T_S_C: ArrayLike, z_S: float
) -> NDArray[np.float64]:
    """z-depth (N,) at which the rays through pixels uv (N, 2) meet the horizontal plane
    z = ``z_S`` of the CCF (the water surface); NaN where a ray never reaches it."""
    T = check_transform(T_S_C, "T_S_C", batch=False)
    rays_C = camera.rays(np.asarray(uv, dtype=np.float64).reshape(-1, 2))  # z = 1
    dz = rays_C @ T[2, :3]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (z_S - T[2, 3]) / dz
    return np.asarray(np.where(np.isfinite(t) & (t > 0), t, np.nan), dtype=np.float64)


@dataclass(frozen=True)
class FusedRoi:
    """An ROI box enriched with depth (paper III-A).

    ``points_C1``/``points_S`` are the valid depth points inside the box (N, 3);
    ``outline_S`` (M, 3) samples the box's boundary placed in the CCF (on the wall when a
    culvert fit is given): the ROI points the viewpoint planner frames. It is None when
    neither the depth nor a culvert fit can place the box.
    """

    pixel_box: PixelBox
    depth: DepthStats
    points_C1: NDArray[np.float64]
    points_S: NDArray[np.float64]
    outline_S: NDArray[np.float64] | None
    warnings: tuple[str, ...] = ()


def fuse_box(
    box: ArrayLike,
    depth: ArrayLike,
    camera: PinholeCamera,
    T_S_C1: ArrayLike,
    *,
    circle: CulvertCircle | None = None,
    water_z_m: float | None = None,
    depth_range_m: tuple[float, float] = (0.3, 20.0),
    max_points: int = 2000,
    n_side: int = 4,
) -> FusedRoi:
    """Fuse one normalised box with a registered z-depth map (H, W) of camera-1.

    The outline samples the box's boundary. Each sample is placed by the measured depth
    (robust median in a small window) where there is one, else by its ray's hit on the
    fitted wall (``circle``), on the standing water's surface (``water_z_m``, the plane
    z_S = water_z_m) or at the box's median depth, whichever is nearest; with a fit the points
    are then moved radially onto the wall (x kept). Why depth first: a pixel that sees the
    standing water (or debris on it) would be placed where its ray meets the submerged wall,
    metres further on.
    Why the boundary: a box around a full-ring joint holds the culvert's far interior, whose
    wall lies 10+ m on, while the ring itself is at the box's edges. Depth well behind the
    fitted wall is a hole or a bad stereo match, so the wall is trusted there.
    Raises :class:`DegenerateBoxError` for unusable boxes.
    """
    T = check_transform(T_S_C1, "T_S_C1", batch=False)
    pbox = box_to_pixels(box, camera.width, camera.height)
    d = check_image(depth, "depth", channels=1).astype(np.float64, copy=False)
    stats = depth_stats(d, pbox, depth_range_m)
    pts_C = box_points_C(d, pbox, camera, depth_range_m, max_points=max_points)
    pts_S = apply_transform(T, pts_C) if len(pts_C) else np.zeros((0, 3))
    warnings = list(pbox.warnings)
    if not stats.ok:
        warnings.append("no valid depth inside the box")

    uv = box_outline_uv(pbox, n_side)
    z = windowed_depth(d, uv, pbox, max(1, round(0.01 * camera.width)), depth_range_m)
    if circle is not None:
        z_wall = ray_cylinder_depth(uv, camera, T, circle)
        with np.errstate(invalid="ignore"):
            behind = np.isfinite(z_wall) & (z > 1.15 * z_wall + 0.05)
        # Where a sample has no depth of its own (stereo holes on the water around debris or
        # ice), the box's median depth is the better guess when it is nearer than the wall ray:
        # the ray would run on under the water to the submerged wall.
        fallback = np.fmin(z_wall, stats.median_m) if stats.ok else z_wall
        if water_z_m is not None:
            fallback = np.fmin(fallback, ray_plane_depth(uv, camera, T, water_z_m))
        z = np.where(np.isfinite(z) & ~behind, z, fallback)
    elif stats.ok:
        z = np.where(np.isfinite(z), z, stats.median_m)
    ok = np.isfinite(z) & (z > 0)
    outline_S: NDArray[np.float64] | None = None
    if np.any(ok):
        outline_S = apply_transform(T, camera.backproject(uv[ok], z[ok]))
        if circle is not None:
            outline_S = clip_to_wall(outline_S, circle)
        if not np.all(ok):
            warnings.append(
                f"{len(uv) - int(np.count_nonzero(ok))} of {len(uv)} outline points have "
                "neither depth nor a wall hit"
            )
    return FusedRoi(pbox, stats, pts_C, pts_S, outline_S, tuple(warnings))
