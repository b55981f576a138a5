"""Where every pixel of a calibrated close-up lies on the culvert wall: a ray from the camera
through the pixel to the fitted culvert (closed form), then the wall coordinates (x along the
barrel, arc s around it), the pixel's footprint and the local Jacobian d(x, s)/d(u, v) that
turns image directions into wall lengths. Pure numpy."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle, ray_exit_param, wall_angle

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class WallMap:
    """Wall coordinates of an image window's pixels, all (H, W): ``x_m`` along the barrel,
    ``angle_rad`` from the crown (clockwise looking along +x, unwrapped around the window's
    centre so it is continuous), ``s_m`` arc length at the culvert radius, ``area_m2`` the
    pixel's area on the wall, ``jac`` (H, W, 2, 2) d(x, s)/d(u, v) in m per px; ``valid``
    where the ray meets the wall. ``window`` is (u0, v0, u1, v1) in the full image."""

    x_m: F64
    angle_rad: F64
    s_m: F64
    area_m2: F64
    jac: F64
    valid: NDArray[np.bool_]
    window: tuple[int, int, int, int]
    radius_m: float

    @property
    def gsd_m(self) -> F64:
        """Ground sampling distance (H, W): the square root of the pixel's wall area, m/px."""
        return np.sqrt(self.area_m2)

    def scale_along(self, du: F64, dv: F64) -> F64:
        """Wall length (m) of one pixel step in image direction (du, dv) (unit, (H, W))."""
        j = self.jac
        wx = j[..., 0, 0] * du + j[..., 0, 1] * dv
        ws = j[..., 1, 0] * du + j[..., 1, 1] * dv
        return np.hypot(wx, ws)


def _cast(
    camera: PinholeCamera, T: F64, circle: CulvertCircle, uv: F64
) -> tuple[F64, F64, F64, F64, NDArray[np.bool_]]:
    """Wall x (N,), angle (N,, [0, 2 pi)), ray parameter t (N,), cos(incidence) (N,) and
    validity (N,) of the rays through pixels ``uv`` (N, 2)."""
    rays_C = camera.rays(uv)
    d_S = rays_C @ T[:3, :3].T
    o_S = T[:3, 3]
    t = ray_exit_param(o_S, d_S, circle)
    valid = np.isfinite(t)
    tt = np.where(valid, t, 0.0)
    p = o_S + d_S * tt[:, None]
    ang = wall_angle(p, circle)
    dy = p[:, 1] - circle.center_y_m
    dz = p[:, 2] - circle.center_z_m
    r = np.maximum(np.hypot(dy, dz), 1e-12)
    dlen = np.linalg.norm(d_S, axis=1)
    cos_inc = np.clip(np.abs(d_S[:, 1] * dy + d_S[:, 2] * dz) / (r * dlen), 0.02, 1.0)
    return p[:, 0], ang, tt, cos_inc * dlen, valid


