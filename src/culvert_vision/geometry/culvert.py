"""The culvert as a horizontal cylinder along +x_S: RANSAC circle fit in the y-z plane,
radial clipping onto the wall, inward normals, clock positions and unrolled coordinates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from culvert_vision.geometry.checks import check_points


@dataclass(frozen=True)
class CulvertCircle:
    """The culvert's cross-section: a circle in the y-z plane of the CCF (metres)."""

    radius_m: float
    center_y_m: float
    center_z_m: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"radius_m must be a positive number, got {self.radius_m}")
        if not (np.isfinite(self.center_y_m) and np.isfinite(self.center_z_m)):
            raise ValueError("center_y_m and center_z_m must be finite")

    @property
    def center_yz(self) -> NDArray[np.float64]:
        return np.array([self.center_y_m, self.center_z_m])


@dataclass(frozen=True)
class CulvertFit:
    """Result of :func:`fit_culvert`."""

    circle: CulvertCircle
    inliers: NDArray[np.bool_]  # (N,) over the points given to the fit
    rms_m: float  # RMS radial residual of the inliers
    arc_deg: float  # angular extent of the wall the inliers cover

    @property
    def radius_m(self) -> float:
        return self.circle.radius_m

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))


class CulvertFitError(ValueError):
    """No culvert wall could be found in the points; the message says why and what to try."""


