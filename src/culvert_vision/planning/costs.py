"""The viewpoint cost terms of paper III-C, dimensionless and vectorised over poses and ROIs.

Every term is a plain number of order one for a usable view, so the weights in
``configs/planner.yaml`` read directly:

- coverage: mean over the ROI points of softplus_beta((m - u) / S) + ... over the image sides
  (per axis the nearer side; the other's term is ~1e-40), with S = min(W, H) and the margin
  m = alpha * S; ~0 inside the margin and growing linearly (in image fractions) outside.
  Points outside the lens's valid cone (including behind the camera) are projected onto the
  cone's rim, several image widths outside the image, plus a slope in how far past the rim
  they are: they cost as far outside the image.
- centering: ((u_mean - cx) / W)^2 + ((v_mean - cy) / H)^2.
- size: (A / (W H) - f_target)^2 with A the area of the projected points' bounding box.
- obliquity: (1 + z_cam . n)^2 with n the ROI's inward normal: 0 when the camera looks
  straight at the wall (z_cam = -n). Unlike the paper's |z . n| it cannot reward looking away.
- range: ((|c_roi - C| - d*) / d*)^2.
- move, translation (stage 2): ((pan - pan0) / dpan)^2 + ((tilt - tilt0) / dtilt)^2 and
  ((x - x0) / dx)^2.

Self-occlusion is a constraint, not a term: a pose is excluded when a ray from camera-2's
centre to an ROI point or to the ROI centre passes through the body keep-out box.

Shapes: R ROIs padded to M points each (``RoiBatch``); poses broadcast against R.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.culvert import CulvertCircle, clip_to_wall, inward_normal
from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.transforms import R_OPTICAL_FROM_BODY
from culvert_vision.planning.config import PlannerConfig

F64 = NDArray[np.float64]

#: Terms of J1, in this order in the arrays the evaluators return.
J1_TERMS: tuple[str, ...] = ("coverage", "centering", "size", "obliquity", "range")
#: Cost per point and per unit of ``(rho cot(cone) - z) / (rho + |z|)`` past the lens cone's
#: rim (rho = sqrt(x^2 + y^2) in the camera frame).
FAR_SLOPE = 10.0


@dataclass(frozen=True)
class CostModel:
    """Camera-2 intrinsics, the gimbal offset and the weights: everything the cost needs."""

    width: float
    height: float
    fx: float
    fy: float
    cx: float
    cy: float
    margin_px: float
    scale_px: float
    beta: float
    cot_cone: float
    standoff_m: float
    target_area: float
    w: tuple[float, float, float, float, float]
    t_G_C2: tuple[float, float, float]

    @classmethod
    def build(cls, rig: Rig, cfg: PlannerConfig) -> CostModel:
        cam = rig.camera2
        s = float(min(cam.width, cam.height))
        w = cfg.weights
        return cls(
            width=float(cam.width),
            height=float(cam.height),
            fx=cam.fx,
            fy=cam.fy,
            cx=cam.cx,
            cy=cam.cy,
            margin_px=cfg.margin_fraction * s,
            scale_px=s,
            beta=cfg.softplus_sharpness,
            cot_cone=float(1.0 / np.tan(cfg.lens_cone_rad)),
            standoff_m=cfg.standoff_m,
            target_area=cfg.target_area_fraction,
            w=(w.coverage, w.centering, w.size, w.obliquity, w.range),
            t_G_C2=tuple(float(v) for v in rig.t_G_C2),  # type: ignore[arg-type]
        )

    @property
    def t_C(self) -> F64:
        """The gimbal centre's offset seen from camera-2: R_C_head t_G_C2, shape (3,)."""
        return np.asarray(R_OPTICAL_FROM_BODY.T @ np.asarray(self.t_G_C2))


