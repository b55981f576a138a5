"""Reference solvers for testing and benchmarking the planner.

- :func:`brute_force`: the best J1 a dense search finds: a grid ``refine`` times finer on every
  axis than the planner's, then multi-start L-BFGS-B (J1 only) from its best distinct poses.
  Exhaustive but pruned exactly: obliquity and range need no per-point work and every term is
  >= 0, so a pose whose obliquity + range alone exceed a known J1 cannot win and is skipped;
  the coverage of three extreme points (over M) is added to that bound before the full cost.
- :func:`loop_grid_search`: the paper's method written the straightforward way, one pose at a
  time in Python (a transform, a projection and the five terms per pose), then SciPy's
  L-BFGS-B with finite differences. What the vectorised planner is measured against.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from culvert_vision.geometry.culvert import CulvertCircle, wall_point
from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.transforms import apply_transform, invert_transform
from culvert_vision.planning._threads import single_blas_thread
from culvert_vision.planning.config import PlannerConfig
from culvert_vision.planning.costs import (
    CostModel,
    RoiBatch,
    camera_axis_S,
    camera_centre_S,
    make_batch,
    occluded,
    pose_terms,
    roi_geometry,
    weighted,
)
from culvert_vision.planning.optimizer import (
    OCCLUSION_PENALTY,
    Grid,
    evaluate_grid,
    travel_window,
)
from culvert_vision.planning.types import RoiTarget

F64 = NDArray[np.float64]


def random_wall_rois(
    circle: CulvertCircle, n: int, seed: int, x_range_m: tuple[float, float] = (0.8, 3.0)
) -> list[RoiTarget]:
    """Seeded ROIs for tests and benchmarks: 4-12 points scattered in a 5-40 cm patch of the
    wall, anywhere around it, ``x_range_m`` ahead of x = 0."""
    rng = np.random.default_rng(seed)
    rois = []
    for i in range(n):
        x0, a0 = rng.uniform(*x_range_m), rng.uniform(0, 2 * np.pi)
        along, around = rng.uniform(0.05, 0.4), rng.uniform(0.05, 0.4) / circle.radius_m
        k = int(rng.integers(4, 13))
        xs = x0 + rng.uniform(-along / 2, along / 2, k)
        a = a0 + rng.uniform(-around / 2, around / 2, k)
        rois.append(RoiTarget(f"r{i:03d}", wall_point(xs, a, circle)))
    return rois


@dataclass(frozen=True)
class Reference:
    """Best pose (pan, tilt, x) and its J1, or NaN when no unoccluded pose exists."""

    pose: F64
    cost: float
    evaluated_poses: int


def j1_at(pose: F64, batch1: RoiBatch, rig: Rig, cm: CostModel) -> float:
    """J1 at one pose (pan, tilt, x) for a one-ROI batch; inf when occluded."""
    pan, tilt, x = (np.array([[v]]) for v in pose)
    terms, _ = pose_terms(pan, tilt, x, batch1, cm)
    occ = occluded(pan, tilt, x, batch1.points, batch1.centre, rig, cm)
    return float("inf") if occ[0, 0] else float(weighted(terms, cm)[0, 0])


def brute_force(
    roi: RoiTarget,
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    config: PlannerConfig | None = None,
    *,
    refine: int = 4,
    starts: int = 6,
    upper_bound: float | None = None,
    max_poses: int = 5_000_000,
) -> Reference:
    """The best J1 over a ``refine``-times finer grid plus multi-start L-BFGS-B (see module)."""
    with single_blas_thread():
        return _brute_force(
            roi, circle, robot_x_m, rig, config, refine, starts, upper_bound, max_poses
        )


def _brute_force(
    roi: RoiTarget,
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    config: PlannerConfig | None,
    refine: int,
    starts: int,
    upper_bound: float | None,
    max_poses: int,
) -> Reference:
    cfg = config or PlannerConfig()
    cm = CostModel.build(rig, cfg)
    window = travel_window(robot_x_m, cfg)
    batch = make_batch([roi.points_S], circle, cfg.max_points)
    grid = Grid.build(rig, cfg, refine=refine)
    P, T = np.meshgrid(grid.pans, grid.tilts, indexing="ij")
    pan, tilt = P.ravel(), T.ravel()
    xs = batch.centre[0, 0] + grid.deltas
    win = (xs >= window[0] - 1e-9) & (xs <= window[1] + 1e-9)
    # Lower bound per pose: the point-free terms.
    zc = camera_axis_S(pan, tilt)
    obl = (1.0 + zc @ batch.normal[0]) ** 2
    C0 = camera_centre_S(pan, tilt, np.zeros_like(pan), cm)  # (No, 3) at x = 0
    c = batch.centre[0]
    dyz2 = (c[1] - C0[:, 1]) ** 2 + (c[2] - C0[:, 2]) ** 2
    dist = np.sqrt(dyz2[:, None] + (c[0] - C0[:, 0:1] - xs[None, :]) ** 2)
    rng = ((dist - cm.standoff_m) / cm.standoff_m) ** 2
    lb = cm.w[3] * obl[:, None] + cm.w[4] * rng
    lb[:, ~win] = np.inf
    if upper_bound is None:
        coarse = evaluate_grid(batch, Grid.build(rig, cfg), window, cm, dtype=np.float64)
        upper_bound = _best_unoccluded(
            coarse.j1[0], coarse.pan, coarse.tilt, coarse.x[0], batch, rig, cm
        )[1]
    keep = lb <= (upper_bound if np.isfinite(upper_bound) else np.inf)
    io, ix = np.nonzero(keep & np.isfinite(lb))
    if len(io) == 0:
        # Nothing on the dense grid can beat the bound (or no pose at all).
        return Reference(
            np.full(3, np.nan), float(upper_bound) if np.isfinite(upper_bound) else float("nan"), 0
        )
    if len(io) > max_poses:
        raise ValueError(f"{len(io)} poses survive the bound; raise max_poses ({max_poses})")
    # Second bound, still exact: coverage is a mean of non-negative per-point penalties, so
    # the penalties of three extreme points, each over M, bound it from below.
    ub = upper_bound if np.isfinite(upper_bound) else np.inf
    m_real = int(np.count_nonzero(batch.weights[0] > 0))
    pts = batch.points[0, :m_real]
    far = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    i0, i1 = np.unravel_index(int(np.argmax(far)), far.shape)
    i2 = int(np.argmax(np.linalg.norm(pts - 0.5 * (pts[i0] + pts[i1]), axis=1)))
    sub = RoiBatch(
        pts[np.array([i0, i1, i2], dtype=np.intp)][None],
        np.full((1, 3), 1.0 / m_real),
        batch.centre,
        batch.normal,
    )
    step = 50000
    lb2 = np.empty(len(io))
    for s in range(0, len(io), step):
        sl = slice(s, s + step)
        terms, _ = pose_terms(pan[io[sl]][None], tilt[io[sl]][None], xs[ix[sl]][None], sub, cm)
        lb2[sl] = lb[io[sl], ix[sl]] + cm.w[0] * terms[0, 0]
    keep2 = lb2 <= ub
    io, ix = io[keep2], ix[keep2]
    if len(io) == 0:
        # Nothing on the dense grid can beat the bound (or no pose at all).
        return Reference(
            np.full(3, np.nan), float(upper_bound) if np.isfinite(upper_bound) else float("nan"), 0
        )
    j = np.empty(len(io))
    for s in range(0, len(io), step):
        sl = slice(s, s + step)
        terms, _ = pose_terms(pan[io[sl]][None], tilt[io[sl]][None], xs[ix[sl]][None], batch, cm)
        j[sl] = weighted(terms, cm)[0]
    # Multi-start from the best unoccluded, mutually distinct dense-grid poses.
    order = np.argsort(j)
    seeds: list[F64] = []
    sep = np.array(
        [np.deg2rad(cfg.grid.pan_step_deg), np.deg2rad(cfg.grid.tilt_step_deg), cfg.grid.x_step_m]
    )
    for k in order[: 50 * starts]:
        q = np.array([pan[io[k]], tilt[io[k]], xs[ix[k]]])
        if not np.isfinite(j1_at(q, batch, rig, cm)):
            continue
        if all(np.any(np.abs(q - s_) > sep) for s_ in seeds):
            seeds.append(q)
        if len(seeds) >= starts:
            break
    if not seeds:
        return Reference(np.full(3, np.nan), float("nan"), len(io))
    bounds = [rig.pan_limits_rad, rig.tilt_limits_rad, window]
    best_q, best_j = seeds[0], j1_at(seeds[0], batch, rig, cm)
    for q0 in seeds:
        q, jq = _lbfgs_j1(q0, batch, bounds, rig, cm)
        if jq < best_j:
            best_q, best_j = q, jq
    return Reference(best_q, best_j, len(io))


def _best_unoccluded(
    j: F64, pan: F64, tilt: F64, x: F64, batch: RoiBatch, rig: Rig, cm: CostModel
) -> tuple[F64 | None, float]:
    flat = j.ravel()
    order = np.argsort(flat)
    nX = j.shape[1]
    for k in order[np.isfinite(flat[order])]:
        o, i = divmod(int(k), nX)
        q = np.array([pan[o], tilt[o], x[i]])
        if np.isfinite(j1_at(q, batch, rig, cm)):
            return q, float(j1_at(q, batch, rig, cm))
    return None, float("inf")


def _lbfgs_j1(
    q0: F64, batch: RoiBatch, bounds: list[tuple[float, float]], rig: Rig, cm: CostModel
) -> tuple[F64, float]:
    """L-BFGS-B on J1 alone (no move terms), scaled variables, central differences."""
    scale = np.array([np.deg2rad(5.0), np.deg2rad(5.0), 0.1])
    h = np.array([1e-5, 1e-5, 1e-5])

    def fun(z: F64) -> tuple[float, F64]:
        q = z * scale
        poses = np.repeat(q[None, :], 7, axis=0)
        for i in range(3):
            poses[1 + 2 * i, i] += h[i]
            poses[2 + 2 * i, i] -= h[i]
        terms, _ = pose_terms(poses[None, :, 0], poses[None, :, 1], poses[None, :, 2], batch, cm)
        occ = occluded(
            poses[None, :, 0],
            poses[None, :, 1],
            poses[None, :, 2],
            batch.points,
            batch.centre,
            rig,
            cm,
        )[0]
        jj = weighted(terms, cm)[0] + OCCLUSION_PENALTY * occ
        g = np.array([(jj[1 + 2 * i] - jj[2 + 2 * i]) / (2 * h[i]) for i in range(3)])
        return float(jj[0]), g * scale

    sb = [(lo / s, hi / s) for (lo, hi), s in zip(bounds, scale, strict=True)]
    res = minimize(
        fun,
        q0 / scale,
        jac=True,
        method="L-BFGS-B",
        bounds=sb,
        options={"maxiter": 200, "ftol": 1e-14, "gtol": 1e-10},
    )
    q = np.asarray(res.x) * scale
    jq = j1_at(q, batch, rig, cm)
    j0 = j1_at(q0, batch, rig, cm)
    return (q, jq) if jq <= j0 else (q0, j0)


# -- the straightforward per-pose loop (paper) -----------------------------------------------


def _loop_j1(
    pan: float,
    tilt: float,
    x: float,
    pts: F64,
    centre: F64,
    normal: F64,
    rig: Rig,
    cfg: PlannerConfig,
) -> float:
    """J1 at one pose, the way a per-pose implementation computes it."""
    cam = rig.camera2
    W, H = cam.width, cam.height
    S = min(W, H)
    m = cfg.margin_fraction * S
    beta = cfg.softplus_sharpness
    w = cfg.weights
    T_S_C2 = rig.T_S_C2(pan, tilt, x)
    p_C = apply_transform(invert_transform(T_S_C2), pts)
    uv, z = cam.project(p_C)
    cov = 0.0
    us, vs = [], []
    for (u, v), zi in zip(uv, z, strict=True):
        if not (zi > 0) or not np.isfinite(u) or not np.isfinite(v):
            u, v = -10.0 * W, -10.0 * H  # behind the camera: far outside
        for s in ((m - u) / S, (u - (W - m)) / S, (m - v) / S, (v - (H - m)) / S):
            cov += float(np.logaddexp(0.0, beta * s)) / beta
        us.append(u)
        vs.append(v)
    cov /= len(pts)
    ctr = ((np.mean(us) - cam.cx) / W) ** 2 + ((np.mean(vs) - cam.cy) / H) ** 2
    area = (max(us) - min(us)) * (max(vs) - min(vs)) / (W * H)
    size = (area - cfg.target_area_fraction) ** 2
    z_cam = T_S_C2[:3, 2]
    obl = (1.0 + float(z_cam @ normal)) ** 2
    d = float(np.linalg.norm(centre - T_S_C2[:3, 3]))
    rng = ((d - cfg.standoff_m) / cfg.standoff_m) ** 2
    return float(
        w.coverage * cov + w.centering * ctr + w.size * size + w.obliquity * obl + w.range * rng
    )


@dataclass(frozen=True)
class LoopTiming:
    """Per-pose loop: the seconds it took for the poses evaluated, and what the full grid
    would take by extrapolation when only a subsample was run."""

    poses_evaluated: int
    grid_poses: int
    grid_seconds: float
    grid_seconds_extrapolated: float
    refine_seconds: float
    best_cost: float
    extrapolated: bool


def loop_grid_search(
    roi: RoiTarget,
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    config: PlannerConfig | None = None,
    *,
    max_poses: int | None = None,
    seed: int = 0,
) -> LoopTiming:
    """The paper's method one pose at a time over the planner's stage-1 grid (a random
    subsample of ``max_poses`` poses when given), then L-BFGS-B with finite differences."""
    cfg = config or PlannerConfig()
    pts, centre, normal = roi_geometry(roi.points_S, circle)
    window = travel_window(robot_x_m, cfg)
    grid = Grid.build(rig, cfg)
    poses = [
        (p, t, centre[0] + d)
        for p in grid.pans
        for t in grid.tilts
        for d in grid.deltas
        if window[0] <= centre[0] + d <= window[1]
    ]
    n_all = len(poses)
    if max_poses is not None and max_poses < n_all:
        idx = np.random.default_rng(seed).choice(n_all, size=max_poses, replace=False)
        poses = [poses[i] for i in sorted(idx)]
    t0 = time.perf_counter()
    best, best_pose = float("inf"), poses[0] if poses else (0.0, 0.0, centre[0])
    for p, t, x in poses:
        j = _loop_j1(p, t, x, pts, centre, normal, rig, cfg)
        if j < best:
            best, best_pose = j, (p, t, x)
    t_grid = time.perf_counter() - t0
    t1 = time.perf_counter()
    bounds = [rig.pan_limits_rad, rig.tilt_limits_rad, window]
    res = minimize(
        lambda q: _loop_j1(q[0], q[1], q[2], pts, centre, normal, rig, cfg),
        np.asarray(best_pose),
        method="L-BFGS-B",
        bounds=bounds,
    )
    t_ref = time.perf_counter() - t1
    n_eval = len(poses)
    return LoopTiming(
        poses_evaluated=n_eval,
        grid_poses=n_all,
        grid_seconds=t_grid,
        grid_seconds_extrapolated=t_grid * n_all / max(1, n_eval),
        refine_seconds=t_ref,
        best_cost=float(min(best, float(res.fun))),
        extrapolated=n_eval < n_all,
    )