def wall_at(
    camera: PinholeCamera, T_S_C: F64, circle: CulvertCircle, uv: F64
) -> tuple[F64, F64, F64, F64, NDArray[np.bool_]]:
    """Wall coordinates of pixels ``uv`` (N, 2): x (N,), angle (N,, [0, 2 pi)), the pixel's
    area on the wall (N,, m^2), the Jacobian d(x, s)/d(u, v) (N, 2, 2, m per px, by central
    differences over one pixel) and validity (N,)."""
    T = np.asarray(T_S_C, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_S_C must have shape (4, 4), got {T.shape}")
    q = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    x, ang, t, cdl, valid = _cast(camera, T, circle, q)
    # Pixel area: t^2 / (|d| f^2 cos(incidence)) for rays with z = 1 (a pixel's solid angle
    # times the range squared, spread over the wall by the incidence).
    area = np.where(valid, t**2 / (cdl * camera.fx * camera.fy), 0.0)
    jac = np.zeros((q.shape[0], 2, 2))
    R = circle.radius_m
    for k, off in enumerate(((0.5, 0.0), (0.0, 0.5))):
        xp, ap, *_ = _cast(camera, T, circle, q + off)
        xm, am, *_ = _cast(camera, T, circle, q - np.asarray(off))
        jac[:, 0, k] = xp - xm
        jac[:, 1, k] = (np.mod(ap - am + math.pi, 2 * math.pi) - math.pi) * R
    return x, ang, area, jac, valid


def wall_map(
    camera: PinholeCamera,
    T_S_C: F64,
    circle: CulvertCircle,
    window: tuple[int, int, int, int] | None = None,
    stride: int = 1,
) -> WallMap:
    """The wall map of the pixels of ``window`` (u0, v0, u1, v1; default the whole image) of a
    camera at pose ``T_S_C`` (4, 4) inside the culvert ``circle``. With ``stride`` > 1 each
    cell is a stride x stride block of pixels (its centre's coordinates, the block's area, the
    Jacobian per cell step)."""
    u0, v0, u1, v1 = window or (0, 0, camera.width, camera.height)
    if not (0 <= u0 < u1 <= camera.width and 0 <= v0 < v1 <= camera.height):
        raise ValueError(
            f"window {[u0, v0, u1, v1]} must lie inside the {camera.width} x {camera.height} image"
        )
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    us = u0 + (np.arange((u1 - u0) // stride) + 0.5) * stride
    vs = v0 + (np.arange((v1 - v0) // stride) + 0.5) * stride
    uu, vv = np.meshgrid(us, vs)
    H, W = uu.shape
    T = np.asarray(T_S_C, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_S_C must have shape (4, 4), got {T.shape}")
    x, ang, t, cdl, valid = _cast(camera, T, circle, np.stack([uu, vv], -1).reshape(-1, 2))
    area = np.where(valid, t**2 / (cdl * camera.fx * camera.fy), 0.0)
    # Unwrap around the window's centre angle so a window across the crown stays continuous.
    a2 = ang.reshape(H, W)
    c = a2[H // 2, W // 2]
    a2 = c + np.mod(a2 - c + math.pi, 2 * math.pi) - math.pi
    v2 = valid.reshape(H, W)
    x2 = x.reshape(H, W)
    jac = np.empty((H, W, 2, 2))
    if H > 1 and W > 1:  # per cell step, from the grid itself (one ray per cell)
        jac[..., 0, 1], jac[..., 0, 0] = np.gradient(x2)
        jac[..., 1, 1], jac[..., 1, 0] = np.gradient(a2 * circle.radius_m)
    else:
        _, _, _, j1, _ = wall_at(camera, T, circle, np.stack([uu, vv], -1).reshape(-1, 2))
        jac = j1.reshape(H, W, 2, 2) * stride
    return WallMap(
        x_m=x2,
        angle_rad=a2,
        s_m=a2 * circle.radius_m,
        area_m2=area.reshape(H, W) * stride * stride,
        jac=jac,
        valid=v2,
        window=(u0, v0, u0 + W * stride, v0 + H * stride),
        radius_m=circle.radius_m,
    )


def project_patch_window(
    camera: PinholeCamera,
    T_S_C: F64,
    circle: CulvertCircle,
    x_range_m: tuple[float, float],
    angle_range_rad: tuple[float, float],
    margin: float = 0.25,
    min_px: int = 64,
) -> tuple[int, int, int, int] | None:
    """The image window (u0, v0, u1, v1) that holds a wall patch (grown by ``margin`` of its
    size on each side), clipped to the image; None when the patch is not in view."""
    from culvert_vision.geometry.culvert import wall_point
    from culvert_vision.geometry.transforms import apply_transform, invert_transform

    x0, x1 = x_range_m
    a0, a1 = angle_range_rad
    gx, ga = (x1 - x0) * margin, (a1 - a0) * margin
    xs = np.linspace(x0 - gx, x1 + gx, 9)
    as_ = np.linspace(a0 - ga, a1 + ga, 9)
    X, A = np.meshgrid(xs, as_)
    p_S = wall_point(X.ravel(), A.ravel(), circle)
    p_C = apply_transform(invert_transform(np.asarray(T_S_C, dtype=np.float64)), p_S)
    front = p_C[:, 2] > 0.05
    if not front.any():
        return None
    uv, _ = camera.project(p_C[front])
    u0 = int(np.clip(np.floor(uv[:, 0].min()), 0, camera.width - 1))
    u1 = int(np.clip(np.ceil(uv[:, 0].max()), 1, camera.width))
    v0 = int(np.clip(np.floor(uv[:, 1].min()), 0, camera.height - 1))
    v1 = int(np.clip(np.ceil(uv[:, 1].max()), 1, camera.height))
    if u1 - u0 < min_px or v1 - v0 < min_px:
        cu, cv = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
        h = max(min_px, u1 - u0, v1 - v0) / 2
        u0, u1 = int(max(0, cu - h)), int(min(camera.width, cu + h))
        v0, v1 = int(max(0, cv - h)), int(min(camera.height, cv + h))
    if u1 - u0 < 8 or v1 - v0 < 8:
        return None
    return u0, v0, u1, v1


def light_falloff(
    camera: PinholeCamera,
    T_S_C: F64,
    circle: CulvertCircle,
    window: tuple[int, int, int, int],
    stride: int = 1,
) -> tuple[F64, F64]:
    """For a light beside the camera: the log of the geometric falloff cos(incidence) /
    range^2 times the lens's cos^4 vignetting (H', W'), and each cell's off-axis angle (rad),
    over which the lamp's beam profile varies. What is left of the brightness after both is
    the wall's albedo (plus the unknown beam profile, a function of the off-axis angle only)."""
    u0, v0, u1, v1 = window
    us = u0 + (np.arange((u1 - u0) // stride) + 0.5) * stride
    vs = v0 + (np.arange((v1 - v0) // stride) + 0.5) * stride
    uu, vv = np.meshgrid(us, vs)
    uv = np.stack([uu, vv], -1).reshape(-1, 2)
    _x, _a, t, cdl, valid = _cast(camera, np.asarray(T_S_C, dtype=np.float64), circle, uv)
    rays = camera.rays(uv)
    dlen = np.linalg.norm(rays, axis=1)
    rng = np.maximum(t * dlen, 1e-6)
    cos_inc = cdl / dlen
    cos_th = 1.0 / dlen
    logf = np.log(np.maximum(cos_inc, 1e-3)) - 2 * np.log(rng) + 4 * np.log(cos_th)
    logf = np.where(valid, logf, np.nan)
    return logf.reshape(uu.shape), np.arccos(cos_th).reshape(uu.shape)