@dataclass(frozen=True)
class RoiBatch:
    """ROIs prepared for the cost: wall-clipped points padded to a common M.

    points (R, M, 3) in the CCF, weights (R, M) (1/M_r for real points, 0 for padding, which
    repeats a real point so min/max are unchanged), centre (R, 3) on the wall, normal (R, 3).
    """

    points: F64
    weights: F64
    centre: F64
    normal: F64

    @property
    def n(self) -> int:
        return int(self.points.shape[0])

    def take(self, idx: NDArray[np.intp] | list[int]) -> RoiBatch:
        i = np.asarray(idx, dtype=np.intp)
        return RoiBatch(self.points[i], self.weights[i], self.centre[i], self.normal[i])


def roi_geometry(points_S: F64, circle: CulvertCircle) -> tuple[F64, F64, F64]:
    """Wall-clipped points (M, 3), the ROI centre on the wall (3,) and its inward normal (3,)."""
    p = clip_to_wall(points_S, circle)
    c = clip_to_wall(p.mean(axis=0, keepdims=True), circle)
    n = inward_normal(c, circle)[0]
    return p, c[0], n


def subsample(points: F64, k: int) -> F64:
    """At most ``k`` of the points (M, 3), extremes first (farthest-point sampling from the
    point farthest from the centroid), so that coverage and size see the ROI's extent."""
    if len(points) <= k:
        return points
    c = points.mean(axis=0)
    idx = [int(np.argmax(np.linalg.norm(points - c, axis=1)))]
    d = np.linalg.norm(points - points[idx[0]], axis=1)
    for _ in range(k - 1):
        j = int(np.argmax(d))
        idx.append(j)
        d = np.minimum(d, np.linalg.norm(points - points[j], axis=1))
    return points[np.asarray(idx)]


def make_batch(point_sets: list[F64], circle: CulvertCircle, max_points: int) -> RoiBatch:
    """Prepare ROIs (each (M_r, 3), M_r >= 1) for the vectorised cost."""
    clipped, centres, normals = [], [], []
    for pts in point_sets:
        p, c, n = roi_geometry(pts, circle)
        clipped.append(subsample(p, max_points))
        centres.append(c)
        normals.append(n)
    m = max(len(p) for p in clipped)
    P = np.empty((len(clipped), m, 3))
    Wt = np.zeros((len(clipped), m))
    for i, p in enumerate(clipped):
        P[i, : len(p)] = p
        P[i, len(p) :] = p[0]
        Wt[i, : len(p)] = 1.0 / len(p)
    return RoiBatch(P, Wt, np.asarray(centres), np.asarray(normals))


def _softplus_sides(u: F64, v: F64, cm: CostModel) -> F64:
    """Coverage of pixels u, v (...): softplus_beta of the margins, in image fractions.

    Per axis only the nearer image side is kept, softplus_beta((|u - W/2| - (W/2 - m)) / S):
    the far side's term is below exp(-beta (W - 2m) / S) / beta (~1e-40 with the defaults),
    so this equals the paper's four-sided sum for any real image and costs half as much.
    """
    k = cm.beta / cm.scale_px
    m = cm.margin_px
    hw, hh = 0.5 * cm.width, 0.5 * cm.height
    tu = k * (np.abs(u - hw) - (hw - m))
    tv = k * (np.abs(v - hh) - (hh - m))
    lin = np.maximum(tu, 0.0) + np.maximum(tv, 0.0)
    prod = (1.0 + np.exp(-np.abs(tu))) * (1.0 + np.exp(-np.abs(tv)))
    return np.asarray((lin + np.log(prod)) / cm.beta)