def _circles_through(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Circumcircles of 2D triangles (K, 2) x 3 -> centres (K, 2), radii (K,) (NaN if collinear)."""
    ax, ay = a[:, 0], a[:, 1]
    bx, by = b[:, 0], b[:, 1]
    cx, cy = c[:, 0], c[:, 1]
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    a2, b2, c2 = ax**2 + ay**2, bx**2 + by**2, cx**2 + cy**2
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    centres = np.stack([ux, uy], -1)
    radii = np.hypot(ax - ux, ay - uy)
    bad = np.abs(d) < 1e-12
    centres[bad] = np.nan
    radii[bad] = np.nan
    return centres, radii


def _arc_extent_deg(yz: NDArray[np.float64], centre: NDArray[np.float64], bins: int = 72) -> float:
    ang = np.arctan2(yz[:, 1] - centre[1], yz[:, 0] - centre[0])
    hist, _ = np.histogram(ang, bins=bins, range=(-np.pi, np.pi))
    return float(np.count_nonzero(hist >= 2) * 360.0 / bins)


def fit_culvert(
    points_S: ArrayLike,
    *,
    x_range_m: tuple[float, float] | None = None,
    inlier_tol_m: float = 0.02,
    radius_range_m: tuple[float, float] = (0.2, 3.0),
    min_inliers: int = 20,
    min_inlier_fraction: float = 0.2,
    min_arc_deg: float = 40.0,
    iterations: int = 400,
    max_scoring_points: int = 3000,
    max_refine_points: int = 20000,
    rng: np.random.Generator | int = 0,
) -> CulvertFit:
    """Fit the culvert's circular section to CCF points (N, 3) projected on the y-z plane.

    MSAC over random triplets (vectorised), then a geometric least-squares refinement on the
    inliers. Robust to outliers, to the flat chord of a water surface on the invert (a line is
    no circle within ``radius_range_m``) and to a partial arc. ``x_range_m`` keeps a slice
    along the culvert. Raises :class:`CulvertFitError` when no circle explains enough points.
    """
    from scipy.optimize import least_squares  # imported here: SciPy costs ~0.5 s to import

    p = check_points(points_S, "points_S", finite=False)
    p = p[np.all(np.isfinite(p), axis=1)]
    if x_range_m is not None:
        p = p[(p[:, 0] >= x_range_m[0]) & (p[:, 0] <= x_range_m[1])]
    n = p.shape[0]
    if n < max(3, min_inliers):
        raise CulvertFitError(
            f"only {n} finite point(s) to fit; need at least {max(3, min_inliers)} wall points "
            "(check the depth map and the x range of the slice)"
        )
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    yz = p[:, 1:3]
    score_idx = gen.choice(n, size=min(n, max_scoring_points), replace=False)
    yz_s = yz[score_idx]

    trip = np.stack([gen.choice(len(yz_s), size=3, replace=False) for _ in range(iterations)])
    centres, radii = _circles_through(yz_s[trip[:, 0]], yz_s[trip[:, 1]], yz_s[trip[:, 2]])
    ok = np.isfinite(radii) & (radii >= radius_range_m[0]) & (radii <= radius_range_m[1])
    if not np.any(ok):
        raise CulvertFitError(
            f"no circle with a radius in {radius_range_m} m passes through the points: "
            "they look flat or scattered, not like a culvert wall"
        )
    centres, radii = centres[ok], radii[ok]
    # MSAC: truncated squared residual, evaluated for all hypotheses at once (K, M).
    res = np.abs(np.linalg.norm(yz_s[None, :, :] - centres[:, None, :], axis=2) - radii[:, None])
    cost = np.minimum(res, inlier_tol_m) ** 2
    best = int(np.argmin(cost.sum(axis=1)))
    centre, radius = centres[best], float(radii[best])

    def residuals(q: NDArray[np.float64], pts: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.hypot(pts[:, 0] - q[0], pts[:, 1] - q[1]) - q[2]

    q = np.array([centre[0], centre[1], radius])
    # Refine on a subsample: a full frame holds ~1e6 points and the circle has 3 parameters.
    yz_r = yz if n <= max_refine_points else yz[gen.choice(n, max_refine_points, replace=False)]
    for _ in range(3):  # refine, then re-select inliers with the better circle
        inl_r = np.abs(residuals(q, yz_r)) <= inlier_tol_m
        if np.count_nonzero(inl_r) < 3:
            break
        sol = least_squares(
            residuals, q, args=(yz_r[inl_r],), loss="soft_l1", f_scale=inlier_tol_m / 2
        )
        q = sol.x
    r_all = np.abs(residuals(q, yz))
    inl = r_all <= inlier_tol_m
    n_in = int(np.count_nonzero(inl))
    if n_in < min_inliers or n_in < min_inlier_fraction * n:
        raise CulvertFitError(
            f"best circle explains only {n_in} of {n} points (need {min_inliers} and "
            f"{min_inlier_fraction:.0%}); the points do not show a culvert wall"
        )
    if not (radius_range_m[0] <= q[2] <= radius_range_m[1]):
        raise CulvertFitError(f"fitted radius {q[2]:.3f} m is outside {radius_range_m} m")
    arc = _arc_extent_deg(yz[inl], q[:2])
    if arc < min_arc_deg:
        raise CulvertFitError(
            f"inliers cover only {arc:.0f} deg of the wall (need {min_arc_deg:.0f}); "
            "too little arc to fix the radius: widen the slice or check the depth"
        )
    rms = float(np.sqrt(np.mean(residuals(q, yz[inl]) ** 2)))
    full = np.zeros(check_points(points_S, finite=False).shape[0], dtype=bool)
    # Map the inlier mask back onto the caller's points (finite, in the slice).
    keep = np.all(np.isfinite(check_points(points_S, finite=False)), axis=1)
    if x_range_m is not None:
        xs = check_points(points_S, finite=False)[:, 0]
        with np.errstate(invalid="ignore"):
            keep &= (xs >= x_range_m[0]) & (xs <= x_range_m[1])
    full[np.flatnonzero(keep)] = inl
    circle = CulvertCircle(float(q[2]), float(q[0]), float(q[1]))
    return CulvertFit(circle=circle, inliers=full, rms_m=rms, arc_deg=arc)


def ray_exit_param(o_S: ArrayLike, d_S: ArrayLike, circle: CulvertCircle) -> NDArray[np.float64]:
    """Ray parameter t (N,) where rays o + t d leave the culvert from inside, in closed form.

    ``o_S`` is one origin (3,) or one per ray (N, 3), ``d_S`` the directions (N, 3), any
    length. NaN where a ray runs parallel to the axis or meets no wall ahead of its origin."""
    d = np.asarray(d_S, dtype=np.float64).reshape(-1, 3)
    o = np.asarray(o_S, dtype=np.float64)
    oy, oz = o[..., 1] - circle.center_y_m, o[..., 2] - circle.center_z_m
    a = d[:, 1] ** 2 + d[:, 2] ** 2
    b = 2 * (oy * d[:, 1] + oz * d[:, 2])
    c = oy**2 + oz**2 - circle.radius_m**2
    disc = b**2 - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b + np.sqrt(np.maximum(disc, 0.0))) / (2 * a)
    ok = (a > 1e-12) & (disc >= -1e-12) & (t > 0)
    return np.asarray(np.where(ok, t, np.nan), dtype=np.float64)


def radial_offset(points_S: ArrayLike, circle: CulvertCircle) -> NDArray[np.float64]:
    """Signed radial distance (N,) of points from the wall: > 0 outside (behind) the wall,
    < 0 inside the culvert (e.g. debris, spalled material hanging in)."""
    p = check_points(points_S, "points_S")
    return np.hypot(p[:, 1] - circle.center_y_m, p[:, 2] - circle.center_z_m) - circle.radius_m


def clip_to_wall(points_S: ArrayLike, circle: CulvertCircle) -> NDArray[np.float64]:
    """Move points (N, 3) radially onto the fitted wall, keeping x. A point on the axis has no
    radial direction and is pushed to the crown."""
    p = check_points(points_S, "points_S").copy()
    d = p[:, 1:3] - circle.center_yz
    r = np.linalg.norm(d, axis=1)
    on_axis = r < 1e-12
    d[on_axis] = (0.0, 1.0)
    r[on_axis] = 1.0
    p[:, 1:3] = circle.center_yz + d / r[:, None] * circle.radius_m
    return p


def inward_normal(points_S: ArrayLike, circle: CulvertCircle) -> NDArray[np.float64]:
    """Unit normals (N, 3) of the wall at the points, pointing into the culvert (towards the
    axis); zero x component."""
    p = check_points(points_S, "points_S")
    d = circle.center_yz - p[:, 1:3]
    r = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(r < 1e-12, np.array([[0.0, -1.0]]), d / np.maximum(r, 1e-12))
    return np.concatenate([np.zeros((p.shape[0], 1)), d], axis=1)


def wall_angle(points_S: ArrayLike, circle: CulvertCircle | None = None) -> NDArray[np.float64]:
    """Angle (N,) in [0, 2 pi) around the axis, from the crown, clockwise as seen looking
    along +x_S: 0 at the crown, pi/2 at the right wall (-y_S), pi at the invert."""
    p = check_points(points_S, "points_S")
    cy, cz = (circle.center_y_m, circle.center_z_m) if circle else (0.0, 0.0)
    return np.mod(np.arctan2(-(p[:, 1] - cy), p[:, 2] - cz), 2 * np.pi)


def clock_position(points_S: ArrayLike, circle: CulvertCircle | None = None) -> NDArray[np.float64]:
    """Clock position (N,) in (0, 12] hours: 12 at the crown, 3 at the right wall looking
    along +x, 6 at the invert, 9 at the left wall (pipe inspection convention)."""
    h = wall_angle(points_S, circle) / (2 * np.pi) * 12.0
    return np.where(h <= 1e-9, 12.0, h)


def clock_to_angle(clock_h: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`clock_position` for hours (...): wall angle in [0, 2 pi)."""
    return np.mod(np.asarray(clock_h, dtype=np.float64) / 12.0 * 2 * np.pi, 2 * np.pi)


def wall_point(x_m: ArrayLike, angle_rad: ArrayLike, circle: CulvertCircle) -> NDArray[np.float64]:
    """CCF points (..., 3) on the wall at axial x and wall angle (see :func:`wall_angle`)."""
    x_, a = np.broadcast_arrays(
        np.asarray(x_m, dtype=np.float64), np.asarray(angle_rad, dtype=np.float64)
    )
    y = circle.center_y_m - circle.radius_m * np.sin(a)
    z = circle.center_z_m + circle.radius_m * np.cos(a)
    return np.stack([x_, y, z], -1)


def format_clock(clock_h: float) -> str:
    """'2 o'clock', '2:30' style label, rounded to the half hour."""
    half = round(float(clock_h) * 2) / 2
    if half <= 0:
        half = 12.0
    if half > 12:
        half -= 12
    h = int(half)
    h = 12 if h == 0 else h
    return f"{h} o'clock" if half == int(half) else f"{h}:30"


def unroll(points_S: ArrayLike, circle: CulvertCircle) -> NDArray[np.float64]:
    """Unrolled wall coordinates (N, 2): (x in m, wall angle in rad from the crown)."""
    p = check_points(points_S, "points_S")
    return np.stack([p[:, 0], wall_angle(p, circle)], -1)


def estimate_water_z(
    points_S: ArrayLike, circle: CulvertCircle, *, inlier_m: float = 0.05
) -> float | None:
    """z_S of the standing water's surface from ranged points (N, 3), or None when the invert
    looks dry.

    Stereo sees no depth on water, so the ranged wall ends where the water starts: the level
    is a low percentile of the wall inliers' height. A level within 3 cm of the invert is no
    water at all; an unranged lower half is taken as out of view, not as water to the axis."""
    p = np.asarray(points_S, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 50:
        return None
    off = radial_offset(p, circle)
    wall = p[np.abs(off) < inlier_m]
    low = wall[wall[:, 2] < circle.center_z_m]
    bottom = circle.center_z_m - circle.radius_m
    if len(low) < 20:
        return None
    z = float(np.percentile(low[:, 2], 1.0))
    if z - bottom < 0.03:
        return None
    return min(z, circle.center_z_m - 0.05 * circle.radius_m)