def image_terms(
    X: F64,
    Y: F64,
    Z: F64,
    weights: F64,
    cm: CostModel,
    *,
    axis: int = -1,
    want_edge: bool = True,
) -> tuple[F64, F64, F64, F64 | None]:
    """Coverage, centering, size and the smallest margin (px) from camera-frame point
    coordinates X, Y, Z (points along ``axis``) and point weights broadcastable to them.

    Returns four arrays without the point axis (the last None unless ``want_edge``). The
    smallest margin is the least distance of any real point inside the image border
    (negative: outside; -inf for a point outside the lens cone). The grid puts the points on
    axis 0, where numpy's reductions run over long contiguous rows.
    """
    rho = np.sqrt(X * X + Y * Y)
    rim = rho * cm.cot_cone
    over = rim - Z
    Zc = np.maximum(np.maximum(Z, rim), 1e-9)
    inv = 1.0 / Zc
    u = (cm.fx * X) * inv + cm.cx
    v = (cm.fy * Y) * inv + cm.cy
    # Past the cone's rim: uv stay on the rim (several image widths out), plus a slope in how
    # far past it the point is (scaled by rho + |Z| >= |p|: dimensionless, no second sqrt).
    far = np.maximum(over, 0.0) / (rho + np.abs(Z) + 1e-9)
    per_point = _softplus_sides(u, v, cm) + FAR_SLOPE * far
    coverage = np.sum(per_point * weights, axis=axis)
    u_mean = np.sum(u * weights, axis=axis)
    v_mean = np.sum(v * weights, axis=axis)
    centering = ((u_mean - cm.cx) / cm.width) ** 2 + ((v_mean - cm.cy) / cm.height) ** 2
    area = (u.max(axis=axis) - u.min(axis=axis)) * (v.max(axis=axis) - v.min(axis=axis))
    size = (area / (cm.width * cm.height) - cm.target_area) ** 2
    if not want_edge:
        return coverage, centering, size, None
    edge = np.minimum(np.minimum(u, cm.width - u), np.minimum(v, cm.height - v))
    edge = np.where(over > 0, -np.inf, edge)
    edge = np.where(weights > 0, edge, np.inf)
    return coverage, centering, size, edge.min(axis=axis)


def camera_axis_S(pan: F64, tilt: F64) -> F64:
    """Camera-2's optical axis z_C in the CCF, (..., 3): Rz(pan) Ry(tilt) e_x."""
    ct = np.cos(tilt)
    return np.stack([np.cos(pan) * ct, np.sin(pan) * ct, -np.sin(tilt)], axis=-1)


def camera_centre_S(pan: F64, tilt: F64, x: F64, cm: CostModel) -> F64:
    """Camera-2's optical centre in the CCF, (..., 3), for broadcast pan, tilt, x."""
    tx, ty, tz = cm.t_G_C2
    cp, sp, ct, st = np.cos(pan), np.sin(pan), np.cos(tilt), np.sin(tilt)
    # Rz(pan) Ry(tilt) t, written out so that broadcasting stays cheap.
    rx = ct * tx + st * tz
    rz = -st * tx + ct * tz
    return np.stack([cp * rx - sp * ty + x, sp * rx + cp * ty, rz * np.ones_like(x)], axis=-1)


def rotation_S_C2(pan: F64, tilt: F64) -> F64:
    """R_S_C2 (..., 3, 3) = Rz(pan) Ry(tilt) R_OPTICAL_FROM_BODY, columns x_C, y_C, z_C."""
    cp, sp, ct, st = np.cos(pan), np.sin(pan), np.cos(tilt), np.sin(tilt)
    z = np.zeros_like(cp)
    # x_C = -y_head, y_C = -z_head, z_C = x_head with head = Rz Ry.
    x_c = np.stack([sp, -cp, z], -1)
    y_c = np.stack([-cp * st, -sp * st, -ct], -1)
    z_c = np.stack([cp * ct, sp * ct, -st], -1)
    return np.stack([x_c, y_c, z_c], -1)


def pose_terms(pan: F64, tilt: F64, x: F64, batch: RoiBatch, cm: CostModel) -> tuple[F64, F64]:
    """J1 terms and margins for general poses: pan, tilt, x of shape (R, K) (one row per ROI
    of ``batch``). Returns terms (5, R, K) in :data:`J1_TERMS` order and the smallest margin
    (R, K) in px."""
    R = rotation_S_C2(pan, tilt)  # (R, K, 3, 3)
    C = camera_centre_S(pan, tilt, x, cm)  # (R, K, 3)
    # Points first, (M, R, K): p_C = R^T (p - C), coordinate j = (p - C) . column j.
    p = np.moveaxis(batch.points, 1, 0)[:, :, None, :]  # (M, R, 1, 3)
    dx, dy, dz = p[..., 0] - C[..., 0], p[..., 1] - C[..., 1], p[..., 2] - C[..., 2]
    X = dx * R[..., 0, 0] + dy * R[..., 1, 0] + dz * R[..., 2, 0]
    Y = dx * R[..., 0, 1] + dy * R[..., 1, 1] + dz * R[..., 2, 1]
    Z = dx * R[..., 0, 2] + dy * R[..., 1, 2] + dz * R[..., 2, 2]
    cov, ctr, size, edge = image_terms(X, Y, Z, batch.weights.T[:, :, None], cm, axis=0)
    assert edge is not None
    n = batch.normal[:, None, :]
    obl = (1.0 + np.sum(R[..., 2] * n, axis=-1)) ** 2
    rel = batch.centre[:, None, :] - C
    rng = np.sqrt(np.sum(rel * rel, axis=-1))
    range_ = ((rng - cm.standoff_m) / cm.standoff_m) ** 2
    return np.stack([cov, ctr, size, obl, range_]), edge


def weighted(terms: F64, cm: CostModel) -> F64:
    """J1 = sum of weighted terms: (5, ...) -> (...)."""
    w = np.asarray(cm.w).reshape((5,) + (1,) * (terms.ndim - 1))
    return np.asarray(np.sum(terms * w, axis=0))


def segments_hit_box(c_B: F64, p_B: F64, lo: F64, hi: F64) -> NDArray[np.bool_]:
    """Whether segments from c_B (..., 3) to p_B (..., 3) touch the closed box [lo, hi]
    (slab test, vectorised). Shapes broadcast; returns (...)."""
    d = p_B - c_B
    flat = d == 0.0
    # A subnormal component overflows to inf, which the slab test reads correctly.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1.0 / np.where(flat, 1.0, d)
        t1 = (lo - c_B) * inv
        t2 = (hi - c_B) * inv
    # A segment parallel to a slab is inside it for every t or for none.
    inside = (c_B >= lo) & (c_B <= hi)
    enter = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    leave = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    tnear = enter.max(axis=-1)
    tfar = leave.min(axis=-1)
    return np.asarray((tfar >= np.maximum(tnear, 0.0)) & (tnear <= 1.0))


def occluded(
    pan: F64, tilt: F64, x: F64, points: F64, centre: F64, rig: Rig, cm: CostModel
) -> NDArray[np.bool_]:
    """Self-occlusion: whether any ray from camera-2's centre to an ROI point or to the ROI
    centre passes through the robot body box ``rig.body_keepout_G`` (gimbal base frame, so
    translated by x). pan, tilt, x (R, K); points (R, M, 3); centre (R, 3). Returns (R, K)."""
    box = rig.body_keepout_G
    lo, hi = np.asarray(box.lo, dtype=np.float64), np.asarray(box.hi, dtype=np.float64)
    C = camera_centre_S(pan, tilt, x, cm)  # (R, K, 3)
    targets = np.concatenate([points, centre[:, None, :]], axis=1)  # (R, M+1, 3)
    shift = np.zeros_like(C)
    shift[..., 0] = x
    c_B = (C - shift)[:, :, None, :]
    p_B = targets[:, None, :, :] - shift[:, :, None, :]
    return np.asarray(segments_hit_box(c_B, p_B, lo, hi).any(axis=-1))
